import numpy as np
import pytest

from activehof.capture import DepthNoise, Lighting, Observation, SimulatedCamera
from activehof.geometry.camera import Intrinsics, backproject_depth, look_at
from activehof.geometry.raycast import MeshRaycaster
from activehof.objects.mesh import load_mesh


def _pose(center, radius=0.5, az=0.7, el=0.6):
    eye = np.asarray(center) + radius * np.array(
        [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return look_at(eye, center)


def test_depth_matches_ray_cast_ground_truth(real_meshes):
    for path in real_meshes:
        mesh = load_mesh(path)
        center = mesh.bounds.mean(axis=0)
        cam = SimulatedCamera(mesh, Intrinsics.square(64), supersample=2)
        obs = cam.capture(_pose(center))
        assert obs.mask.any(), path
        assert np.all(obs.depth[obs.mask] > 0) and np.all(obs.depth[~obs.mask] == 0)
        # every masked pixel back-projects onto the mesh surface
        pts = backproject_depth(obs.depth, obs.camera_to_world, obs.intrinsics, obs.mask)
        _, dist, _ = __import__("trimesh").proximity.closest_point(mesh, pts)
        assert np.percentile(dist, 99) < 1e-4, path


def test_depth_is_z_depth_of_a_plane(box_mesh):
    # camera straight above the box top (z = 0.04) at height 0.54: z-depth is 0.5 everywhere
    cam = SimulatedCamera(box_mesh, Intrinsics.square(32), supersample=1)
    obs = cam.capture(look_at(np.array([0, 0, 0.54]), np.array([0, 0, 0.0])))
    assert np.allclose(obs.depth[obs.mask], 0.5, atol=1e-5)


def test_texture_colours_reach_the_image(real_dev):
    mesh = load_mesh(real_dev / "fruit-ycb-banana" / "mesh.obj")
    cam = SimulatedCamera(mesh, Intrinsics.square(64), lighting=Lighting(ambient=1, diffuse=0,
                                                                          headlight=0))
    obs = cam.capture(look_at(np.array([0, 0, 0.5]), mesh.bounds.mean(axis=0)))
    mean = obs.rgb[obs.mask].mean(axis=0)
    assert mean[0] > mean[2] + 60 and mean[1] > mean[2] + 40  # banana yellow, not flat grey


def test_table_is_seen_but_not_masked(box_mesh):
    cam = SimulatedCamera(box_mesh, Intrinsics.square(32), table=True)
    obs = cam.capture(_pose(np.array([0, 0, 0.02])))
    table = ~obs.mask & (obs.depth > 0)
    assert table.mean() > 0.3 and obs.mask.any()
    assert obs.rgb[table].mean() > 30


def test_supersampling_smooths_edges(box_mesh):
    pose = _pose(np.array([0, 0, 0.02]))
    hard = SimulatedCamera(box_mesh, Intrinsics.square(48), supersample=1).capture(pose)
    soft = SimulatedCamera(box_mesh, Intrinsics.square(48), supersample=3).capture(pose)
    assert len(np.unique(soft.rgb)) > len(np.unique(hard.rgb))


def test_depth_noise_grows_with_distance():
    rng = np.random.default_rng(0)
    depth = np.concatenate([np.full((64, 64), 0.3), np.full((64, 64), 1.0)]).astype(np.float32)
    noisy = DepthNoise(edge_dropout=0, random_dropout=0, quantization=0).apply(depth, rng)
    near, far = noisy[:64][8:-8, 8:-8] - 0.3, noisy[64:][8:-8, 8:-8] - 1.0
    assert far.std() > 5 * near.std() and abs(far.mean()) < 1e-3
    holes = DepthNoise(random_dropout=0.2).apply(depth, rng)
    assert 0.1 < (holes == 0).mean() < 0.35


def test_observation_validates_shapes():
    k = Intrinsics.square(8)
    with pytest.raises(ValueError, match="uint8"):
        Observation(np.zeros((8, 8, 3)), np.zeros((8, 8), bool), np.zeros((8, 8)), k, np.eye(4))
    with pytest.raises(ValueError, match="intrinsics"):
        Observation(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), bool), np.zeros((4, 4)), k,
                    np.eye(4))


def test_raycaster_reports_misses(box_mesh):
    hits = MeshRaycaster(box_mesh).cast(np.array([[0, 0, 1.0], [5, 5, 5]]),
                                        np.array([[0, 0, -1.0], [0, 0, 1.0]]))
    assert hits.hit.tolist() == [True, False] and hits.triangle[1] == -1
    assert np.isclose(hits.t[0], 0.96, atol=1e-5)
