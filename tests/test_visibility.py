"""Visibility: exact ray casting against analytic answers, HPR and fast splatting against exact."""

import dataclasses
from pathlib import Path
from typing import get_args

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from activehof.geometry.camera import Intrinsics, look_at
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.viewspace import ViewSpace, fit_radius
from activehof.geometry.visibility import (
    FastVisibilityConfig,
    PointSet,
    PointVisibility,
    VisibilityMethod,
    check_point_method,
    estimate_normals,
    exact_visibility,
    fast_visibility,
    fibonacci_sphere,
    hpr_visibility,
    judges_each_point,
    make_visibility,
    orient_normals,
    point_spacing,
    point_visibility,
    visibility_of_wanted,
)
from activehof.objects.mesh import bounding_radius, load_mesh, object_center, sample_surface

REAL = Path(__file__).resolve().parents[2] / "shared/data/real-dev"
K = Intrinsics.realsense_d435()

SPHERE = trimesh.creation.icosphere(subdivisions=5, radius=0.1)
SPHERE_PTS, _ = sample_surface(SPHERE, 3000, seed=1)
BOX = trimesh.creation.box(extents=(0.2, 0.1, 0.06))
BOX_PTS, BOX_NRM = sample_surface(BOX, 2000, seed=2)
HALF = np.array([0.1, 0.05, 0.03])


@pytest.fixture(scope="module")
def sphere_rc():
    return MeshRaycaster(SPHERE)


@pytest.fixture(scope="module")
def box_rc():
    return MeshRaycaster(BOX)


def f1(pred, true):
    tp = np.sum(pred & true)
    precision, recall = tp / max(pred.sum(), 1), tp / max(true.sum(), 1)
    return precision, recall, 2 * precision * recall / max(precision + recall, 1e-12)


def direction(theta, phi):
    return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def test_exact_sphere_front_cap_visible(sphere_rc):
    eye = np.array([0.0, 0.0, 1.0])
    vis = exact_visibility(sphere_rc, SPHERE_PTS, look_at(eye, np.zeros(3)))
    assert vis.shape == (1, len(SPHERE_PTS))
    # a point p of a sphere of radius r is seen from C iff p . C > r^2 (inside the tangent cone)
    margin = SPHERE_PTS @ eye - 0.1**2
    assert vis[0, margin > 2e-3].all()
    assert not vis[0, margin < -2e-3].any()


def test_exact_box_sees_only_faces_turned_to_it(box_rc):
    vis = exact_visibility(box_rc, BOX_PTS, look_at(np.array([1.0, 0.0, 0.0]), np.zeros(3)))
    on_plus_x = BOX_NRM[:, 0] > 0.5
    clear = on_plus_x | (BOX_PTS[:, 0] < 0.1 - 1e-3)  # tol lets side points at the edge through
    assert np.array_equal(vis[0, clear], on_plus_x[clear])


def test_exact_respects_the_image(box_rc):
    away = look_at(np.array([1.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0]))  # looks away
    assert not exact_visibility(box_rc, BOX_PTS, away, K).any()
    tele = Intrinsics(64, 64, 2000.0, 2000.0, 32.0, 32.0)  # about 1.8 degrees of field
    seen = exact_visibility(box_rc, BOX_PTS, look_at(np.array([1.0, 0, 0]), np.zeros(3)), tele)
    assert seen.any()
    assert np.all(np.abs(BOX_PTS[seen[0], 1:]) < 0.9 * 32 / 2000 + 1e-9)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.05, np.pi - 0.05), st.floats(-np.pi, np.pi), st.floats(0.3, 2.0))
