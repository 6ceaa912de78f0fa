"""The robot cell: Jaco2 kinematics on Pinocchio, IK, reachability, depth segmentation, motion
cost, and the adapter Sensor."""

from __future__ import annotations

import math
import runpy
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st

pytest.importorskip("pinocchio")

from activehof.capture import DepthNoise, Sensor, SimulatedCamera  # noqa: E402
from activehof.geometry.camera import Intrinsics, look_at  # noqa: E402
from activehof.geometry.viewspace import ViewSpace  # noqa: E402
from activehof.objects.mesh import load_mesh, object_center  # noqa: E402
from activehof.planning.base import FixedCandidates  # noqa: E402
from activehof.robot import (  # noqa: E402
    JACO2_HOME,
    JACO2_JOINTS,
    ArmModel,
    CellConfig,
    IKConfig,
    PlaneModel,
    ReachableCandidates,
    RobotCell,
    UnreachablePoseError,
    Workspace,
    candidate_costs,
    first_reachable_pose,
    fit_table_plane,
    mask_iou,
    motion_cost,
    path_cost,
    reachable,
    segment_table_object,
    step_costs,
    utility,
)

REAL_DEV = Path(__file__).resolve().parents[2] / "shared/data/real-dev"
ARM = ArmModel.jaco2(CellConfig().hand_eye())


def dh_matrix(alpha: float, a: float, d: float, theta: float) -> np.ndarray:
    """Classic DH: Rz(theta) Tz(d) Tx(a) Rx(alpha), written out (the textbook matrix)."""
    ct, st_, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st_ * ca, st_ * sa, a * ct], [st_, ct * ca, -ct * sa, a * st_],
                     [0, sa, ca, d], [0, 0, 0, 1]])


def dh_flange(q: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    for joint, qi in zip(JACO2_JOINTS, q, strict=True):
        out = out @ dh_matrix(joint.alpha, joint.a, joint.d, joint.sign * qi + joint.offset)
    return out


def random_q(seed: int) -> np.ndarray:
    return ARM.random_configurations(1, np.random.default_rng(seed))[0]


# --- kinematics -----------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_pinocchio_model_matches_the_dh_table(seed):
    q = random_q(seed)
    np.testing.assert_allclose(ARM.fk(q, "flange"), dh_flange(q), atol=1e-12)
    np.testing.assert_allclose(ARM.fk(q), dh_flange(q) @ ARM.camera_to_flange, atol=1e-12)


def test_home_position_is_kinovas_published_home():
    # Kinova's Jaco2 home: the hand at about (0.21, -0.26, 0.51) m, pointing forward.
    flange = ARM.fk(np.array(JACO2_HOME), "flange")
    np.testing.assert_allclose(flange[:3, 3], [0.21, -0.26, 0.51], atol=0.02)
    assert flange[2, 2] == pytest.approx(0.0, abs=0.1)  # approach axis horizontal


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000))
def test_jacobian_matches_finite_differences(seed):
    q = random_q(seed)
    jac = ARM.jacobian(q)
    pose = ARM.fk(q)
    eps = 1e-6
    for j in range(ARM.dof):
        dq = np.zeros(ARM.dof)
        dq[j] = eps
        moved = ARM.fk(q + dq)
        v_local = pose[:3, :3].T @ (moved[:3, 3] - pose[:3, 3]) / eps
        np.testing.assert_allclose(jac[:3, j], v_local, atol=1e-5)


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 10_000))
@example(2731)  # missed with 6 random restarts; IKConfig's 20 solve it
def test_ik_round_trip(seed):
    q_true = random_q(seed)
    target = ARM.fk(q_true)
    result = ARM.ik(target, seeds=random_q(seed + 1)[None])
    assert result.success
    assert ARM.within_limits(result.q)
    reached = ARM.fk(result.q)
    assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) <= 1e-3
    rot = reached[:3, :3].T @ target[:3, :3]
    assert math.acos(np.clip((np.trace(rot) - 1) / 2, -1, 1)) <= math.radians(0.5)


def test_ik_respects_joint_limits_and_reports_failure():
    q = np.array(JACO2_HOME)
    assert ARM.within_limits(ARM.ik(ARM.fk(q)).q)
    far = np.eye(4)
    far[:3, 3] = [2.0, 0.0, 0.3]
    result = ARM.ik(far, config=IKConfig(restarts=1))
    assert not result.success and result.pos_err > 0.5


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(-20, 20))
def test_unwrap_near_keeps_the_pose_and_moves_continuous_joints_least(seed, shift):
    q, ref = random_q(seed), random_q(seed + 7) + shift * ARM.continuous
    near = ARM.unwrap_near(q, ref)
    np.testing.assert_allclose(ARM.fk(near), ARM.fk(q), atol=1e-9)
    assert np.all(np.abs(near - ref)[ARM.continuous] <= math.pi + 1e-9)
    np.testing.assert_array_equal(near[~ARM.continuous], q[~ARM.continuous])


