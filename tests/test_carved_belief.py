"""CarvedBelief with each carver: the masks alone (SilhouetteCarver) or masks and depth
(DepthCarver), as an explicit strategy (reconstruction/carving.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial import cKDTree

from activehof.capture.camera_sim import SimulatedCamera
from activehof.geometry.camera import Intrinsics, look_at
from activehof.geometry.viewspace import ViewSpace
from activehof.objects.mesh import sample_surface
from activehof.planning.belief import CarvedBelief, PredictionBelief
from activehof.planning.checks import ShrunkSurface
from activehof.planning.choice import GreedyChoice
from activehof.planning.episode import EpisodeSettings
from activehof.planning.greedy import CoveragePlanner
from activehof.planning.registry import planner_spec
from activehof.reconstruction.carving import (
    DepthCarver,
    NoCarver,
    SilhouetteCarver,
    carve,
    measured_points,
)
from activehof.reconstruction.depth_fusion import DepthFusionConfig, predicted_draws


def _box() -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=(0.10, 0.07, 0.05))
    box.apply_translation([0, 0, 0.025])
    return box


def _views(mesh: trimesh.Trimesh, n: int = 3):
    camera = SimulatedCamera(mesh, Intrinsics.square(40))
    center = np.array([0.0, 0.0, 0.025])
    out = []
    for k in range(n):
        a = 2 * np.pi * k / n
        eye = center + 0.4 * np.array([np.cos(a) * 0.8, np.sin(a) * 0.8, 0.6])
        out.append(camera.capture(look_at(eye, center)))
    return out


VIEWS = _views(_box())


@settings(max_examples=25, deadline=None)
@given(arrays(np.float64, (40, 3), elements=st.floats(-0.12, 0.12)),
       st.integers(0, 2), st.sampled_from([0.0, 0.3]))
def test_the_silhouette_carver_is_the_depth_carver_without_depth(points, margin, fraction):
    """The masks alone carve exactly as the depth carver on images without depth readings
    (the zero-depth observations the hull belief was fed before), whatever the depth holds."""
    points = points + [0.0, 0.0, 0.03]
    no_depth = [replace(o, depth=np.zeros_like(o.depth)) for o in VIEWS]
    noisy = [replace(o, depth=o.depth + 0.05) for o in VIEWS]
    silhouette = carve(points, noisy, 0.004, margin, fraction, SilhouetteCarver())
    np.testing.assert_array_equal(
        silhouette, carve(points, no_depth, 0.004, margin, fraction, DepthCarver()))
    for o in VIEWS:
        free, seen = SilhouetteCarver().free_and_seen(points, o, 0.004, margin)
        free0, seen0 = DepthCarver().free_and_seen(points, replace(o, depth=0 * o.depth),
                                                   0.004, margin)
        np.testing.assert_array_equal(free, free0)
        np.testing.assert_array_equal(seen, seen0)


def _belief(mesh: trimesh.Trimesh, carver) -> CarvedBelief:
    return _belief_of(ShrunkSurface(mesh), carver)


def _belief_of(predictor: ShrunkSurface, carver) -> CarvedBelief:
    fusion = DepthFusionConfig(resolution=24, predicted_points=4000, carver=carver)
    prediction = PredictionBelief(predictor, np.zeros(3), True, fusion.predicted_points)
    return CarvedBelief(prediction, fusion, n_points=500)


def _run(belief: CarvedBelief, views) -> CarvedBelief:
    belief.reset(views[0])
    for o in views[1:]:
        assert belief.update(o)  # the mesh is rebuilt from every image
    return belief


@pytest.mark.parametrize("carver", [SilhouetteCarver(), DepthCarver()], ids=type)
def test_a_carved_belief_plans_on_its_carvers_shape(carver):
    mesh = _box()
    belief = _run(_belief(mesh, carver), VIEWS)
    assert belief.carver is carver and belief.points().shape == (500, 3)
    surface = belief.mesh()
    assert surface is not None and surface.is_watertight
    assert belief.visibility()(belief.points(), VIEWS[0].camera_to_world[None]).any()
    recon = belief.reconstruction(300, seed=0)
    assert recon.shape == (300, 3)
    # With depth the measured faces become the belief's surface; the masks measure nothing,
    # and the reconstruction draws twice the predicted points, as carving drops some.
    if carver.reads_depth:
        distance, _ = cKDTree(surface.vertices).query(measured_points(VIEWS))
        assert np.median(distance) < 0.01 and predicted_draws(10, belief.fusion) == 10
    else:
        assert len(carver.measured(VIEWS)) == 0 and predicted_draws(10, belief.fusion) == 20


def test_only_the_depth_carver_reads_the_depth():
    mesh = _box()
    deeper = [replace(o, depth=np.where(o.depth > 0, o.depth + 0.02, 0).astype(np.float32))
              for o in VIEWS]
    for carver, changes in ((SilhouetteCarver(), False), (DepthCarver(), True)):
        a = _run(_belief(mesh, carver), VIEWS).mesh()
        b = _run(_belief(mesh, carver), deeper).mesh()
        assert a is not None and b is not None
        same = a.vertices.shape == b.vertices.shape and np.array_equal(a.vertices, b.vertices)
        assert same != changes


class _Inflated(ShrunkSurface):
    """A prediction 1.5 times the object's size, whatever the views."""

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        points = sample_surface(self.mesh, n, seed=seed)[0]
        center = self.mesh.bounds.mean(axis=0)
        inflated: np.ndarray = center + 1.5 * (points - center)
        return inflated


def test_active_hof_mesh_ray_casts_the_prediction_as_it_is():
    """``active-hof-mesh``: the prediction filled into a closed mesh, ray-cast, nothing carved
    (the masks would cut a too-large prediction down; the mesh keeps it), gains hedged by
    spread."""
    mesh = _box()
    space = ViewSpace(radius=0.4, center=(0.0, 0.0, 0.025))
    planner = planner_spec("active-hof-mesh").make(space, EpisodeSettings(), _Inflated(mesh))
    assert isinstance(planner, CoveragePlanner)
    assert isinstance(planner.choice, GreedyChoice) and planner.choice.spread_weight == 0.15
    belief = planner.belief
    assert isinstance(belief, CarvedBelief) and isinstance(belief.carver, NoCarver)
    planner.reset(VIEWS[0])
    for o in VIEWS[1:]:
        planner.update(o)
    surface = belief.mesh()
    assert surface is not None and surface.is_watertight
    predicted = _Inflated(mesh).sample(4000)
    distance, _ = cKDTree(predicted).query(belief.points())
    assert np.median(distance) < 0.01  # the prediction's surface, to a voxel or so
    assert np.ptp(belief.points()[:, 0]) > 1.3 * 0.10  # kept whole: wider than the box
    carved = _run(_belief_of(_Inflated(mesh), SilhouetteCarver()), VIEWS).mesh()
    assert carved is not None and carved.volume < 0.75 * surface.volume  # what masks would leave
    assert belief.visibility()(belief.points(), VIEWS[0].camera_to_world[None]).any()
    assert 0 < planner.predicted_coverage() <= 1


def test_carving_nothing_keeps_every_point():
    points = np.random.default_rng(0).uniform(-0.2, 0.2, (200, 3))
    assert carve(points, VIEWS, 0.004, 1, 0.0, NoCarver()).all()
    assert len(NoCarver().measured(VIEWS)) == 0
