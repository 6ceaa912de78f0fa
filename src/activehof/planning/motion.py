"""A planner wrapper that trades coverage gain against arm motion: utility = gain - w * cost.

As in ig_active_reconstruction (its weighted linear utility) and MA-SCVP: the wrapped planner
scores the candidates (a :class:`~activehof.planning.base.CoverageGains` planner: newly
covered voxels for Active-HOF and the oracle), gains are normalised to a fraction of the target
voxels |X|, the sensor prices each candidate's move (joint-space path length, radians), and the
candidate of highest utility is taken. Weight 0 gives the wrapped planner's own choice back.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from activehof.capture.sensor import Observation
from activehof.model.calibration import Evidence, PlannerCalibration
from activehof.planning.base import (
    CoverageGains,
    EstimatesViewsLeft,
    Planner,
    ReportsEvidence,
    Snapshots,
)
from activehof.planning.belief import HoldsBelief, ShapeBelief
from activehof.planning.snapshot import PlannerSnapshot


@runtime_checkable
class PricesMoves(Protocol):
    """A sensor that prices the move to each candidate pose (a robot: joint-space path length
    in radians, inf where unreachable; :meth:`activehof.robot.RobotSensor.candidate_costs`)."""

    def candidate_costs(self, poses: np.ndarray) -> np.ndarray:
        """(n,) cost of moving the camera to each of poses (n, 4, 4)."""
        ...


@runtime_checkable
class PricesTours(Protocol):
    """A sensor that prices every move of a tour through candidate poses (a robot: joint-space
    path lengths; :meth:`activehof.robot.RobotSensor.tour_costs`), for the "arm-tour" order of
    the cover planners (:class:`~activehof.planning.cover.ReplannedCoverChoice`)."""

    def tour_costs(self, poses: np.ndarray) -> np.ndarray:
        """(n + 1, n + 1) move costs between the current pose (node 0) and poses (n, 4, 4)."""
        ...


def utility(gain: np.ndarray, cost: np.ndarray, weight: float) -> np.ndarray:
    """gain - weight * cost, elementwise (n,); -inf where the cost is infinite (unreachable).

    gain: coverage gain of each candidate (e.g. newly covered fraction of the surface);
    cost: its motion cost (radians for the joint norms above); weight: gain per radian.
    """
    if weight < 0:
        raise ValueError(f"the motion weight must be >= 0, got {weight}")
    gain, cost = np.asarray(gain, float), np.asarray(cost, float)
    if gain.shape != cost.shape:
        raise ValueError(f"gain {gain.shape} and cost {cost.shape} must have one shape")
    with np.errstate(invalid="ignore"):
        out = gain - weight * cost
    return np.where(np.isinf(cost), -np.inf, out)


class CoveragePlannerLike(Planner, CoverageGains, Protocol):
    """A :class:`Planner` whose candidate scores are :class:`CoverageGains` (what the wrapper
    needs: the planner's choice and its gains as fractions of |X|)."""


class MotionAwarePlanner:
    """Wrap a coverage planner (one whose candidate scores are :class:`CoverageGains`).

    Its belief, snapshots, gains, views left, evidence and calibration are the wrapped
    planner's, so that the episode records, pages and reconstructions of a wrapped planner are
    complete (``tests/test_motion_planner.py`` checks each against the planner alone).
    """

    def __init__(self, planner: CoveragePlannerLike, sensor: PricesMoves, weight: float):
        if weight < 0:
            raise ValueError(f"the motion weight must be >= 0, got {weight}")
        if not isinstance(planner, CoverageGains):
            raise TypeError(f"the motion-aware wrapper trades newly covered voxels against "
                            f"motion; {type(planner).__name__} does not "
                            "score candidates by coverage (CoverageGains)")
        self.planner, self.sensor, self.weight = planner, sensor, float(weight)
        self.name = f"{planner.name}+motion"
        self.last_utility: np.ndarray | None = None

    def reset(self, observation: Observation) -> None:
        self.planner.reset(observation)

    def update(self, observation: Observation) -> None:
        self.planner.update(observation)

    def next_view(self, candidates: np.ndarray) -> int:
        """Index of the candidate (n, 4, 4) maximising gain / |X| - weight * motion cost."""
        choice = self.planner.next_view(candidates)
        if self.weight == 0:
            return choice
        costs = self.sensor.candidate_costs(candidates)
        self.last_utility = utility(self.planner.gain_fractions(), costs, self.weight)
        if not np.isfinite(self.last_utility).any():  # nothing reachable: keep the planner's
            return choice
        return int(np.argmax(self.last_utility))

    def predicted_coverage(self) -> float | None:
        return self.planner.predicted_coverage()

    def views_left(self) -> int | None:
        """The wrapped planner's estimate of the views still needed (None: it has none)."""
        inner = self.planner
        return inner.views_left() if isinstance(inner, EstimatesViewsLeft) else None

    @property
    def belief(self) -> ShapeBelief | None:
        """The wrapped planner's shape belief (None for a planner without one)."""
        return self.planner.belief if isinstance(self.planner, HoldsBelief) else None

    @property
    def last_gains(self) -> np.ndarray | None:
        return self.planner.last_gains

    def gain_fractions(self) -> np.ndarray:
        return self.planner.gain_fractions()

    def snapshot(self) -> PlannerSnapshot | None:
        return self.planner.snapshot() if isinstance(self.planner, Snapshots) else None

    @property
    def calibration(self) -> PlannerCalibration | None:
        inner = self.planner
        return inner.calibration if isinstance(inner, ReportsEvidence) else None

    @calibration.setter
    def calibration(self, value: PlannerCalibration | None) -> None:
        if isinstance(self.planner, ReportsEvidence):
            self.planner.calibration = value

    def evidence(self) -> Evidence | None:
        inner = self.planner
        return inner.evidence() if isinstance(inner, ReportsEvidence) else None

    def calibrated_coverage(self, alpha: float) -> tuple[float, float, bool] | None:
        inner = self.planner
        return inner.calibrated_coverage(alpha) if isinstance(inner, ReportsEvidence) else None