# --- reachability ---------------------------------------------------------------------------

def test_reachability_keeps_reachable_and_rejects_far_and_below_table_poses():
    home_camera = ARM.fk(np.array(JACO2_HOME))
    too_far = look_at(np.array([1.6, 0.0, 0.4]), np.array([2.0, 0.0, 0.0]))
    below = look_at(np.array([0.45, 0.0, 0.02]), np.array([0.8, 0.0, 0.02]))
    workspace = Workspace(table_z=0.0, clearance=0.05)
    result = reachable(ARM, np.stack([home_camera, too_far, below]), workspace,
                       q_ref=np.array(JACO2_HOME))
    assert result.mask.tolist() == [True, False, False]
    assert result.reason.tolist() == ["ok", "no_ik", "collision"]
    assert result.n_unreachable == 2 and np.isnan(result.q[1:]).all()
    np.testing.assert_allclose(ARM.fk(result.q[0]), home_camera, atol=2e-3)
    # Without a table the low pose is reachable: it was the table that ruled it out.
    free = reachable(ARM, below[None], Workspace(table_z=-1.0, clearance=0.0))
    assert free.mask[0]
    assert (ARM.chain_points(free.q[0])[:, 2] < 0.05).any()


def test_keep_out_sphere_rejects_poses_inside_the_object():
    inside = look_at(np.array([0.5, 0.0, 0.15]), np.array([0.5, 0.0, 0.0]) + [0.01, 0, 0])
    workspace = Workspace(keep_out_center=(0.5, 0.0, 0.1), keep_out_radius=0.12)
    assert reachable(ARM, inside[None], workspace).reason.tolist() == ["collision"]
    assert reachable(ARM, inside[None], Workspace()).mask[0]


# --- segmentation ---------------------------------------------------------------------------

@settings(max_examples=20, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(0.2, 1.0))
def test_plane_fit_recovers_a_plane_with_outliers(nx, ny, height):
    rng = np.random.default_rng(0)
    normal = np.array([nx, ny, -1.0]) / np.linalg.norm([nx, ny, -1.0])
    basis = np.linalg.svd(normal[None])[2][1:]
    points = (rng.uniform(-0.3, 0.3, (600, 2)) @ basis) - height * normal
    # An "object": points 2-20 cm off the plane, towards the camera.
    outliers = points[:150] + rng.uniform(0.02, 0.2, (150, 1)) * normal
    plane = fit_table_plane(np.concatenate([points, outliers]))
    assert abs(abs(plane.normal @ normal) - 1) < 1e-6
    assert plane.offset == pytest.approx(height, abs=1e-6)  # camera side is positive
    assert PlaneModel.from_estimate(points[:2]).normal is None  # too few points: no plane


@pytest.fixture(scope="module")
def box_scene():
    box = trimesh.creation.box(extents=(0.12, 0.08, 0.15))
    box.apply_translation([0, 0, 0.075])
    k = Intrinsics.square(96)
    vs = ViewSpace(center=(0.0, 0.0, 0.075), radius=0.4)
    return box, k, vs.poses(vs.fibonacci(6))


@pytest.mark.parametrize("noise", [None, DepthNoise()], ids=["exact", "realsense"])
def test_plane_segmentation_of_a_synthetic_scene(box_scene, noise):
    box, k, poses = box_scene
    camera = SimulatedCamera(box, k, table=True, depth_noise=noise, seed=3)
    ious = []
    for pose in poses:
        obs = camera.capture(pose)
        seg = segment_table_object(obs.depth, k, pose)
        ious.append(mask_iou(seg.mask, obs.mask))
        assert seg.table.sum() > 0.3 * seg.table.size  # most of the image is table
    floor = 0.9 if noise is None else 0.85
    print(f"box scene mask IoU ({'exact' if noise is None else 'noisy'} depth): "
          f"mean {np.mean(ious):.3f}, min {np.min(ious):.3f}")
    assert min(ious) >= floor


def test_segmentation_of_an_empty_table_is_empty(box_scene):
    box, k, _ = box_scene
    camera = SimulatedCamera(box, k, table=True)
    pose = look_at(np.array([1.0, 0.0, 0.5]), np.array([1.0, 0.4, 0.0]))  # away from the box
    obs = camera.capture(pose)
    assert not obs.mask.any()
    assert not segment_table_object(obs.depth, k, pose).mask.any()
    with pytest.raises(ValueError, match="depth image"):
        segment_table_object(np.zeros((96, 96), np.float32), k)


