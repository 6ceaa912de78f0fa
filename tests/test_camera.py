import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from activehof.geometry.camera import (
    Intrinsics,
    backproject_depth,
    invert_rigid,
    look_at,
    project,
    unproject,
    world_to_camera,
)

coords = st.floats(-2.0, 2.0, allow_nan=False)
point = st.tuples(coords, coords, coords).map(np.array)


def test_d435_defaults_and_square_crop():
    k = Intrinsics.realsense_d435()
    assert (k.width, k.height, k.fx, k.fy) == (640, 480, 615.0, 615.0)
    s = Intrinsics.square(128)
    assert (s.width, s.height) == (128, 128)
    # the square crop keeps the D435's vertical field of view
    assert np.isclose(s.half_fov[1], k.half_fov[1])
    assert np.isclose(s.cx, 64.0) and np.isclose(s.fx, 615.0 * 128 / 480)


@settings(max_examples=60, deadline=None)
@given(eye=point, target=point)
def test_look_at_points_optical_axis_at_target(eye, target):
    if np.linalg.norm(eye - target) < 1e-3:
        return
    pose = look_at(eye, target)
    rot = pose[:3, :3]
    assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-9)
    assert np.isclose(np.linalg.det(rot), 1.0)
    assert np.allclose(pose[:3, 3], eye)
    axis = (target - eye) / np.linalg.norm(target - eye)
    assert np.allclose(rot[:, 2], axis, atol=1e-9)
    # image rows (+y) never point up in the world
    assert rot[2, 1] <= 1e-9
    # the target projects onto the principal point
    k = Intrinsics.square(64)
    uv, depth = project(target[None], pose, k)
    assert depth[0] > 0 and np.allclose(uv[0], [k.cx, k.cy], atol=1e-6)


def test_look_at_straight_down_is_defined():
    pose = look_at(np.array([0, 0, 1.0]), np.zeros(3))
    assert np.allclose(pose[:3, 2], [0, 0, -1])
    assert np.isclose(np.linalg.det(pose[:3, :3]), 1.0)


def test_look_at_horizontal_convention():
    # looking along +x with z up: right is -y, down is -z (OpenCV frame)
    pose = look_at(np.array([-1.0, 0, 0]), np.zeros(3))
    assert np.allclose(pose[:3, 0], [0, -1, 0])
    assert np.allclose(pose[:3, 1], [0, 0, -1])


@settings(max_examples=60, deadline=None)
@given(eye=point, u=st.floats(0, 127), v=st.floats(0, 127), z=st.floats(0.05, 5.0))
def test_project_unproject_round_trip(eye, u, v, z):
    if np.linalg.norm(eye) < 1e-2:
        return
    pose = look_at(eye, np.zeros(3))
    k = Intrinsics.square(128)
    world = unproject(np.array([[u, v]]), np.array([z]), pose, k)
    uv, depth = project(world, pose, k)
    assert np.allclose(uv, [[u, v]], atol=1e-6) and np.allclose(depth, [z])


def test_world_to_camera_inverts_pose():
    pose = look_at(np.array([0.3, -0.2, 0.4]), np.array([0.0, 0.0, 0.05]))
    assert np.allclose(world_to_camera(pose) @ pose, np.eye(4), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 5),
       scale=st.sampled_from([1e-3, 1.0, 1e3]))
def test_invert_rigid_is_the_inverse_of_random_rigid_transforms(seed, count, scale):
    """T @ inv(T) = inv(T) @ T = I for random rigid T, one or a batch at once, and the same as
    the general inverse (which the robot cell used before)."""
    rng = np.random.default_rng(seed)
    transforms = np.tile(np.eye(4), (count, 1, 1))
    transforms[:, :3, :3] = Rotation.random(count, random_state=seed).as_matrix()
    transforms[:, :3, 3] = rng.normal(size=(count, 3)) * scale
    inverse = invert_rigid(transforms)
    eye = np.broadcast_to(np.eye(4), inverse.shape)
    tol = 1e-12 * max(scale, 1.0)
    np.testing.assert_allclose(transforms @ inverse, eye, atol=tol)
    np.testing.assert_allclose(inverse @ transforms, eye, atol=tol)
    np.testing.assert_allclose(inverse, np.linalg.inv(transforms), atol=tol)
    np.testing.assert_array_equal(invert_rigid(transforms[0]), inverse[0])  # batch = one by one
    np.testing.assert_array_equal(inverse[:, 3], np.broadcast_to([0.0, 0, 0, 1], (count, 4)))


def test_backproject_depth_plane():
    k = Intrinsics.square(32)
    pose = look_at(np.array([0, 0, 1.0]), np.zeros(3))
    depth = np.full((32, 32), 1.0, dtype=np.float32)
    depth[0, 0] = 0  # no reading
    pts = backproject_depth(depth, pose, k)
    assert len(pts) == 32 * 32 - 1
    assert np.allclose(pts[:, 2], 0.0, atol=1e-9)
