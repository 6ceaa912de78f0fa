"""The simulated robot cell of Experiment 5: a Jaco2 on a table, a D435 on its wrist, the object
at a known position in front of the base.

The cell is a :class:`~activehof.robot.adapter.RobotSensor` over :class:`SimulatedArm`, so the
simulation runs the same code path as a real robot: IK and reachability, the move, an RGB-D
frame (rendered with the RealSense-like depth noise), and the object mask segmented from depth.
The rendered true mask stays available as :attr:`RobotCell.last_true_mask`.

Frames (docs/robot.md): the world is the object frame of docs/conventions.md (table z = 0, the
object centred at x = y = 0); the base stands on the table with the object's origin at
``CellConfig.object_position`` in base coordinates, turned by ``object_yaw_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from activehof.capture.camera_sim import SimulatedCamera
from activehof.capture.noise import DepthNoise
from activehof.geometry.camera import Intrinsics, invert_rigid
from activehof.objects.mesh import bounding_radius, object_center
from activehof.robot.adapter import RobotSensor
from activehof.robot.arm import ArmModel, IKConfig
from activehof.robot.jaco2 import JACO2_HOME
from activehof.robot.reach import Workspace
from activehof.robot.segmentation import SegmentationConfig

REALSENSE_NOISE = DepthNoise()
"""The default depth noise of the cell's camera (a D435 at 0.3-1 m)."""


@dataclass(frozen=True)
class CellConfig:
    """Geometry of the cell (metres, degrees)."""

    object_position: tuple[float, float, float] = (0.5, 0.0, 0.0)
    """The object frame's origin (its footprint centre on the table) in the base frame; its z
    is the table surface's height in the base frame (0: the base stands on the table)."""
    object_yaw_deg: float = 0.0
    """Rotation of the object frame about the vertical, relative to the base frame."""
    camera_offset: tuple[float, float, float] = (0.0, 0.08, -0.10)
    """Camera centre in the flange frame: 8 cm off the hand's axis, 10 cm behind the flange
    point, so the fingers stay out of view."""
    camera_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Camera rotation in the flange frame (x-y-z Euler, degrees); zero: the optical axis along
    the flange's approach axis z."""
    table_clearance: float = 0.05
    """Every point of the arm's chain stays this far above the table (link radius + margin)."""
    keep_out_margin: float = 0.03
    """The arm stays this far outside the object's bounding sphere."""
    start_joints: tuple[float, ...] = JACO2_HOME
    """Joint angles of the arm when the cell is built (Kinova's home position)."""

    def hand_eye(self) -> np.ndarray:
        """camera_to_flange (4, 4) from the offset and rotation."""
        out = np.eye(4)
        out[:3, :3] = Rotation.from_euler("xyz", self.camera_rpy_deg, degrees=True).as_matrix()
        out[:3, 3] = self.camera_offset
        return out

    def base_to_world(self) -> np.ndarray:
        """Pose (4, 4) of the robot base in the world (object) frame."""
        yaw = math.radians(self.object_yaw_deg)
        object_to_base = np.eye(4)
        object_to_base[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
        object_to_base[:3, 3] = self.object_position
        return invert_rigid(object_to_base)


class SimulatedArm:
    """A :class:`~activehof.robot.adapter.RobotAdapter` whose arm moves exactly where told and
    whose camera renders the object on the table (SimulatedCamera with table=True).

    The rendered true object mask of the last frame is kept in ``last_true_mask`` (H, W).
    """

    def __init__(self, arm: ArmModel, camera: SimulatedCamera, base_to_world: np.ndarray,
                 start_joints: np.ndarray):
        self.arm, self.camera = arm, camera
        self.base_to_world = np.asarray(base_to_world, float)
        self.intrinsics = camera.intrinsics
        self._q = np.asarray(start_joints, float).copy()
        if not arm.within_limits(self._q):
            raise ValueError(f"start joints {self._q.tolist()} are outside the arm's limits")
        self.last_true_mask: np.ndarray | None = None

    def joint_positions(self) -> np.ndarray:
        return self._q.copy()

    def move_to_joints(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, float)
        if not self.arm.within_limits(q):
            raise ValueError(f"joint target {q.tolist()} is outside the arm's limits")
        self._q = q.copy()
        return self._q.copy()

    def capture_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        obs = self.camera.capture(self.base_to_world @ self.arm.fk(self._q))
        self.last_true_mask = obs.mask
        return obs.rgb, obs.depth


class RobotCell(RobotSensor):
    """The simulated Experiment-5 cell as a Sensor (see the module docstring).

    mesh: the object in the world frame (metres, on z = 0). intrinsics: the wrist camera
    (default: the 128 px square D435 crop). depth_noise: RealSense-like noise (None: exact).
    """

    def __init__(self, mesh: trimesh.Trimesh, config: CellConfig | None = None,
                 intrinsics: Intrinsics | None = None,
                 depth_noise: DepthNoise | None = REALSENSE_NOISE, supersample: int = 1,
                 ik: IKConfig | None = None, segmentation: SegmentationConfig | None = None,
                 motion_norm: str = "l1", nearest: bool = True, seed: int = 0):
        self.config = config or CellConfig()
        arm = ArmModel.jaco2(self.config.hand_eye())
        base_to_world = self.config.base_to_world()
        world_to_base = invert_rigid(base_to_world)
        center = object_center(mesh)
        x, y, z = world_to_base[:3, :3] @ center + world_to_base[:3, 3]
        workspace = Workspace(
            table_z=float(self.config.object_position[2]),
            clearance=self.config.table_clearance,
            keep_out_center=(float(x), float(y), float(z)),
            keep_out_radius=bounding_radius(mesh, center) + self.config.keep_out_margin)
        camera = SimulatedCamera(mesh, intrinsics, supersample=supersample, table=True,
                                 depth_noise=depth_noise, seed=seed)
        adapter = SimulatedArm(arm, camera, base_to_world, np.asarray(self.config.start_joints))
        super().__init__(adapter, arm, base_to_world, workspace, ik, segmentation, motion_norm,
                         nearest)
        self._simulated = adapter  # ``adapter``, typed as the simulation (last_true_mask)

    @property
    def last_true_mask(self) -> np.ndarray | None:
        """The rendered (true) object mask of the last capture, (H, W) bool."""
        return self._simulated.last_true_mask
