"""Candidate views a robot can take: filter any candidate source by the sensor's reachability.

A planning episode (activehof.planning.episode.run_episode) asks a candidate source for poses at
every step; :class:`ReachableCandidates` wraps that source and drops the poses the sensor (an
arm, :class:`Reachability`) cannot reach, recording how many were dropped. A
:class:`~activehof.planning.scene.PlanningScene` with a ``reach`` offers its episodes' views
this way.

Shapes: n candidate poses (n, 4, 4) camera_to_world.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from activehof.geometry.viewspace import ViewSpace
from activehof.planning.base import first_view_rng


class UnreachablePoseError(ValueError):
    """The arm cannot take the camera to the requested pose."""


class ReachAnswer(Protocol):
    """Which of the asked poses are reachable, and how long the check took."""

    mask: np.ndarray
    """(n,) bool."""
    seconds: float


@runtime_checkable
class Reachability(Protocol):
    """A sensor that knows which camera poses it can take (an arm: IK, joint limits,
    collisions; :class:`activehof.robot.RobotSensor`)."""

    def reachable(self, poses: np.ndarray) -> ReachAnswer:
        """Reachability of poses (n, 4, 4)."""
        ...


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

    def __init__(self, source: Callable[[int], np.ndarray], sensor: Reachability):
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
        kept: np.ndarray = poses[keep]
        return kept

    @property
    def unreachable(self) -> int:
        """Candidates dropped over all steps so far."""
        return sum(e.candidates - e.reachable for e in self.log)


def first_reachable_pose(viewspace: ViewSpace, sensor: Reachability, seed: int = 0,
                         tries: int = 64) -> np.ndarray:
    """The first of ``tries`` uniform view-space samples (fixed by ``seed``) the arm reaches.

    Every view space pose looks at the view space's centre, so this is the paper's start: "the
    camera pointing toward the origin of the object". Returns (4, 4).
    """
    poses: np.ndarray = viewspace.poses(viewspace.sample_uniform(tries, first_view_rng(seed)))
    for pose in poses:
        if sensor.reachable(pose[None]).mask[0]:
            first: np.ndarray = pose
            return first
    raise UnreachablePoseError(f"none of {tries} sampled views is reachable: move the object "
                               "closer to the robot base or shrink the view space's radius")