def test_exact_box_matches_face_orientation(box_rc, theta, phi, dist):
    """On a convex box a surface point is visible iff the camera is outside its face's plane."""
    eye = dist * direction(theta, phi)
    vis = exact_visibility(box_rc, BOX_PTS, look_at(eye, np.zeros(3)))[0]
    side = np.sum((eye - BOX_PTS) * BOX_NRM, axis=1) / np.linalg.norm(eye - BOX_PTS, axis=1)
    # the 1e-3 relative tol lets points within a fraction of a mm of an edge through
    near_edge = np.sum(np.abs(np.abs(BOX_PTS) - HALF) < 1e-3, axis=1) >= 2
    clear = (np.abs(side) > 1e-3) & ~near_edge
    assert np.array_equal(vis[clear], side[clear] > 0)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, np.pi), st.floats(-np.pi, np.pi), st.floats(0.25, 2.0))
def test_exact_sphere_matches_tangent_cone(sphere_rc, theta, phi, dist):
    eye = dist * direction(theta, phi)
    vis = exact_visibility(sphere_rc, SPHERE_PTS, look_at(eye, np.zeros(3)))[0]
    margin = SPHERE_PTS @ eye - 0.1**2
    band = 0.01 * dist  # the facets of the icosphere blur the tangent circle slightly
    assert vis[margin > band].all() and not vis[margin < -band].any()


def test_bad_input_is_refused(box_rc):
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        exact_visibility(box_rc, np.zeros((5, 2)), np.eye(4))
    with pytest.raises(ValueError, match="poses"):
        fast_visibility(BOX_PTS, np.eye(3), K)
    with pytest.raises(ValueError, match="unknown visibility method"):
        point_visibility(BOX_PTS, np.eye(4), K, method="magic")


def test_point_visibility_dispatches_and_limits_to_image():
    poses = look_at(np.array([[1.0, 0, 0], [0, 1.0, 0]]), np.zeros(3))
    fast = point_visibility(BOX_PTS, poses, K, method="fast")
    assert np.array_equal(fast, fast_visibility(BOX_PTS, poses, K))
    hpr = point_visibility(BOX_PTS, poses, K, method="hpr", gamma=2.0)
    assert np.array_equal(hpr, hpr_visibility(BOX_PTS, poses[:, :3, 3], gamma=2.0))
    away = look_at(np.array([1.0, 0, 0]), np.array([2.0, 0, 0]))
    assert not point_visibility(BOX_PTS, away, K, method="hpr").any()
    assert not point_visibility(BOX_PTS, away, K, method="fast").any()


def test_fast_on_a_box_matches_exact(box_rc):
    eyes = ViewSpace(radius=0.6, min_elevation_deg=-80).fibonacci(32)
    poses = ViewSpace(radius=0.6).poses(eyes)
    exact = exact_visibility(box_rc, BOX_PTS, poses, K)
    assert f1(fast_visibility(BOX_PTS, poses, K), exact)[2] > 0.9


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 0.3))
def test_normals_match_numpy_eigh(seed, noise):
    """The closed-form 3x3 eigenvector equals LAPACK's on random neighbourhoods, up to sign."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(64, 3)) * np.array([1.0, 0.5, noise]) @ _random_rotation(rng)
    normals = estimate_normals(pts, k=10)
    _, idx = cKDTree(pts).query(pts, k=10)
    nbrs = pts[idx] - pts[idx].mean(axis=1, keepdims=True)
    vals, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nbrs, nbrs))
    clear = vals[:, 1] > 1.01 * vals[:, 0] + 1e-12  # a well-separated smallest eigenvalue
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.all(np.abs(np.sum(normals * vecs[:, :, 0], axis=1))[clear] > 1 - 1e-6)


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def test_degenerate_neighbourhoods_get_unit_normals():
    line = np.outer(np.linspace(0, 1, 20), [1.0, 2.0, 3.0])
    for pts in (line, np.zeros((12, 3))):
        normals = estimate_normals(pts)
        assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.allclose(estimate_normals(line) @ np.array([1.0, 2.0, 3.0]), 0.0, atol=1e-6)


def test_orientation_points_out_of_a_sphere():
    normals = estimate_normals(SPHERE_PTS)
    oriented, sure = orient_normals(SPHERE_PTS, normals, point_spacing(SPHERE_PTS))
    outward = np.sum(oriented * SPHERE_PTS, axis=1) > 0
    # at this coarse sampling (14 spacings per radius) back faces behind the rim blur the votes
    assert sure.mean() > 0.6 and outward[sure].all() and outward.mean() > 0.99
    assert np.allclose(np.linalg.norm(fibonacci_sphere(50), axis=1), 1.0)


def test_fast_is_the_same_for_one_view_or_a_batch():
    """Orientation is by fixed views, so a view's answer does not depend on the batch."""
    poses = ViewSpace(radius=0.6, min_elevation_deg=-80).poses(
        ViewSpace(radius=0.6, min_elevation_deg=-80).fibonacci(8))
    batch = fast_visibility(BOX_PTS, poses, K)
    single = np.concatenate([fast_visibility(BOX_PTS, pose[None], K) for pose in poses])
    assert np.array_equal(batch, single)
    spacing, normals = point_spacing(BOX_PTS), estimate_normals(BOX_PTS)
    given = fast_visibility(BOX_PTS, poses, K, spacing=spacing, normals=-normals)
    assert np.array_equal(given, batch)  # the normals' sign does not matter


