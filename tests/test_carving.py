"""Space carving and the depth-corrected shape of Active-HOF with depth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from activehof.capture.camera_sim import SimulatedCamera
from activehof.geometry.camera import Intrinsics, look_at, project
from activehof.geometry.voxels import VoxelGrid, occupancy
from activehof.objects.mesh import sample_surface
from activehof.planning.episode import EpisodeSettings
from activehof.planning.options import ActiveHOFOptions
from activehof.planning.scene import PlanningScene, plan
from activehof.reconstruction.carving import (
    SilhouetteCarver,
    carve,
    measured_points,
    observed_free,
    solid_from_surface,
)
from activehof.reconstruction.depth_fusion import (
    DepthFusionConfig,
    fuse_depth,
    fuse_points,
    predicted_draws,
)

SIZE = 64


def open_cup() -> trimesh.Trimesh:
    """A 10 cm wide, 10 cm tall cylindrical cup with 8 mm walls, open at the top, on z = 0."""
    outer = trimesh.creation.cylinder(radius=0.05, height=0.10, sections=48)
    inner = trimesh.creation.cylinder(radius=0.042, height=0.10, sections=48)
    inner.apply_translation([0, 0, 0.008 + 1e-4])
    cup = outer.difference(inner)
    cup.apply_translation([0, 0, 0.05])
    return cup


@pytest.fixture(scope="module")
def cup() -> trimesh.Trimesh:
    return open_cup()


def view(mesh: trimesh.Trimesh, azimuth_deg: float, elevation_deg: float, radius: float = 0.45):
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    center = np.array([0.0, 0.0, 0.05])
    eye = center + radius * np.array([np.cos(a) * np.cos(e), np.sin(a) * np.cos(e), np.sin(e)])
    return SimulatedCamera(mesh, Intrinsics.square(SIZE)).capture(look_at(eye, center))


def test_free_space_in_front_outside_and_not_behind(box_mesh):
    obs = view(box_mesh, 0, 89)  # from (almost) straight above the 4 cm tall box
    pts = np.array([[0, 0, 0.10],    # between the camera and the top face: free
                    [0, 0, 0.02],    # inside the box, behind the measured top: unknown
                    [0, 0.07, 0.02],  # beside the box, outside its silhouette: free
                    [0, 0, 1.0]])    # behind the camera: unknown
    assert observed_free(pts, obs, tolerance=0.005).tolist() == [True, False, True, False]


def test_no_depth_reading_carves_only_by_silhouette(box_mesh):
    obs = view(box_mesh, 0, 89)
    obs.depth[:] = 0.0
    pts = np.array([[0, 0, 0.10], [0, 0.07, 0.02]])
    assert observed_free(pts, obs, tolerance=0.005).tolist() == [False, True]


def test_bad_carving_settings_are_refused(box_mesh):
    obs = view(box_mesh, 0, 60)
    with pytest.raises(ValueError, match="tolerance"):
        observed_free(np.zeros((1, 3)), obs, tolerance=-1.0)
    with pytest.raises(ValueError, match="margin"):
        observed_free(np.zeros((1, 3)), obs, tolerance=0.0, mask_margin=-1)


@settings(max_examples=12, deadline=None)
@given(azimuth=st.floats(-180, 180), elevation=st.floats(5, 85))
def test_the_true_surface_is_never_carved(cup, azimuth, elevation):
    """Carving may only remove empty space: every true surface point survives every view."""
    surface = sample_surface(cup, 2000, seed=0)[0]
    obs = view(cup, azimuth, elevation)
    assert not observed_free(surface, obs, tolerance=0.004).any()


def test_solid_from_a_sampled_sphere_fills_the_ball():
    grid = VoxelGrid.cube(np.zeros(3), 2.2, 24)
    sphere = trimesh.creation.icosphere(subdivisions=4)
    shell = occupancy(sample_surface(sphere, 6000, seed=1)[0], grid)
    solid = solid_from_surface(shell)
    inside = np.linalg.norm(grid.centers(), axis=1).reshape(grid.dims) < 0.9
    assert solid[inside].all()
    assert solid.sum() > 3 * shell.sum()
    assert not solid[np.linalg.norm(grid.centers(), axis=1).reshape(grid.dims) > 1.15].any()


def test_an_open_surface_stays_a_shell():
    grid = VoxelGrid.cube(np.zeros(3), 2.2, 24)
    sphere = sample_surface(trimesh.creation.icosphere(subdivisions=4), 6000, seed=1)[0]
    bowl = occupancy(sphere[sphere[:, 2] < 0.3], grid)
    assert solid_from_surface(bowl).sum() < 1.5 * bowl.sum()


def test_fusion_opens_a_predicted_lid(cup):
    """A prediction that closes the cup's opening (its convex hull) is carved open by a view
    from above, and the cavity's unseen walls appear as surface to plan for."""
    hull = sample_surface(cup.convex_hull, 12000, seed=2)[0]
    obs = view(cup, 30, 70)
    surface = fuse_depth(hull, [obs], DepthFusionConfig(resolution=40))
    assert surface.is_watertight
    belief = surface.vertices
    radial = np.linalg.norm(belief[:, :2], axis=1)
    lid = (radial < 0.03) & (belief[:, 2] > 0.095)
    assert not lid.any()
    cavity = (radial < 0.045) & (belief[:, 2] > 0.015) & (belief[:, 2] < 0.09)
    assert cavity.sum() > 100
    # Where the camera looked, the belief is the measured surface, up to the carving's
    # conservative margin (the 1.5-voxel tolerance plus a pixel's footprint on steep walls).
    voxel = (belief.max(axis=0) - belief.min(axis=0)).max() * 1.2 / 40
    distance, _ = cKDTree(belief).query(measured_points([obs]))
    assert np.median(distance) < 2.0 * voxel
    assert distance.max() < 3.5 * voxel
    assert np.all(belief[:, 2] >= -voxel)  # nothing below the table (but the voxel edge)


