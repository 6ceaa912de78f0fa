"""activehof.robot: the Experiment-5 robot cell and the interface to run on a real arm.

Needs the optional Pinocchio dependency (``pip install 'activehof[robot]'``). See docs/robot.md.
The robot-independent parts a planning episode uses (reachable candidates, the motion-aware
planner) live in :mod:`activehof.planning` and are re-exported here.
"""

from activehof.planning.motion import MotionAwarePlanner, utility
from activehof.planning.reachable import (
    ReachableCandidates,
    ReachLog,
    UnreachablePoseError,
    first_reachable_pose,
)
from activehof.robot.adapter import RobotAdapter, RobotSensor
from activehof.robot.arm import ArmModel, IKConfig, IKResult, dh_model
from activehof.robot.cell import CellConfig, RobotCell, SimulatedArm
from activehof.robot.episode_log import RobotEpisodeLog, RobotView
from activehof.robot.jaco2 import JACO2_HOME, JACO2_JOINTS, DHJoint
from activehof.robot.motion import candidate_costs, motion_cost, path_cost, step_costs
from activehof.robot.reach import REASONS, ReachResult, Workspace, reachable, solve_reachable
from activehof.robot.segmentation import (
    PlaneModel,
    Segmentation,
    SegmentationConfig,
    fit_table_plane,
    mask_iou,
    segment_table_object,
)

__all__ = [
    "JACO2_HOME", "JACO2_JOINTS", "REASONS", "ArmModel", "CellConfig", "DHJoint", "IKConfig",
    "IKResult", "MotionAwarePlanner", "PlaneModel", "ReachLog", "ReachResult",
    "ReachableCandidates", "RobotAdapter", "RobotCell", "RobotEpisodeLog", "RobotSensor",
    "RobotView", "Segmentation", "SegmentationConfig", "SimulatedArm",
    "UnreachablePoseError", "Workspace", "candidate_costs", "dh_model", "first_reachable_pose",
    "fit_table_plane", "mask_iou", "motion_cost", "path_cost", "reachable", "segment_table_object",
    "solve_reachable", "step_costs", "utility",
]