def real_case(name: str, n_points: int, n_views: int):
    path = REAL / name / "mesh.obj"
    if not path.exists():
        pytest.skip(f"real-dev mesh {path} is missing")
    mesh = load_mesh(path)
    points, _ = sample_surface(mesh, n_points, seed=0)
    center = object_center(mesh)
    space = ViewSpace(tuple(center), fit_radius(bounding_radius(mesh, center), K))
    poses = space.poses(space.fibonacci(n_views))
    return points, poses, exact_visibility(MeshRaycaster(mesh), points, poses, K)


@pytest.mark.parametrize("name", ["bottle-ycb-mustard-bottle", "box-ycb-cracker-box",
                                  "fruit-ycb-banana", "other-pybullet-duck", "mug-pybullet-mug",
                                  "tool-ycb-power-drill"])
def test_fast_f1_against_exact_on_real_meshes(name):
    points, poses, exact = real_case(name, 8192, 48)
    precision, recall, score = f1(fast_visibility(points, poses, K), exact)
    assert score >= 0.9, (precision, recall)


def test_fast_single_views_against_exact_on_a_real_mesh():
    """What the planner asks after each capture: one view at a time (no batch to vote in)."""
    points, poses, exact = real_case("tool-ycb-power-drill", 8192, 16)
    single = np.concatenate([fast_visibility(points, pose[None], K) for pose in poses])
    assert f1(single, exact)[2] >= 0.9


def test_hpr_against_exact_on_a_real_mesh():
    points, poses, exact = real_case("box-ycb-cracker-box", 2048, 12)
    scores = {g: f1(hpr_visibility(points, poses[:, :3, 3], gamma=g), exact)
              for g in (1.0, 3.0)}
    # a larger radius keeps more points: recall rises, precision falls (benchmarks/visibility.py)
    assert scores[1.0][0] > 0.85 and scores[3.0][1] > 0.9
    assert scores[3.0][1] > scores[1.0][1] and scores[3.0][0] < scores[1.0][0]


def test_a_point_set_computes_its_geometry_once_and_sees_as_its_array():
    poses = look_at(np.array([[0.6, 0.1, 0.3], [-0.5, 0.3, 0.2], [0.1, -0.6, 0.4]]),
                    np.zeros(3))
    pset = PointSet(BOX_PTS)
    first = fast_visibility(pset, poses[:1], K)
    geometry = pset.geometry()
    rest = fast_visibility(pset, poses[1:], K)
    assert pset.geometry() is geometry and len(pset._oriented) == 1  # shared by both calls
    np.testing.assert_array_equal(np.concatenate([first, rest]), fast_visibility(BOX_PTS, poses, K))
    np.testing.assert_array_equal(point_visibility(pset, poses, K, method="hpr"),
                                  point_visibility(BOX_PTS, poses, K, method="hpr"))