@pytest.mark.skipif(not REAL_DEV.exists(), reason="real-dev meshes not available")
def test_segmentation_on_a_real_dev_mesh():
    mesh = load_mesh(REAL_DEV / "mug-pybullet-mug/mesh.obj")  # a handle with a hole
    k = Intrinsics.square(96)
    vs = ViewSpace(center=tuple(object_center(mesh)), radius=0.3)
    camera = SimulatedCamera(mesh, k, table=True, depth_noise=DepthNoise(), seed=0)
    for pose in vs.poses(vs.fibonacci(4)):
        obs = camera.capture(pose)
        assert mask_iou(segment_table_object(obs.depth, k, pose).mask, obs.mask) >= 0.85


def test_mask_iou():
    a = np.zeros((4, 4), bool)
    b = a.copy()
    assert mask_iou(a, b) == 1.0
    a[:2], b[1:3] = True, True
    assert mask_iou(a, b) == pytest.approx(4 / 12)
    with pytest.raises(ValueError, match="one shape"):
        mask_iou(a, b[:2])


# --- motion cost ----------------------------------------------------------------------------

def test_motion_cost_of_a_known_path():
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, -2.0, 0.5]])
    np.testing.assert_allclose(step_costs(path), [1.0, 2.5])
    assert path_cost(path) == pytest.approx(3.5)
    assert path_cost(path, "l2") == pytest.approx(1.0 + math.sqrt(4.25))
    assert path_cost(path, "linf") == pytest.approx(3.0)
    assert path_cost(path, weights=np.array([2.0, 1.0, 0.0])) == pytest.approx(4.0)
    assert path_cost(path[:1]) == 0.0
    # A continuous joint from 3.0 to -3.0 takes the short way round (2 pi - 6).
    wrap = np.array([[3.0], [-3.0]])
    assert path_cost(wrap, continuous=np.array([True])) == pytest.approx(2 * math.pi - 6)
    assert path_cost(wrap) == pytest.approx(6.0)
    with pytest.raises(ValueError, match="norm"):
        motion_cost(np.ones(3), "l3")


def test_candidate_costs_and_utility():
    costs = candidate_costs(np.zeros(2), np.array([[1.0, 1.0], [np.nan, np.nan], [0.0, 0.5]]))
    np.testing.assert_allclose(costs, [2.0, np.inf, 0.5])
    u = utility(np.array([0.3, 0.9, 0.2]), costs, weight=0.1)
    np.testing.assert_allclose(u, [0.1, -np.inf, 0.15])
    assert int(np.argmax(u)) == 2  # the cheap move wins over the slightly larger gain
    with pytest.raises(ValueError, match=">= 0"):
        utility(u, costs, -1.0)


# --- the cell as a Sensor -------------------------------------------------------------------

@pytest.fixture(scope="module")
def cell():
    box = trimesh.creation.box(extents=(0.1, 0.08, 0.12))
    box.apply_translation([0, 0, 0.06])
    return RobotCell(box, intrinsics=Intrinsics.square(64))


def test_cell_captures_segmented_views_and_counts_motion(cell):
    assert isinstance(cell, Sensor)
    vs = ViewSpace(center=(0.0, 0.0, 0.06), radius=0.35)
    poses = vs.poses(vs.fibonacci(24))
    result = cell.reachable(poses)
    assert 0 < result.mask.sum() < len(poses)  # the far side of the object is out of reach
    far_side = poses[:, 0, 3] > 0.2  # cameras beyond the object, looking back at the base
    assert not result.mask[far_side].any()
    cell.reset_motion()
    chosen = poses[result.mask][:3]
    for pose in chosen:
        obs = cell.capture(pose)
        np.testing.assert_allclose(obs.camera_to_world, pose, atol=3e-3)
        assert mask_iou(obs.mask, cell.last_true_mask) >= 0.85
        assert not np.array_equal(obs.mask, cell.last_true_mask)  # segmented, not the truth
    assert len(cell.view_joints) == 3
    assert cell.motion_cost() == pytest.approx(float(np.abs(np.diff(
        np.array(cell.view_joints), axis=0)).sum()))
    behind = look_at(np.array([0.45, 0.0, 0.1]), np.array([0.0, 0.0, 0.06]))
    costs = cell.candidate_costs(np.stack([chosen[-1], chosen[0], behind]))
    assert costs[0] < 0.01  # already there
    assert 0.01 < costs[1] < np.inf and costs[2] == np.inf
    # Tour costs: the current joints as node 0, then the poses; row 0 prices the same moves.
    tour = cell.tour_costs(np.stack([chosen[-1], chosen[0], behind]))
    assert tour.shape == (4, 4) and np.allclose(np.diag(tour[:3, :3]), 0.0)
    np.testing.assert_allclose(tour[0, 1:3], costs[:2], atol=1e-6)
    np.testing.assert_allclose(tour[:3, :3], tour[:3, :3].T)  # an L1 move costs both ways
    assert np.isinf(tour[3, :]).all() and np.isinf(tour[:, 3]).all()  # behind: unreachable
    # Between the two views taken, the cost is that of the move the arm made.
    assert tour[1, 2] == pytest.approx(float(np.abs(cell.view_joints[-1]
                                                    - cell.view_joints[0]).sum()), rel=0.05)


