"""A robot episode's results in one place: the observer that logs each view on the arm.

A planning episode on a robot produces, besides the episode record, what the robot did: the
joints of every view and the joint-space cost of each move (kept by the sensor, which measures
them: :meth:`~activehof.robot.adapter.RobotSensor.motion_cost`), how many candidates of each
step the arm could reach (:class:`~activehof.planning.reachable.ReachableCandidates`) and, in
the simulated cell, how well the depth segmentation matched the rendered mask.
:class:`RobotEpisodeLog` is a :class:`~activehof.planning.episode.StepObserver` that logs each
step, so that the results are read from one place (the log's properties) instead of
the sensor's counters, the candidate source's log and a sensor wrapped to audit the masks.
Pass it to the episode in ``EpisodeViews(..., observers=(log,))``; it starts the sensor's
motion bookkeeping afresh itself when the episode starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from activehof.planning.base import Planner
from activehof.planning.episode import EpisodeRecord, EpisodeStep
from activehof.planning.reachable import ReachableCandidates
from activehof.robot.adapter import RobotSensor
from activehof.robot.cell import RobotCell
from activehof.robot.segmentation import mask_iou


@dataclass
class RobotView:
    """One view on the robot."""

    offered: int | None
    """Candidates the step asked for, before the reachability filter (None: the first view)."""
    reachable: int | None
    """Of those, the ones the arm reaches (None: the first view)."""
    segmentation_iou: float | None
    """IoU of the depth segmentation's mask with the rendered one (None off the simulated
    cell, which alone knows the true mask)."""


@dataclass
class RobotEpisodeLog:
    """Logs every view of an episode on ``robot``; ``candidates``: the episode's reachable
    candidate source, whose filtering each step is logged (None: not logged)."""

    robot: RobotSensor
    candidates: ReachableCandidates | None = None
    views: list[RobotView] = field(default_factory=list)
    record: EpisodeRecord | None = None
    """The finished episode's record (None until it ends)."""

    def on_start(self, planner: Planner) -> None:
        self.robot.reset_motion()
        self.views, self.record = [], None

    def on_step(self, step: EpisodeStep) -> None:
        reach = (self.candidates.log[-1] if self.candidates is not None and step.index >= 0
                 else None)
        iou = None
        true_mask = self.robot.last_true_mask if isinstance(self.robot, RobotCell) else None
        if true_mask is not None and step.observation is not None:
            iou = mask_iou(step.observation.mask, true_mask)
        self.views.append(RobotView(None if reach is None else reach.candidates,
                                    None if reach is None else reach.reachable, iou))

    def on_end(self, record: EpisodeRecord) -> None:
        self.record = record

    @property
    def joints(self) -> np.ndarray:
        """(K, dof) the measured joints of every view, in order (the sensor's)."""
        return np.array(self.robot.view_joints)

    def step_costs(self) -> np.ndarray:
        """(K - 1,) joint-space cost of each move between consecutive views."""
        return self.robot.step_costs()

    def motion_cost(self) -> float:
        """Joint-space path length of the episode (the move to the first view not counted)."""
        return self.robot.motion_cost()

    @property
    def offered(self) -> int:
        """Candidates asked for over all steps, before the reachability filter."""
        return sum(v.offered or 0 for v in self.views)

    @property
    def unreachable(self) -> int:
        """Candidates the arm could not reach, over all steps."""
        return sum((v.offered or 0) - (v.reachable or 0) for v in self.views)

    @property
    def steps(self) -> int:
        """Steps that offered candidates (every view but the first)."""
        return sum(v.offered is not None for v in self.views)

    @property
    def segmentation_ious(self) -> list[float]:
        """The segmentation IoU of every view that has one."""
        return [v.segmentation_iou for v in self.views if v.segmentation_iou is not None]
