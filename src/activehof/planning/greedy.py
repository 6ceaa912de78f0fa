"""The coverage planner: voxel coverage of a shape belief, and a rule that picks the next view.

One class serves Active-HOF (all variants), the oracle and set-cover; they differ only in the
parts it is built from (:mod:`activehof.planning.registry`):

* a :class:`~activehof.planning.belief.ShapeBelief` gives P and its visibility;
* :class:`CoverageSettings` say how P is voxelized and what counts in X;
* a :class:`ChoiceRule` picks a candidate from the newly covered voxels it would add:
  :class:`GreedyChoice` (Algorithm 1: the largest gain, ties broken by spread) or
  :class:`~activehof.planning.set_cover.SetCoverChoice` (play back the exact minimum cover,
  then greedy).

Each step: voxelize P (majority rule); X_V^{1:k} = voxels seen from every past view; score each
candidate V' by |X_V' ∩ (X − X_V^{1:k})|; stop when |X_V^{1:k}| >= alpha |X|. When the belief
changes P, X changes, so X_V^{1:k} is recomputed from all past views on the new P.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from activehof.capture.sensor import Observation, require_object_in_view
from activehof.geometry.viewspace import ViewSpace
from activehof.geometry.visibility import PointSet
from activehof.geometry.voxels import VoxelGrid
from activehof.model.calibration import Evidence, PlannerCalibration, evidence_after
from activehof.planning.base import EstimatesViewsLeft, check_candidates, least_crowded
from activehof.planning.belief import ShapeBelief
from activehof.planning.coverage import CoverageState
from activehof.planning.snapshot import PlannerSnapshot


@dataclass(frozen=True)
class CoverageSettings:
    """How a coverage planner voxelizes P and what counts in X."""

    resolution: int = 24
    """Voxels per edge of P's bounding cube."""
    reference_views: int = 0
    """X keeps only voxels seen from one of this many Fibonacci views of W (the paper's
    externally-visible assumption), so the coverage estimate can reach 1. 0 = every voxel of P
    (Algorithm 1 to the letter)."""

    def __post_init__(self) -> None:
        if self.resolution < 2:
            raise ValueError(f"voxel resolution must be >= 2 per edge, got {self.resolution}")
        if self.reference_views < 0:
            raise ValueError(f"reference_views must be >= 0, got {self.reference_views}")


class ChoiceRule(Protocol):
    """Picks the next view of a coverage planner from its candidates' gains."""

    def reset(self) -> None:
        """Forget the last episode."""
        ...

    def choose(self, planner: CoveragePlanner, candidates: np.ndarray,
               gains: np.ndarray) -> int:
        """Index into candidates (n, 4, 4); gains (n,) newly covered voxels of each."""
        ...


@dataclass(frozen=True)
class GreedyChoice:
    """argmax of the gain; ties go to the candidate farthest in angle from every view taken.

    Once the planner's own coverage estimate has reached ``explore_after`` (it believes it is
    done, yet the episode goes on: `--stop true`), gains within ``tie_tolerance`` x |X| of the
    best count as ties too. Algorithm 1 is unchanged up to its own stopping point; past it,
    chasing the last few predicted voxels re-picks near-duplicate views of an object whose
    prediction is wrong, while spreading keeps exploring W (measured: docs/planning.md).
    """

    tie_tolerance: float = 0.0
    explore_after: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.tie_tolerance < 1.0:
            raise ValueError(f"tie_tolerance is a fraction of |X| in [0, 1), got "
                             f"{self.tie_tolerance}")

    def reset(self) -> None:
        """Stateless."""

    def choose(self, planner: CoveragePlanner, candidates: np.ndarray,
               gains: np.ndarray) -> int:
        state = planner.coverage()
        tolerance = 0.0
        if self.tie_tolerance and state.fraction >= self.explore_after:
            tolerance = self.tie_tolerance * max(state.num_target, 1)
        tied = np.flatnonzero(gains >= gains.max() - tolerance)
        if len(tied) == 1 or not planner.poses:
            return int(tied[0])
        # Every camera looks at W's centre, so the angle between optical axes (+z columns) is the
        # angle between the views' directions from the centre.
        return int(tied[least_crowded(candidates[tied, :3, 2],
                                      np.stack([p[:3, 2] for p in planner.poses]))])