def test_the_one_dispatch_refuses_an_unknown_method_naming_the_allowed_ones(box_rc):
    with pytest.raises(ValueError, match="'magic'; choose one of 'fast', 'hpr', 'exact'$"):
        make_visibility("magic", K, box_rc)
    # without a mesh only the point-set methods are allowed, and "exact" says what it lacks
    with pytest.raises(ValueError, match="'magic'; choose one of 'fast', 'hpr'$"):
        make_visibility("magic", K)
    with pytest.raises(ValueError, match="exact visibility needs a mesh.*'fast', 'hpr'$"):
        point_visibility(BOX_PTS, np.eye(4), K, method="exact")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="needs a mesh"):
        check_point_method("exact")
    assert [check_point_method(m) for m in get_args(PointVisibility)] == ["fast", "hpr"]


def test_a_prediction_belief_is_refused_a_mesh_method_when_built():
    from activehof.planning.belief import PredictionBelief

    with pytest.raises(ValueError, match="exact visibility needs a mesh"):
        PredictionBelief(None, np.zeros(3), visibility="exact")
    with pytest.raises(ValueError, match="'exakt'; choose one of 'fast', 'hpr'$"):
        PredictionBelief(None, np.zeros(3), visibility="exakt")


def test_every_method_name_reaches_its_function(box_rc):
    poses = look_at(np.array([[0.6, 0.1, 0.3], [-0.5, 0.3, 0.2]]), np.zeros(3))
    direct = {"fast": fast_visibility(BOX_PTS, poses, K),
              "hpr": point_visibility(BOX_PTS, poses, K, method="hpr"),
              "exact": exact_visibility(box_rc, BOX_PTS, poses, K)}
    assert tuple(direct) == get_args(VisibilityMethod)
    for name, expected in direct.items():
        np.testing.assert_array_equal(make_visibility(name, K, box_rc)(BOX_PTS, poses), expected)


def test_the_frozen_config_is_the_orientation_cache_key():
    """Every field of FastVisibilityConfig is part of PointSet's cache key: a config that
    differs in any field gets its own orientation, an equal one reuses it."""
    pset, spacing = PointSet(BOX_PTS), 0.004
    base = FastVisibilityConfig()
    pset.oriented(spacing, base)
    assert pset.oriented(spacing, FastVisibilityConfig()) is pset.oriented(spacing, base)
    other = {"pixel": 0.7, "radius": 2, "depth_tol": 1.5, "slope": 0.5, "max_tol": 6.0,
             "orient": False, "orient_confidence": 0.4, "max_resolution": 128}
    assert set(other) == {f.name for f in dataclasses.fields(FastVisibilityConfig)}
    for n, (name, value) in enumerate(other.items(), start=2):
        pset.oriented(spacing, dataclasses.replace(base, **{name: value}))
        assert len(pset._oriented) == n, name
    pset.oriented(2 * spacing, base)
    assert len(pset._oriented) == len(other) + 2


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 1000), share=st.floats(0.0, 1.0))
def test_visibility_of_wanted_points_is_the_full_answer_masked(box_rc, seed, share):
    """Any subset of the points: ray casting asked for it alone answers as it does for all the
    points; the point-set methods are asked all the points and masked."""
    rng = np.random.default_rng(seed)
    wanted = rng.random(len(BOX_PTS)) < share
    poses = look_at(rng.normal(size=(3, 3)) * 0.1 + [0.5, 0.2, 0.4], np.zeros(3))
    for name in get_args(VisibilityMethod):
        visibility = make_visibility(name, K, box_rc)
        assert judges_each_point(visibility) == (name == "exact")
        np.testing.assert_array_equal(
            visibility_of_wanted(visibility, PointSet(BOX_PTS), poses, wanted),
            visibility(BOX_PTS, poses) & wanted)
