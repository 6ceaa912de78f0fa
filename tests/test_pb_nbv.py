"""PB-NBV: its geometry on hand-computed cases, its voxel states, partitioning and planner."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from activehof.geometry.camera import Intrinsics, look_at
from activehof.geometry.voxels import VoxelGrid
from activehof.planning.checks import contract_scene
from activehof.planning.episode import EpisodeSettings
from activehof.planning.info_gain import default_info_grid
from activehof.planning.pb_nbv import (
    Ellipsoid,
    PBNBVConfig,
    PBNBVPlanner,
    State,
    allowed_sectors,
    fit_ellipsoids,
    image_conic,
    mvee,
    projected_pixels,
    sectors,
)
from activehof.planning.pb_nbv.partition import choose
from activehof.planning.pb_nbv.planner import view_score
from activehof.planning.pb_nbv.voxel_states import VoxelStates, map_grid, stretch_along
from activehof.planning.registry import planner_spec
from activehof.planning.scene import plan

K = Intrinsics(200, 160, 150.0, 150.0, 100.0, 80.0)


def sphere(center, radius) -> Ellipsoid:
    return Ellipsoid(np.asarray(center, float), np.eye(3) / radius ** 2)


def test_a_sphere_on_the_axis_projects_to_the_circle_of_its_tangent_cone():
    # Camera at the origin looking down +z: the tangent cone's half angle has
    # sin = r / d, so the outline is a circle of radius f r / sqrt(d^2 - r^2) around (cx, cy).
    r, d = 0.1, 0.5
    rho = 150.0 * r / np.sqrt(d ** 2 - r ** 2)
    conic = image_conic(sphere([0, 0, d], r), np.eye(4), K)
    assert conic is not None
    conic = conic / conic[0, 0]
    expected = np.array([[1, 0, -100], [0, 1, -80], [-100, -80, 100 ** 2 + 80 ** 2 - rho ** 2]])
    np.testing.assert_allclose(conic, expected, rtol=1e-9, atol=1e-6)
    # Pixels inside: pi rho^2, up to the pixels the outline cuts (its length, 2 pi rho).
    count = projected_pixels(sphere([0, 0, d], r), np.eye(4), K)
    assert abs(count - np.pi * rho ** 2) < 2 * np.pi * rho


def test_ellipsoids_behind_or_around_the_camera():
    assert projected_pixels(sphere([0, 0, -1.0], 0.1), np.eye(4), K) == 0
    assert projected_pixels(sphere([0, 0, 0.05], 0.2), np.eye(4), K) == K.width * K.height
    assert image_conic(sphere([0, 0, 0.05], 0.2), np.eye(4), K) is None


@settings(max_examples=30, deadline=None)
@given(st.tuples(*[st.floats(-0.2, 0.2)] * 2), st.floats(0.4, 1.0),
       st.tuples(*[st.floats(0.02, 0.1)] * 3), st.floats(0, np.pi))
def test_the_image_conic_holds_every_projected_point_and_touches_the_outline(xy, z, axes, angle):
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    shape = rot @ np.diag(1 / np.square(axes)) @ rot.T
    e = Ellipsoid(np.array([xy[0], xy[1], z]), shape)
    conic = image_conic(e, np.eye(4), K)
    assert conic is not None
    # Points on the ellipsoid's surface.
    u = np.random.default_rng(0).normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    surface = e.center + (rot @ (u * np.asarray(axes)).T).T
    pix = (K.matrix @ surface.T).T
    pix /= pix[:, 2:]
    values = np.einsum("ni,ij,nj->n", pix, conic, pix) / np.abs(conic).max()
    assert values.max() <= 1e-9
    assert values.max() >= -2e-2 * np.abs(values).max()  # the outline is reached


def test_the_mvee_of_a_box_s_corners_is_sqrt3_times_its_half_extents():
    half = np.array([0.3, 0.2, 0.1])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    e = mvee(corners * half + [1.0, 2.0, 3.0])
    np.testing.assert_allclose(e.center, [1.0, 2.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(e.shape, np.diag(1 / (3 * half ** 2)), rtol=1e-6)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 10_000), st.integers(5, 40))
def test_the_mvee_encloses_its_points_and_beats_the_bounding_box_ellipsoid(seed, n):
    pts = np.random.default_rng(seed).normal(size=(n, 3)) * [1.0, 0.5, 0.2]
    e = mvee(pts)
    assert e.contains(pts, tol=1e-9).all()
    half = (pts.max(0) - pts.min(0)) / 2  # sqrt(3) x half extents holds the whole box
    assert np.prod(e.semi_axes) <= np.prod(np.sqrt(3) * half) * (1 + 1e-6)


def test_mvee_refuses_coplanar_points():
    with pytest.raises(ValueError, match="coplanar"):
        mvee(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]))


def test_partition_sectors_and_the_rule():
    az = np.radians([10, 100, 190, 280])
    pos = np.stack([np.cos(az), np.sin(az), np.zeros(4)], axis=1)
    assert sectors(pos, np.zeros(3), 4).tolist() == [0, 1, 2, 3]
    assert allowed_sectors({0}, 4) == {1, 3}
    assert allowed_sectors({0, 1}, 4) == {2, 3}
    assert allowed_sectors({0, 1, 2, 3}, 4) == {0, 1, 2, 3}
    assert allowed_sectors({0}, 1) == {0}
    scores = np.array([1.0, 5.0, 9.0, 3.0])
    assert choose(scores, np.array([0, 1, 2, 3]), {0}, 4) == 1  # sector 2 is not a neighbour
    assert choose(scores, np.array([0, 2, 2, 3]), {0}, 4) == 3
    assert choose(scores, np.array([0, 1, 2, 3]), {0, 1, 2, 3}, 4) == 2
    # No candidate in an allowed sector: any unscanned one, then any at all.
    assert choose(scores, np.array([0, 0, 2, 0]), {0}, 4) == 2
    assert choose(scores, np.array([0, 0, 0, 0]), {0}, 4) == 2


@settings(max_examples=30, deadline=None)
@given(st.tuples(*[st.floats(0.1, 2.0)] * 3), st.tuples(*[st.floats(-1, 1)] * 3))
def test_stretching_the_box_doubles_its_diagonal(extent, direction):
    d = np.asarray(direction)
    if np.linalg.norm(d) < 1e-3:
        return
    lo, hi = stretch_along(np.zeros(3), np.asarray(extent), d)
    assert np.isclose(np.linalg.norm(hi - lo), 2 * np.linalg.norm(extent))


def test_voxel_states_of_one_view_of_a_box():
    scene = contract_scene()
    pose = look_at(np.array([0.0, -0.05, 0.3]), np.array([0.0, 0.0, 0.025]))
    planner = PBNBVPlanner(scene.viewspace, PBNBVConfig(ray_stride=1))
    planner.reset(scene.sensor.capture(pose))
    st_ = planner.states
    assert st_ is not None
    counts = np.bincount(st_.state.ravel(), minlength=4)
    assert min(counts[State.EMPTY], counts[State.OCCUPIED], counts[State.UNKNOWN]) > 0
    grid: VoxelGrid = st_.grid
    occ = grid.centers(np.flatnonzero(st_.occupied()))
    # Occupied voxels hold surface points of the 10 x 7 x 5 cm box: within a voxel of it.
    outside = np.maximum(np.abs(occ - [0, 0, 0.025]) - [0.05, 0.035, 0.025], 0)
    assert np.linalg.norm(outside, axis=1).max() <= grid.voxel_size * np.sqrt(3)
    # The box's inside is never free space, and hidden parts of it are unknown.
    centres = grid.centers()
    inner = np.all(np.abs(centres - [0, 0, 0.025]) < np.array([0.05, 0.035, 0.025])
                   - grid.voxel_size, axis=1)
    inner_states = st_.state.reshape(-1)[inner]
    assert not (inner_states == State.EMPTY).any()
    assert (inner_states == State.UNKNOWN).sum() > 0.5 * inner.sum()
    # States are given inside B only, which holds the occupied voxels.
    assert not (st_.state.reshape(-1)[~st_.in_box().reshape(-1)] == State.UNKNOWN).any()
    assert st_.occupied().sum() == (st_.state == State.OCCUPIED).sum()
    assert st_.frontier().any()
    frontier, occupied = planner.ellipsoids
    assert frontier and occupied


def test_fit_ellipsoids_separates_two_blobs_and_encloses_them():
    grid = VoxelGrid((0.0, 0.0, 0.0), 0.01, (32, 32, 32))
    blob = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    ijk = np.concatenate([blob + 2, blob + [24, 24, 24]])
    ids = np.ravel_multi_index(tuple(ijk.T), grid.dims)
    ellipsoids = fit_ellipsoids(ids, grid, t_max=10)
    # BIC splits them (lattice points may split further), never mixing the two blobs.
    assert 2 <= len(ellipsoids) <= 10
    blob_centres = grid.centers(ids).reshape(2, -1, 3).mean(axis=1)
    for e in ellipsoids:
        assert np.linalg.norm(blob_centres - e.center, axis=1).min() < 0.03
        assert e.semi_axes.max() < 0.05
    centres = grid.centers(ids)
    assert all(any(e.contains(c[None])[0] for e in ellipsoids) for c in centres)


def test_one_voxel_is_one_ellipsoid_the_sphere_through_its_corners():
    grid = VoxelGrid((0.0, 0.0, 0.0), 0.01, (8, 8, 8))
    ids = np.ravel_multi_index(([3], [4], [5]), grid.dims)
    (e,) = fit_ellipsoids(ids, grid, t_max=10)
    np.testing.assert_allclose(e.center, grid.centers(ids)[0], atol=1e-9)
    np.testing.assert_allclose(e.semi_axes, np.full(3, np.sqrt(3) / 2 * 0.01), rtol=1e-6)


def test_the_score_prefers_frontier_seen_in_front_of_occupied_space():
    frontier = [sphere([0, 0, 0.5], 0.05)]
    occupied = [sphere([0, 0, 1.0], 0.05)]
    front = view_score(np.eye(4), frontier, occupied, K)
    behind = look_at(np.array([0.0, 0.0, 1.5]), np.array([0.0, 0.0, 0.0]))
    assert front > 0 > view_score(behind, frontier, occupied, K)


def test_pb_nbv_is_registered_and_raises_coverage_in_an_episode():
    spec = planner_spec("pb-nbv")
    assert spec.reads_depth and not spec.needs_predictor
    scene = contract_scene()
    record, planner = plan(scene, "pb-nbv", EpisodeSettings(alpha=1.0, stop="true",
                                                            max_views=2, candidates=8))
    curve = record.coverage_true
    assert curve is not None and curve[-1] > curve[0]
    assert planner.last_gains is not None and len(planner.last_gains) == 8
    assert record.reconstruction is not None and record.reconstruction["chamfer_l1"] < 0.01


def test_the_map_s_floor_is_the_table_plane():
    scene = contract_scene()
    vs, k = scene.viewspace, scene.sensor.intrinsics
    info = default_info_grid(vs, k, 32)  # the info-gain map: same voxels, cut below the table
    cube = map_grid(vs, k, 32, table_z=None)
    grid = map_grid(vs, k, 32)
    assert cube.dims == (32, 32, 32) and cube.origin[2] < 0
    assert grid.voxel_size == info.voxel_size == cube.voxel_size
    assert grid.origin[:2] == cube.origin[:2] and grid.origin[2] == 0.0
    # Whole layers from the table up to the cube's top: ceil(top / voxel) of them.
    top = cube.origin[2] + 32 * cube.voxel_size
    assert grid.dims == (32, 32, int(np.ceil(top / grid.voxel_size)))
    assert grid.origin[2] + grid.dims[2] * grid.voxel_size >= top
    with pytest.raises(ValueError, match="under the table"):
        map_grid(vs, k, 32, table_z=top + 0.01)


def test_no_voxel_lies_under_the_table_and_the_base_is_in_the_bottom_layer():
    scene = contract_scene()
    pose = look_at(np.array([0.0, -0.05, 0.3]), np.array([0.0, 0.0, 0.025]))
    obs = scene.sensor.capture(pose)
    cut = PBNBVPlanner(scene.viewspace, PBNBVConfig(ray_stride=1))
    cut.reset(obs)
    whole = PBNBVPlanner(scene.viewspace, PBNBVConfig(ray_stride=1, table_z=None))
    whole.reset(obs)
    assert cut.states is not None and whole.states is not None
    g = whole.states.grid
    under = g.centers()[:, 2] < 0
    # Without the cut, the rays behind the box go on under the table: hidden space there.
    assert (whole.states.state.reshape(-1)[under] == State.UNKNOWN).any()
    g = cut.states.grid
    assert g.centers()[:, 2].min() == pytest.approx(g.voxel_size / 2)
    # Layers count up from the table: the lowest measured point's voxel is layer z // edge.
    layer = int(cut.states.points[:, 2].min() // g.voxel_size)
    occupied = cut.states.occupied()
    assert occupied[:, :, layer].any() and not occupied[:, :, :layer].any()


def test_the_frontier_neighbourhood_six_faces_or_twenty_six():
    grid = VoxelGrid((0.0, 0.0, 0.0), 0.01, (5, 5, 5))
    states = {n: VoxelStates(grid, neighbourhood=n) for n in (6, 26)}
    for s in states.values():
        s.box = (np.zeros(3, np.int64), np.full(3, 5, np.int64))
        s.state[2, 2, 2] = State.UNKNOWN
        s.state[3, 2, 2] = State.OCCUPIED  # a face neighbour
        s.state[3, 3, 2] = State.EMPTY  # across an edge only
    assert states[26].frontier()[2, 2, 2] and states[26].frontier().sum() == 1
    assert not states[6].frontier().any()
    for s in states.values():
        s.state[2, 2, 1] = State.EMPTY  # now a face neighbour is free too
        assert s.frontier()[2, 2, 2] and s.frontier().sum() == 1
    with pytest.raises(ValueError, match="6 or 26"):
        VoxelStates(grid, neighbourhood=18)