class CoveragePlanner:
    """Greedy-family coverage planning on a shape belief (see the module docstring).

    Implements the :class:`~activehof.planning.base.Planner` protocol and the optional
    capabilities ``CoverageGains`` (gains of the last candidates, as counts and fractions of
    |X|), ``Snapshots`` (the belief of each step, for the episode viewers) and
    ``ReportsEvidence`` (what it knows after each view, and with a ``calibration`` the
    calibrated estimate of the true coverage and its lower bound).
    """

    def __init__(self, name: str, belief: ShapeBelief, choice: ChoiceRule | None = None,
                 settings: CoverageSettings | None = None, viewspace: ViewSpace | None = None):
        self.name, self.belief = name, belief
        self.choice: ChoiceRule = choice or GreedyChoice()
        self.settings = settings or CoverageSettings()
        if self.settings.reference_views and viewspace is None:
            raise ValueError("reference views need the view space they are drawn from")
        self.viewspace = viewspace
        self.poses: list[np.ndarray] = []
        self.point_set: PointSet | None = None
        """P with its visibility geometry, shared by the visibility calls of one P."""
        self.state: CoverageState | None = None
        self.last_gains: np.ndarray | None = None
        """(n,) newly covered voxels of each candidate of the last ``next_view``."""
        self.last_voxels: np.ndarray | None = None
        """(n, M) bool: the voxels X_V each candidate of the last ``next_view`` sees."""
        self.calibration: PlannerCalibration | None = None
        """Maps the evidence to a calibrated estimate of the true coverage (set by
        :func:`activehof.planning.scene.plan` from the model's calibration)."""
        self._observations: list[Observation] = []
        self._own: list[float] = []
        self._targets: list[int] = []

    @property
    def points(self) -> np.ndarray:
        """(N, 3) the current P (empty before ``reset``)."""
        return np.zeros((0, 3)) if self.point_set is None else self.point_set.points

    def current_point_set(self) -> PointSet:
        """P with its visibility geometry (raises before ``reset``)."""
        if self.point_set is None:
            raise RuntimeError(f"{self.name}: call reset(first_observation) first")
        return self.point_set

    def coverage(self) -> CoverageState:
        """The voxel coverage of P (raises before ``reset``)."""
        if self.state is None:
            raise RuntimeError(f"{self.name}: call reset(first_observation) first")
        return self.state

    def reset(self, observation: Observation) -> None:
        require_object_in_view(observation)
        self.belief.reset(observation)
        self.choice.reset()
        self.poses = [np.asarray(observation.camera_to_world, dtype=np.float64)]
        self.last_gains = None
        self._set_points(self.belief.points())
        self._observations, self._own, self._targets = [], [], []
        self._log(observation)

    def update(self, observation: Observation) -> None:
        require_object_in_view(observation)
        if self.state is None:
            raise RuntimeError(f"{self.name}: call reset(first_observation) before update")
        pose = np.asarray(observation.camera_to_world, dtype=np.float64)
        self.poses.append(pose)
        if self.belief.update(observation):
            self._set_points(self.belief.points())
        else:
            self.state.add(self.belief.visibility()(self.current_point_set(), pose[None]))
        self._log(observation)

    def _log(self, observation: Observation) -> None:
        """Keep what the evidence after this view is made of."""
        state = self.coverage()
        self._observations.append(observation)
        self._own.append(state.fraction)
        self._targets.append(state.num_target)

    def evidence(self) -> Evidence | None:
        """What the planner knows after the views so far (the calibration's input)."""
        if self.state is None:
            return None
        return evidence_after(self._own, self._targets, self.points, self._observations)

    def calibrated_coverage(self, alpha: float) -> tuple[float, float, bool] | None:
        """(estimate, lower bound for target ``alpha``, whether the calibrated stop fires) of
        the true coverage, from the evidence (None without a calibration or before ``reset``)."""
        evidence = self.evidence()
        if self.calibration is None or evidence is None:
            return None
        return self.calibration.assess(evidence, alpha)

    def _set_points(self, points: np.ndarray) -> None:
        """Voxelize a new P and recompute X_V^{1:k} from all past views on it."""
        point_set = PointSet(points)
        points = point_set.points
        visibility = self.belief.visibility()
        grid = VoxelGrid.bounding_cube(points, self.settings.resolution)
        past = visibility(point_set, np.stack(self.poses))
        reference = None
        if self.settings.reference_views and self.viewspace is not None:
            space = self.viewspace
            reference = visibility(point_set, space.poses(space.fibonacci(
                self.settings.reference_views)))
        self.point_set = point_set
        self.state = CoverageState.build(points, grid, past, reference)

    def next_view(self, candidates: np.ndarray) -> int:
        """The choice rule's pick among candidates (n, 4, 4), from their newly covered voxels."""
        if self.state is None:
            raise RuntimeError(f"{self.name}: call reset(first_observation) before next_view")
        candidates = check_candidates(candidates)
        self.last_voxels = self.state.view_voxels(self.belief.visibility()(self.current_point_set(),
                                                                          candidates))
        self.last_gains = self.state.gains_of(self.last_voxels)
        return self.choice.choose(self, candidates, self.last_gains)

    def predicted_coverage(self) -> float | None:
        """|X_V^{1:k}| / |X| on the current P."""
        return None if self.state is None else self.state.fraction

    def views_left(self) -> int | None:
        """The choice rule's estimate of the views still needed (cover rules), else None."""
        return self.choice.views_left() if isinstance(self.choice, EstimatesViewsLeft) else None

    def gain_fractions(self) -> np.ndarray:
        """The last candidates' gains as fractions of |X| (raises before ``next_view``)."""
        if self.last_gains is None:
            raise RuntimeError(f"{self.name}: no candidates scored yet; call next_view first")
        return np.asarray(self.last_gains, float) / max(self.coverage().num_target, 1)

    def snapshot(self) -> PlannerSnapshot | None:
        """What the planner believes now: P, its covered and uncovered target voxels."""
        if self.state is None:
            return None
        centres = self.state.grid.centers(self.state.voxels)
        target = self.state.target
        return PlannerSnapshot(points=self.points.copy(),
                               covered_voxels=centres[target & self.state.covered],
                               uncovered_voxels=centres[target & ~self.state.covered],
                               voxel_size=float(self.state.grid.voxel_size))