def test_cell_refuses_unreachable_poses_and_candidates_are_filtered(cell):
    behind = look_at(np.array([0.45, 0.0, 0.1]), np.array([0.0, 0.0, 0.06]))
    with pytest.raises(UnreachablePoseError, match="cannot reach"):
        cell.capture(behind)
    vs = ViewSpace(center=(0.0, 0.0, 0.06), radius=0.35)
    source = ReachableCandidates(FixedCandidates(vs.poses(vs.fibonacci(12))), cell)
    kept = source(1)
    assert 0 < len(kept) < 12 and source.unreachable == 12 - len(kept)
    assert len(source(2)) == len(kept) and source.log[1].seconds == 0.0  # remembered
    with pytest.raises(ValueError, match="outside the limits"):
        cell.move_to(np.zeros(6))  # joint 2 at 0 is beyond its 47-degree stop
    start = first_reachable_pose(vs, cell, seed=3)
    assert vs.contains(start[None, :3, 3])[0] and cell.reachable(start[None]).mask[0]


def test_a_robot_episodes_results_come_from_its_log(cell):
    """The cell is the scene's sensor and its reach; the episode log, an observer of the
    episode, sees every view and gives the robot's counters."""
    from dataclasses import replace

    from activehof.planning import EpisodeSettings, GroundTruth
    from activehof.planning.scene import PlanningScene, episode_views, plan, planner_spec
    from activehof.robot import RobotEpisodeLog

    box = trimesh.creation.box(extents=(0.1, 0.08, 0.12))  # the cell's object
    box.apply_translation([0, 0, 0.06])
    vs = ViewSpace(center=(0.0, 0.0, 0.06), radius=0.35)
    truth = GroundTruth(box, vs, cell.intrinsics, 600, 48)
    scene = PlanningScene(box, cell.intrinsics, vs, cell, truth)
    assert scene.reach is cell
    settings = EpisodeSettings(alpha=1.0, max_views=3, candidates=8, stop="true")
    views = episode_views(scene, planner_spec("uniform"), settings)
    assert isinstance(views.candidates, ReachableCandidates)
    log = RobotEpisodeLog(cell, views.candidates)
    cell.capture(views.first)  # joints of an earlier episode: the log starts afresh
    record, _ = plan(scene, "uniform", settings, None, replace(views, observers=(log,)))
    assert log.record is record and len(log.views) == record.views == 3
    assert log.steps == len(views.candidates.log) == 2
    assert log.unreachable == views.candidates.unreachable
    assert log.offered == sum(e.candidates for e in views.candidates.log) == 16
    assert len(log.joints) == record.views and log.motion_cost() == cell.motion_cost() > 0
    np.testing.assert_allclose(log.step_costs().sum(), log.motion_cost())
    assert len(log.segmentation_ious) == 3 and min(log.segmentation_ious) >= 0.85


@pytest.mark.skipif(not REAL_DEV.exists(), reason="real-dev meshes not available")
def test_real_robot_adapter_example_runs(capsys):
    example = Path(__file__).resolve().parents[1] / "examples/real_robot_adapter.py"
    namespace = runpy.run_path(str(example))
    namespace["main"](["--mesh", str(REAL_DEV / "other-pybullet-duck/mesh.obj"), "--views", "2",
                       "--candidates", "6"])
    out = capsys.readouterr().out
    assert "views: 2" in out and "motion cost" in out and "segmentation IoU" in out


def test_object_yaw_moves_the_base_around_the_object():
    config = CellConfig(object_position=(0.5, 0.1, 0.0), object_yaw_deg=90.0)
    base = config.base_to_world()
    # The object's origin sits at (0.5, 0.1, 0) in the base frame.
    np.testing.assert_allclose(np.linalg.inv(base)[:3, 3], [0.5, 0.1, 0.0], atol=1e-12)
    # The base is 0.51 m from the object, on the table plane.
    assert np.linalg.norm(base[:3, 3]) == pytest.approx(math.hypot(0.5, 0.1))
    assert base[2, 3] == pytest.approx(0.0)
