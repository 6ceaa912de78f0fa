"""Candidate views a robot can take: filter any candidate source by the arm's reachability.

A planning episode (activehof.planning.episode.run_episode) asks a candidate source for poses at
every step; :class:`ReachableCandidates` wraps that source and drops the poses the arm cannot
reach, recording how many were dropped.

Shapes: n candidate poses (n, 4, 4) camera_to_world.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from activehof.geometry.viewspace import ViewSpace
from activehof.planning.base import first_view_rng
from activehof.robot.adapter import RobotSensor, UnreachablePoseError


@dataclass
class ReachLog:
    """Reachability of one step's candidates."""

    step: int
    candidates: int
    reachable: int
    seconds: float


class ReachableCandidates:
    """A candidate source (step -> (n, 4, 4)) keeping only the poses ``sensor`` reaches.

    Reachability depends only weakly on the arm's current joints (they seed the IK first), so
    each distinct pose is checked once and remembered; with fixed candidates later steps are free.
    ``log`` holds one :class:`ReachLog` per step.
    """

    def __init__(self, source: Callable[[int], np.ndarray], sensor: RobotSensor):
        self.source, self.sensor = source, sensor
        self.log: list[ReachLog] = []
        self._known: dict[bytes, bool] = {}

    def __call__(self, step: int) -> np.ndarray:
        poses = np.asarray(self.source(step), float)
        keys = [p.tobytes() for p in poses]
        todo = [i for i, k in enumerate(keys) if k not in self._known]
        seconds = 0.0
        if todo:
            result = self.sensor.reachable(poses[todo])
            seconds = result.seconds
            for i, ok in zip(todo, result.mask, strict=True):
                self._known[keys[i]] = bool(ok)
        keep = np.array([self._known[k] for k in keys], dtype=bool)
        self.log.append(ReachLog(int(step), len(poses), int(keep.sum()), seconds))
        if not keep.any():
            raise UnreachablePoseError(
                f"none of the {len(poses)} candidate views of step {step} is reachable: move the "
                "object closer to the robot base or shrink the view space's radius")
        return poses[keep]

    @property
    def unreachable(self) -> int:
        """Candidates dropped over all steps so far."""
        return sum(e.candidates - e.reachable for e in self.log)


def first_reachable_pose(viewspace: ViewSpace, sensor: RobotSensor, seed: int = 0,
                         tries: int = 64) -> np.ndarray:
    """The first of ``tries`` uniform view-space samples (fixed by ``seed``) the arm reaches.

    Every view space pose looks at the view space's centre, so this is the paper's start: "the
    camera pointing toward the origin of the object". Returns (4, 4).
    """
    poses = viewspace.poses(viewspace.sample_uniform(tries, first_view_rng(seed)))
    for pose in poses:
        if sensor.reachable(pose[None]).mask[0]:
            return pose
    raise UnreachablePoseError(f"none of {tries} sampled views is reachable: move the object "
                               "closer to the robot base or shrink the view space's radius")
