"""Real robots: the adapter protocol a user implements, and the Sensor built on it.

A user wraps their arm and wrist camera in a :class:`RobotAdapter` (three methods: read the
joints, move to joints, grab an RGB-D frame); :class:`RobotSensor` turns it into a
:class:`~activehof.capture.sensor.Sensor` for the planning loop: it solves IK for each requested
camera pose with the arm's :class:`~activehof.robot.arm.ArmModel`, rejects poses the arm cannot
reach, moves, captures, segments the object from depth (table-plane subtraction) and reports the
pose the arm actually reached (FK of the measured joints). The simulated cell
(:class:`~activehof.robot.cell.RobotCell`) is the same Sensor over a simulated adapter.

Frames: camera poses are ``camera_to_world`` (4, 4) in the object-centred world frame of
docs/conventions.md; ``base_to_world`` places the robot base in it. Shapes: n poses; dof joints.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from activehof.capture.sensor import Observation
from activehof.geometry.camera import Intrinsics, invert_rigid
from activehof.planning.reachable import UnreachablePoseError
from activehof.robot.arm import ArmModel, IKConfig
from activehof.robot.motion import candidate_costs, path_cost, step_costs
from activehof.robot.reach import (
    REACH_IK,
    ReachResult,
    Workspace,
    reachable,
    solve_reachable,
)
from activehof.robot.segmentation import Segmentation, SegmentationConfig, segment_table_object


@runtime_checkable
class RobotAdapter(Protocol):
    """What a real arm + wrist camera must provide (see examples/real_robot_adapter.py).

    Joint angles are in the convention of the :class:`ArmModel` used with it (for the Jaco2:
    Kinova's actuator angles in radians, as the Kinova API reports them).
    """

    intrinsics: Intrinsics
    """The colour camera's intrinsics; depth must be registered to the colour image."""

    def joint_positions(self) -> np.ndarray:
        """The arm's current joint angles (dof,), radians."""
        ...

    def move_to_joints(self, q: np.ndarray) -> np.ndarray:
        """Move to joint angles q (dof,), block until there (and still), return the measured
        joints (dof,). Continuous joints are given unwrapped next to the current ones, so a
        multi-turn actuator commanded to q takes the short way."""
        ...

    def capture_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        """One frame: rgb (H, W, 3) uint8 and z-depth (H, W) float32 in metres (0 = no reading),
        registered to the colour camera."""
        ...


class RobotSensor:
    """A :class:`~activehof.capture.sensor.Sensor` over a :class:`RobotAdapter`.

    adapter: the robot. arm: its kinematics with the hand-eye transform. base_to_world: (4, 4)
    pose of the robot base in the world (object) frame. workspace: obstacles, base frame.
    ``view_joints`` lists the measured joints at every capture; its joint-space length is the
    episode's motion cost (:meth:`motion_cost`; the move to the first view is not counted).
    nearest: move to the IK solution closest to the current joints among all seeds (slower
    than the first solution found, and shorter moves).
    """

    def __init__(self, adapter: RobotAdapter, arm: ArmModel, base_to_world: np.ndarray,
                 workspace: Workspace | None = None, ik: IKConfig | None = None,
                 segmentation: SegmentationConfig | None = None, motion_norm: str = "l1",
                 nearest: bool = True):
        if not isinstance(adapter, RobotAdapter):
            raise TypeError("adapter must implement RobotAdapter: intrinsics, joint_positions(), "
                            "move_to_joints(q) and capture_rgbd()")
        self.adapter, self.arm = adapter, arm
        self.base_to_world = np.asarray(base_to_world, float)
        if self.base_to_world.shape != (4, 4):
            raise ValueError("base_to_world must be a 4x4 transform")
        self.world_to_base = invert_rigid(self.base_to_world)
        self.workspace = workspace or Workspace()
        self.ik = ik or REACH_IK
        self.segmentation = segmentation or SegmentationConfig()
        self.motion_norm = motion_norm
        self.nearest = bool(nearest)
        self.intrinsics = adapter.intrinsics
        self.view_joints: list[np.ndarray] = []
        self.last_segmentation: Segmentation | None = None

    # --- planning-side queries --------------------------------------------------------------
    def to_base(self, poses: np.ndarray) -> np.ndarray:
        """World camera poses (..., 4, 4) -> the same poses in the base frame."""
        return self.world_to_base @ np.asarray(poses, float)

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """World camera_to_world (4, 4) of the camera at joints q (dof,)."""
        return self.base_to_world @ self.arm.fk(q)

    def reachable(self, poses: np.ndarray, nearest: bool = False) -> ReachResult:
        """Which world camera poses (n, 4, 4) the arm reaches from its current joints:
        ``.mask`` (n,), ``.q`` (n, dof) with NaN rows where not, ``.reason`` (n,).
        nearest: return the solutions a move would take (see the class), not the first found."""
        return reachable(self.arm, self.to_base(poses), self.workspace,
                         self.adapter.joint_positions(), self.ik, nearest)

    def candidate_costs(self, poses: np.ndarray) -> np.ndarray:
        """Motion cost (n,) from the current joints to each pose (n, 4, 4), the move
        :meth:`capture` would make; inf where unreachable."""
        result = self.reachable(poses, nearest=self.nearest)
        return candidate_costs(self.adapter.joint_positions(), result.q, self.motion_norm,
                               continuous=self.arm.continuous)

    def tour_costs(self, poses: np.ndarray) -> np.ndarray:
        """Motion costs (n + 1, n + 1) between the current joints (node 0) and the joint
        solutions of poses (n, 4, 4), each solved from the current joints as :meth:`capture`
        would; inf to and from a pose the arm cannot reach."""
        q = np.concatenate([self.adapter.joint_positions()[None],
                            self.reachable(poses, nearest=self.nearest).q])
        return candidate_costs(q[:, None], q[None], self.motion_norm,
                               continuous=self.arm.continuous)

    # --- acting -----------------------------------------------------------------------------
    def move_to(self, target: np.ndarray) -> np.ndarray:
        """Move to joints (dof,) or to a world camera pose (4, 4); returns the measured joints.

        Raises UnreachablePoseError for a pose the arm cannot reach without collision, and
        ValueError for joints outside the limits.
        """
        target = np.asarray(target, float)
        current = self.adapter.joint_positions()
        if target.shape == (4, 4):
            q, why = solve_reachable(self.arm, self.to_base(target), self.workspace, current,
                                     self.ik, nearest=self.nearest)
            if q is None:
                raise UnreachablePoseError(
                    f"the arm cannot reach this camera pose ({why}): centre "
                    f"{np.round(target[:3, 3], 3).tolist()} in the world frame; keep only "
                    "reachable candidates (activehof.robot.ReachableCandidates)")
        elif target.shape == (self.arm.dof,):
            if not self.arm.within_limits(target):
                raise ValueError(f"joint target {np.round(target, 3).tolist()} is outside the "
                                 f"limits {self.arm.lower.tolist()} .. {self.arm.upper.tolist()}")
            q = self.arm.unwrap_near(target, current)
        else:
            raise ValueError(f"move_to takes joints ({self.arm.dof},) or a 4x4 camera pose, got "
                             f"shape {target.shape}")
        return np.asarray(self.adapter.move_to_joints(q), float)

    def capture(self, camera_to_world: np.ndarray) -> Observation:
        """Move the camera to ``camera_to_world`` (4, 4), take an RGB-D frame and segment it.

        The observation's pose is FK of the measured joints; its mask comes from the depth
        image (table-plane subtraction), not from any ground truth.
        """
        q = self.move_to(np.asarray(camera_to_world, float))
        rgb, depth = self.adapter.capture_rgbd()
        pose = self.camera_pose(q)
        seg = segment_table_object(np.asarray(depth, np.float32), self.intrinsics, pose,
                                   self.segmentation)
        self.last_segmentation = seg
        self.view_joints.append(q)
        return Observation(rgb=np.asarray(rgb), mask=seg.mask,
                           depth=np.asarray(depth, np.float32), intrinsics=self.intrinsics,
                           camera_to_world=pose)

    # --- motion bookkeeping -----------------------------------------------------------------
    def reset_motion(self) -> None:
        """Forget the views so far (call before each episode)."""
        self.view_joints = []

    def step_costs(self) -> np.ndarray:
        """Motion cost (K - 1,) of each move between consecutive views."""
        if len(self.view_joints) < 2:
            return np.zeros(0)
        return step_costs(np.array(self.view_joints), self.motion_norm,
                          continuous=self.arm.continuous)

    def motion_cost(self) -> float:
        """Joint-space path length of the views so far (``motion_norm``, radians)."""
        if len(self.view_joints) < 2:
            return 0.0
        return path_cost(np.array(self.view_joints), self.motion_norm,
                         continuous=self.arm.continuous)
