"""Run the Active-HOF planning loop on a robot through the RobotAdapter protocol.

What you write for your own arm and camera is the small ``MyRobotAdapter`` class: three methods
over your arm's driver and your camera's SDK. Everything else (IK, reachability, table-plane
segmentation, the episode loop, the motion cost) comes from activehof.

This script has no robot, so the "driver" and the "camera" below are the simulated cell's
(activehof.robot.SimulatedArm): swap them for, e.g., the Kinova SDK and pyrealsense2 (see
docs/robot.md, "Running on a real arm"). Run:

    python examples/real_robot_adapter.py --views 4
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from activehof.geometry.viewspace import ViewSpace, fit_radius
from activehof.objects.mesh import bounding_radius, load_mesh, object_center
from activehof.planning.base import ResampledCandidates
from activehof.planning.baselines import UniformSpreadPlanner
from activehof.planning.episode import EpisodeSettings, EpisodeViews, run_episode
from activehof.planning.ground_truth import GroundTruth
from activehof.robot import (
    ArmModel,
    CellConfig,
    ReachableCandidates,
    RobotCell,
    RobotEpisodeLog,
    RobotSensor,
    Workspace,
    first_reachable_pose,
    mask_iou,
)

REAL_DEV = Path(__file__).resolve().parents[2] / "shared/data/real-dev"


class MyRobotAdapter:
    """A RobotAdapter: replace the bodies with calls to your arm's and camera's drivers.

    driver: anything that moves the arm; camera: anything that grabs registered RGB-D frames.
    """

    def __init__(self, driver, camera_intrinsics):
        self.driver = driver
        self.intrinsics = camera_intrinsics

    def joint_positions(self) -> np.ndarray:
        # Kinova SDK: the actuators' angular positions, converted from degrees to radians.
        return self.driver.joint_positions()

    def move_to_joints(self, q: np.ndarray) -> np.ndarray:
        # Kinova SDK: send an angular trajectory point, wait until the arm has stopped, then read
        # the joints back (the observation's pose comes from the measured joints).
        self.driver.move_to_joints(q)
        return self.driver.joint_positions()

    def capture_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        # pyrealsense2: wait_for_frames(), align depth to colour, depth * depth_scale -> metres.
        return self.driver.capture_rgbd()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=REAL_DEV / "box-ycb-cracker-box/mesh.obj",
                        help="object mesh for the simulated robot (metres, on z = 0)")
    parser.add_argument("--views", type=int, default=5, help="views per episode (cap)")
    parser.add_argument("--candidates", type=int, default=24, help="candidate views per step")
    parser.add_argument("--radius", type=float, default=None,
                        help="view-space radius in metres (default: fitted to the object)")
    args = parser.parse_args(argv)

    mesh = load_mesh(args.mesh)
    config = CellConfig()  # the object 0.5 m in front of the base
    simulated = RobotCell(mesh, config)  # stands in for the real arm and camera
    adapter = MyRobotAdapter(simulated.adapter, simulated.intrinsics)

    # The part that is the same on a real robot: kinematics with your hand-eye calibration,
    # where the base is relative to the object, the table's height and the object's size.
    center = object_center(mesh)
    world_to_base = np.linalg.inv(config.base_to_world())
    keep_out = world_to_base[:3, :3] @ center + world_to_base[:3, 3]  # object centre, base frame
    sensor = RobotSensor(
        adapter, ArmModel.jaco2(config.hand_eye()), config.base_to_world(),
        Workspace(table_z=0.0, clearance=config.table_clearance,
                  keep_out_center=tuple(keep_out.tolist()),
                  keep_out_radius=bounding_radius(mesh, center) + config.keep_out_margin))

    radius = args.radius or fit_radius(bounding_radius(mesh, center), sensor.intrinsics)
    viewspace = ViewSpace(center=tuple(center), radius=radius)
    candidates = ReachableCandidates(ResampledCandidates(viewspace, args.candidates), sensor)
    first = first_reachable_pose(viewspace, sensor, seed=0)
    # A model-free planner keeps the example self-contained; the Active-HOF planner
    # (make_planner("active-hof", viewspace, settings, load_predictor("default"))) plugs in here.
    planner = UniformSpreadPlanner(center)
    truth = GroundTruth(mesh, viewspace, sensor.intrinsics, n_points=2048, n_reference=128)

    log = RobotEpisodeLog(sensor, candidates)  # what the robot did, view by view
    settings = EpisodeSettings(alpha=0.99, max_views=args.views, stop="true")
    record = run_episode(planner, sensor, EpisodeViews(first, candidates, observers=(log,)),
                         settings, truth)
    iou = mask_iou(record.observations[-1].mask, simulated.last_true_mask)
    print(f"views: {record.views}, true coverage: {record.coverage_true[-1]:.3f}")
    print(f"candidates dropped as unreachable: {log.unreachable} of {log.offered}")
    print(f"motion cost (sum |dq|, rad): {log.motion_cost():.2f}, per move: "
          f"{np.round(log.step_costs(), 2).tolist()}")
    print(f"segmentation IoU of the last view: {iou:.3f}")


if __name__ == "__main__":
    main()