def test_fusion_without_any_object_left_is_an_error(box_mesh):
    obs = view(box_mesh, 0, 60)
    obs.mask[:] = False
    obs.depth[:] = 0.0
    blob = np.random.default_rng(0).normal(size=(500, 3)) * 0.01 + [0.0, 0.0, 0.03]
    with pytest.raises(ValueError, match="no surface"):
        fuse_depth(blob, [obs])


class HullPredictor:
    """Predicts the convex hull of the mesh: the closed blob a weak prior gives a cup."""

    num_views = 0

    def __init__(self, mesh: trimesh.Trimesh):
        self.hull = mesh.convex_hull

    def reset(self, origin=None) -> None:
        self.num_views = 0

    def add(self, observation) -> None:
        self.num_views += 1

    def sample(self, n: int, seed: int = 0) -> np.ndarray:
        return sample_surface(self.hull, n, seed=seed)[0]


def test_depth_fusion_plans_into_the_cavity(cup):
    """With a lidded prediction Algorithm 1 cannot see the cup's inside is unexplored; the
    depth-corrected shape can, so it needs fewer views to 90 % of the true surface."""
    scene = PlanningScene.from_mesh(cup, size=SIZE, gt_points=2000, gt_reference=128)
    views = {}
    for name in ("active-hof", "active-hof-depth"):
        views[name] = [plan(scene, name, EpisodeSettings(0.9, max_views=12, seed=seed,
                                                         candidates=24, stop="true"),
                            HullPredictor(cup))[0].views_to(0.9)
                       for seed in range(4)]
    assert None not in views["active-hof-depth"]
    assert sum(views["active-hof-depth"]) < sum(views["active-hof"])


def test_fused_points_keep_the_measurements_and_drop_what_was_seen_empty(cup):
    obs = view(cup, 30, 70)
    hull = sample_surface(cup.convex_hull, 6000, seed=3)[0]
    points = fuse_points(hull, [obs], 5000, seed=1)
    assert points.shape == (5000, 3)
    np.testing.assert_array_equal(points, fuse_points(hull, [obs], 5000, seed=1))
    # The hull's lid is seen to be empty space; the cup's inside, measured, is there instead.
    radial = np.linalg.norm(points[:, :2], axis=1)
    assert not ((radial < 0.03) & (points[:, 2] > 0.099)).any()
    measured = measured_points([obs])
    inside = measured[np.linalg.norm(measured[:, :2], axis=1) < 0.04]
    assert len(inside) > 10
    distance, _ = cKDTree(points).query(inside)
    assert np.median(distance) < 0.003
    with pytest.raises(ValueError, match="positive"):
        fuse_points(hull, [obs], 0)


def test_an_occluder_left_out_of_the_mask_carves_nothing_behind_it(box_mesh):
    obs = view(box_mesh, 0, 89)
    beside = np.array([[0, 0.07, 0.02]])  # off the box's silhouette, in empty space
    assert observed_free(beside, obs, tolerance=0.005).all()
    uv, z = project(beside, obs.camera_to_world, obs.intrinsics)
    u, v = uv[0].astype(int)
    obs.depth[v, u] = z[0] - 0.05  # something unsegmented in front of that point
    assert not observed_free(beside, obs, tolerance=0.005).any()
    obs.depth[v, u] = z[0] + 0.05  # the table behind it: the ray passed the point
    assert observed_free(beside, obs, tolerance=0.005).all()


