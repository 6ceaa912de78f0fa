"""The coverage planner: voxel coverage of a shape belief, and a rule that picks the next view.

One class serves Active-HOF (all variants), the oracle and set-cover; they differ only in the
parts it is built from (:mod:`activehof.planning.registry`):

* a :class:`~activehof.planning.belief.ShapeBelief` gives P and its visibility;
* :class:`CoverageSettings` say how P is voxelized and what counts in X;
* a :class:`~activehof.planning.choice.ChoiceRule` picks a candidate from a
  :class:`~activehof.planning.choice.ChoiceContext` (the newly covered voxels each would add,
  X, X_V^{1:k} and the views taken), never from the planner itself:
  :class:`~activehof.planning.choice.GreedyChoice` (Algorithm 1: the largest gain, ties broken
  by spread), :class:`~activehof.planning.set_cover.SetCoverChoice` (play back the exact
  minimum cover, then greedy) or :class:`~activehof.planning.cover.ReplannedCoverChoice`.

Each step: voxelize P (majority rule); X_V^{1:k} = voxels seen from every past view; score each
candidate V' by |X_V' ∩ (X − X_V^{1:k})|; stop when |X_V^{1:k}| >= alpha |X|. When the belief
changes P, X changes, so X_V^{1:k} is recomputed from all past views on the new P.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from activehof.capture.sensor import Observation, require_object_in_view
from activehof.geometry.viewspace import ViewSpace
from activehof.geometry.visibility import PointSet
from activehof.geometry.voxels import VoxelGrid
from activehof.model.calibration import Evidence, PlannerCalibration, evidence_after
from activehof.planning.base import EstimatesViewsLeft, check_candidates
from activehof.planning.belief import ShapeBelief
from activehof.planning.choice import ChoiceContext, ChoiceRule, GreedyChoice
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
        self.point_set: PointSet | None = None
        """P with its visibility geometry, shared by the visibility calls of one P."""
        self.state: CoverageState | None = None
        self.last_gains: np.ndarray | None = None
        """(n,) newly covered voxels of each candidate of the last ``next_view``."""
        self.last_voxels: np.ndarray | None = None
        """(n, M) bool: the open voxels each candidate of the last ``next_view`` sees
        (:meth:`CoverageState.open_view_voxels`)."""
        self.calibration: PlannerCalibration | None = None
        """Maps the evidence to a calibrated estimate of the true coverage (set by
        :func:`activehof.planning.scene.plan` from the model's calibration)."""
        self._observations: list[Observation] = []
        """The views taken, in order: the one home of their poses (:attr:`poses`)."""
        self._taken_voxels: np.ndarray | None = None
        """(k, M) bool: the voxels each view taken sees on the current P."""
        self._own: list[float] = []
        self._targets: list[int] = []

    @property
    def poses(self) -> list[np.ndarray]:
        """(4, 4) camera_to_world of each view taken, in order (from the observations)."""
        return [np.asarray(o.camera_to_world, dtype=np.float64) for o in self._observations]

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
        self._observations = [observation]
        self.last_gains = None
        self._set_points(self.belief.points())
        self._own, self._targets = [], []
        self._log()

    def update(self, observation: Observation) -> None:
        require_object_in_view(observation)
        if self.state is None or self._taken_voxels is None:
            raise RuntimeError(f"{self.name}: call reset(first_observation) before update")
        self._observations.append(observation)
        if self.belief.update(observation):
            self._set_points(self.belief.points())
        else:
            pose = np.asarray(observation.camera_to_world, dtype=np.float64)
            seen = self.state.view_voxels(self.belief.visibility()(self.current_point_set(),
                                                                   pose[None]))
            self.state.add_voxels(seen)
            self._taken_voxels = np.concatenate([self._taken_voxels, seen])
        self._log()

    def _log(self) -> None:
        """Keep what the evidence after this view is made of (with the observations)."""
        state = self.coverage()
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
        self.point_set = point_set
        self.state = CoverageState.build(points, grid)
        if self.settings.reference_views and self.viewspace is not None:
            space = self.viewspace
            self.state.limit_to_seen(visibility, point_set, space.poses(
                space.fibonacci(self.settings.reference_views)))
        self._taken_voxels = self.state.view_voxels(past)
        self.state.add_voxels(self._taken_voxels)

    def next_view(self, candidates: np.ndarray) -> int:
        """The choice rule's pick among candidates (n, 4, 4), from their newly covered voxels."""
        if self.state is None:
            raise RuntimeError(f"{self.name}: call reset(first_observation) before next_view")
        candidates = check_candidates(candidates)
        self.last_voxels = self.state.open_view_voxels(self.belief.visibility(),
                                                       self.current_point_set(), candidates)
        self.last_gains = self.state.gains_of(self.last_voxels)
        return self.choice.choose(self._choice_context(candidates))

    def _choice_context(self, candidates: np.ndarray) -> ChoiceContext:
        """What the choice rule may read for candidates (n, 4, 4) scored by the last
        ``next_view`` (read-only copies of the planner's state)."""
        state, taken = self.coverage(), self._taken_voxels
        if self.last_voxels is None or self.last_gains is None or taken is None:
            raise RuntimeError(f"{self.name}: no candidates scored yet; call next_view first")
        return ChoiceContext.build(candidates, self.last_gains, self.last_voxels, state.target,
                                   state.covered, np.stack(self.poses), taken)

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