def test_belief_surface_lies_on_the_voxel_faces_and_faces_outwards():
    box = trimesh.creation.box((0.08, 0.05, 0.04))
    box.apply_translation([0, 0, 0.05])
    predicted = sample_surface(box, 20000, seed=0)[0]
    config = DepthFusionConfig(resolution=32)
    surface = fuse_depth(predicted, [], config)
    grid = VoxelGrid.bounding_cube(predicted, 32, pad=0.1)
    ijk = grid.indices(predicted)
    lo = np.asarray(grid.origin) + ijk.min(axis=0) * grid.voxel_size
    hi = np.asarray(grid.origin) + (ijk.max(axis=0) + 1) * grid.voxel_size
    np.testing.assert_allclose(surface.bounds, [lo, hi], atol=1e-9)
    assert surface.volume > 0  # outward normals
    assert abs(surface.volume - np.prod(hi - lo)) < 0.05 * np.prod(hi - lo)  # filled solid


def test_silhouette_fusion_reads_no_depth_and_trims_the_blob_to_the_visual_hull(cup):
    """A silhouette carver (active-hof-hull): a blob much larger than the cup is cut down to the
    cup's visual hull by the masks alone, the depth is never read, and (masks cannot show a
    cavity) the lid over the opening stays."""
    blob = sample_surface(trimesh.creation.icosphere(3, radius=0.12), 12000, seed=0)[0]
    blob += [0.0, 0.0, 0.05]
    views = [view(cup, azimuth, 10) for azimuth in (0, 90, 180, 270)] + [view(cup, 30, 70)]
    config = DepthFusionConfig(resolution=40, carver=SilhouetteCarver())
    surface = fuse_depth(blob, views, config)
    assert surface.is_watertight
    radial = np.linalg.norm(surface.vertices[:, :2], axis=1)
    voxel = 0.24 * 1.2 / 40
    assert radial.max() < 0.05 + 3 * voxel  # the cup's 5 cm radius, not the blob's 12 cm
    assert surface.vertices[:, 2].max() < 0.10 + 3 * voxel
    assert ((radial < 0.03) & (surface.vertices[:, 2] > 0.09)).any()  # the lid is kept
    for o in views:
        o.depth[:] = np.random.default_rng(1).uniform(0.0, 1.0, o.depth.shape)
    np.testing.assert_array_equal(fuse_depth(blob, views, config).vertices, surface.vertices)
    # Points of the blob's surface all lie outside the hull; most of the cup's own hull is kept.
    hull = sample_surface(cup.convex_hull, 3000, seed=0)[0]
    assert len(np.unique(fuse_points(hull, views, 3000, seed=0, config=config), axis=0)) > 1500
    with pytest.raises(ValueError, match="no points"):
        fuse_points(blob, views, 3000, config=config)


def test_only_a_silhouette_reconstruction_draws_extra_predicted_points():
    assert predicted_draws(500, DepthFusionConfig()) == 500
    assert predicted_draws(500, DepthFusionConfig(carver=SilhouetteCarver())) == 1000


def test_carve_fraction_keeps_what_only_a_few_masks_call_empty(box_mesh):
    """A point that one of four images shows to be empty is carved by any single image
    (fraction 0) but kept when carving needs more than 30 % of the images that see it."""
    honest = view(box_mesh, 0, 89)
    honest.depth[:] = 0.0
    blind = [replace(honest, mask=np.ones_like(honest.mask)) for _ in range(3)]  # all object
    beside = np.array([[0, 0.07, 0.02], [0, 0, 5.0]])  # off the box; behind the camera
    assert carve(beside, [honest, *blind], 0.005).tolist() == [False, True]
    assert carve(beside, [honest, *blind], 0.005, carve_fraction=0.2).tolist() == [False, True]
    assert carve(beside, [honest, *blind], 0.005, carve_fraction=0.3).tolist() == [True, True]
    with pytest.raises(ValueError, match="carve fraction"):
        carve(beside, [honest], 0.005, carve_fraction=1.0)
    with pytest.raises(ValueError, match=r"carve_fraction must be in \[0, 1\), got -0.1"):
        ActiveHOFOptions(carve_fraction=-0.1)


def test_a_voxel_hidden_behind_the_measured_surface_does_not_vote(box_mesh):
    """Inside the box, behind its measured top, a point says nothing to the views from above;
    the one image that shows it empty decides, whatever the fraction."""
    above = view(box_mesh, 0, 89)
    empty = replace(above, mask=np.zeros_like(above.mask), depth=np.zeros_like(above.depth))
    inside = np.array([[0, 0, 0.02]])
    assert carve(inside, [above, above], 0.005, carve_fraction=0.5).tolist() == [True]
    assert carve(inside, [above, above, empty], 0.005, carve_fraction=0.5).tolist() == [False]
