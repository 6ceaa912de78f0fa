"""The episode runner: any planner, any Sensor, one stopping rule, every step recorded.

Stopping rules, checked after every view:

* ``stop="own"``: the planner's own estimate reaches alpha (Active-HOF: |X_V^{1:k}| >= alpha |X|).
  Planners without an estimate (random, uniform, info-gain) stop on the true coverage instead,
  when a ground truth is given; the record says which rule fired.
* ``stop="true"``: the true coverage reaches alpha (needs a ground truth).
* ``stop="calibrated"``: the calibrated lower bound on the true coverage reaches alpha
  (:mod:`activehof.model.calibration`: true coverage >= alpha with the calibration's stated
  confidence); planners without a calibration stop as with "own".
* always: the hard limit of ``max_views`` views (20 by default, as in the paper).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from tqdm import tqdm

from activehof.capture.sensor import Observation, Sensor, require_object_in_view
from activehof.configs import check_choices
from activehof.model.calibration import Evidence
from activehof.planning.base import (
    CandidateSource,
    EstimatesViewsLeft,
    FixedCandidates,
    Planner,
    ReportsEvidence,
    ScoresCandidates,
    Snapshots,
    UnreachableCoverageError,
    check_alpha,
)
from activehof.planning.field_metrics import (
    POINT_COVERAGE_POINTS,
    POINT_COVERAGE_TAU,
    PointCoverage,
    final_reconstruction,
    path_length,
    reconstruction_scores,
)
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.snapshot import PlannerSnapshot

StopRule = Literal["own", "true", "calibrated"]
STOP_RULES: tuple[str, ...] = ("own", "true", "calibrated")


@dataclass(frozen=True)
class EpisodeSettings:
    """How one planning episode runs: its target, stopping rule, seed, candidates and outputs,
    whatever the planner (a planner's own options are its spec's:
    :mod:`activehof.planning.options`). Validated on construction: an alpha outside (0, 1]
    raises :class:`UnreachableCoverageError`, a string that is not one of its field's
    ``Literal`` values a ValueError naming the field and the values allowed."""

    alpha: float = 0.9
    """Coverage target in (0, 1]."""
    max_views: int = 20
    """Hard limit of views (the paper's 20)."""
    stop: StopRule = "own"
    """"own": the planner's own estimate reaches alpha (planners without one stop on the true
    coverage); "true": the true coverage reaches alpha (needs a ground truth); "calibrated":
    the calibrated lower bound on the true coverage reaches alpha (planners without a
    calibration stop as with "own")."""
    seed: int = 0
    """Fixes the first view, the candidates of every step and the planners' random choices."""
    candidates: int | None = None
    """Candidates per step (None: the ε-net count for ``epsilon``)."""
    epsilon: float | None = None
    """ε-net: smallest visibility region as a fraction of W's area (None: 0.05, 60 views)."""
    fixed_candidates: bool = False
    """One candidate set for the whole episode (always so for planners that need it)."""
    progress: bool = False
    """A progress bar per episode."""
    snapshots: bool = False
    """Keep each step's belief (``EpisodeStep.snapshot``) for the episode viewers."""
    point_coverage_points: int = POINT_COVERAGE_POINTS
    """True-mesh samples of the field's point coverage and reconstruction scores
    (:mod:`activehof.planning.field_metrics`; needs a ground truth); 0 = not measured."""
    point_coverage_tau: float = POINT_COVERAGE_TAU
    """Distance within which a sample counts as observed (PB-NBV's 5 mm), metres."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", check_alpha(self.alpha))
        check_choices(self)
        if self.point_coverage_points < 0 or not self.point_coverage_tau > 0:
            raise ValueError(f"point coverage needs point_coverage_points >= 0 and "
                             f"point_coverage_tau > 0 metres, got {self.point_coverage_points}, "
                             f"{self.point_coverage_tau}")
        if self.max_views < 1:
            raise ValueError(f"max_views must be >= 1, got {self.max_views}")


@runtime_checkable
class StepObserver(Protocol):
    """Watches an episode of :func:`run_episode`: told when it starts, after every view (the
    step, with its observation and the candidates it was chosen from) and when it ends. The
    episode record, the snapshots and a robot's episode log
    (:class:`activehof.robot.RobotEpisodeLog`) are observers; an observer reads, it does not
    steer the episode."""

    def on_start(self, planner: Planner) -> None:
        """Before the first view."""
        ...

    def on_step(self, step: EpisodeStep) -> None:
        """After each view, the first one included, before the stopping rule is checked."""
        ...

    def on_end(self, record: EpisodeRecord) -> None:
        """After the last view, with the finished record."""
        ...


@dataclass(frozen=True)
class EpisodeViews:
    """Where an episode's views come from: the given first pose (4, 4) and the candidate
    source asked for the candidates (n, 4, 4) of the k-th chosen view (k = 1, 2, ...); and who
    watches them: ``observers`` are told of every step (:class:`StepObserver`)."""

    first: np.ndarray
    candidates: CandidateSource
    observers: tuple[StepObserver, ...] = ()


def first_reach(curve: Sequence[float | None] | None, alpha: float) -> int | None:
    """Number of views after which a per-view coverage ``curve`` first reaches ``alpha``
    (None: never)."""
    for k, value in enumerate(curve or [], start=1):
        if value is not None and value >= alpha - 1e-12:
            return k
    return None


@dataclass
class EpisodeStep:
    """One view of an episode."""

    pose: np.ndarray
    """(4, 4) camera_to_world of the view."""
    index: int
    """Index of the chosen candidate (-1 for the first view, which is given)."""
    coverage_pred: float | None
    """The planner's own coverage estimate after this view (None if it has none)."""
    coverage_true: float | None
    """True surface coverage after this view (None without a ground truth)."""
    seconds: float
    """Planner time for this view: choosing it (next_view) plus taking it in (reset/update)."""
    capture_seconds: float
    """Time the sensor took to capture the image."""
    views_left: int | None = None
    """The planner's own estimate, when choosing this view, of the views still needed (this one
    included): the cover planners' cover size; None for the others and the first view."""
    snapshot: PlannerSnapshot | None = None
    """The planner's belief after this view, with the candidates and gains it was chosen from
    (``run_episode(..., snapshots=True)`` and a planner with ``snapshot()``; else None)."""
    evidence: Evidence | None = None
    """What the planner knew after this view, the calibration's input (planners with an own
    estimate and a ``snapshot()``; else None)."""
    coverage_estimate: float | None = None
    """The calibrated estimate of the true coverage after this view (None without a
    calibration)."""
    coverage_bound: float | None = None
    """The calibrated lower bound on the true coverage for the episode's target (None without
    a calibration)."""
    calibrated_stop: bool = False
    """Whether the calibrated stop for the episode's target fired after this view."""
    point_coverage: float | None = None
    """PB-NBV's point coverage after this view: share of the true-mesh samples with a
    back-projected depth point within tau (None without a ground truth or any depth)."""
    point_coverage_seen: float | None = None
    """The same with the true samples the views see as the observed points (what a planner
    that reads only RGB observes; None without a ground truth)."""
    observation: Observation | None = field(default=None, repr=False, compare=False)
    """The image taken (kept, not serialised)."""
    candidates: np.ndarray | None = field(default=None, repr=False, compare=False)
    """(n, 4, 4) the candidates the view was chosen from (None for the first view; kept, not
    serialised)."""


@dataclass
class EpisodeRecord:
    """Everything an episode did, in order; the observations are kept but not serialised.
    The record is the episode's first :class:`StepObserver`: it keeps every step."""

    planner: str
    alpha: float
    max_views: int
    stop: str
    stopped_by: str = "cap"
    """Which rule ended the episode: "own", "true", "calibrated" or "cap"."""
    steps: list[EpisodeStep] = field(default_factory=list)
    reconstruction: dict[str, float] | None = None
    """Chamfer-L1 (m) and F-score (with precision, recall, tau) of the planner's final
    reconstruction against the true-mesh samples (None: no ground truth, or the planner makes
    no reconstruction)."""

    @property
    def views(self) -> int:
        return len(self.steps)

    @property
    def observations(self) -> list[Observation]:
        """The images taken, in order (the steps' observations)."""
        return [s.observation for s in self.steps if s.observation is not None]

    def on_start(self, planner: Planner) -> None:
        """A record starts empty."""

    def on_step(self, step: EpisodeStep) -> None:
        """Keep the step."""
        self.steps.append(step)

    def on_end(self, record: EpisodeRecord) -> None:
        """Nothing left to keep."""

    @property
    def poses(self) -> np.ndarray:
        """(K, 4, 4) poses of the views, in order."""
        return np.stack([s.pose for s in self.steps])

    def _per_view(self, values: list[float | None]) -> list[float] | None:
        return None if None in values else [float(v) for v in values if v is not None]

    @property
    def coverage_true(self) -> list[float] | None:
        """True coverage after each view (None without a ground truth)."""
        return self._per_view([s.coverage_true for s in self.steps])

    @property
    def coverage_pred(self) -> list[float] | None:
        """The planner's own estimate after each view (None for planners without one)."""
        return self._per_view([s.coverage_pred for s in self.steps])

    @property
    def coverage_bound(self) -> list[float] | None:
        """The calibrated lower bound after each view (None without a calibration)."""
        return self._per_view([s.coverage_bound for s in self.steps])

    @property
    def point_coverage(self) -> list[float] | None:
        """PB-NBV's point coverage (depth) after each view (None where not measured)."""
        return self._per_view([s.point_coverage for s in self.steps])

    @property
    def point_coverage_seen(self) -> list[float] | None:
        """Point coverage with the seen true samples as observed points, after each view."""
        return self._per_view([s.point_coverage_seen for s in self.steps])

    @property
    def seconds(self) -> float:
        """Total planner time (sensor time excluded)."""
        return float(sum(s.seconds for s in self.steps))

    @property
    def seconds_per_view(self) -> float:
        """Mean planner time per view (the first view's taking-in included)."""
        return self.seconds / max(self.views, 1)

    @property
    def path_length(self) -> float:
        """Metres the camera travelled between consecutive views (straight lines)."""
        return path_length(self.poses) if self.steps else 0.0

    def views_to(self, alpha: float) -> int | None:
        """Views needed until the true coverage first reached alpha, or None if it never did."""
        return first_reach(self.coverage_true, alpha)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON (poses as nested lists)."""
        return {
            "planner": self.planner, "alpha": self.alpha, "max_views": self.max_views,
            "stop": self.stop, "stopped_by": self.stopped_by, "views": self.views,
            "coverage_true": self.coverage_true, "coverage_pred": self.coverage_pred,
            "coverage_estimate": [s.coverage_estimate for s in self.steps],
            "coverage_bound": self.coverage_bound, "seconds": self.seconds,
            "point_coverage": self.point_coverage,
            "point_coverage_seen": self.point_coverage_seen,
            "reconstruction": self.reconstruction, "seconds_per_view": self.seconds_per_view,
            "path_length": self.path_length,
            "steps": [{"index": s.index, "pose": s.pose.tolist(),
                       "coverage_pred": s.coverage_pred, "coverage_true": s.coverage_true,
                       "seconds": s.seconds, "capture_seconds": s.capture_seconds,
                       "views_left": s.views_left,
                       "evidence": None if s.evidence is None else asdict(s.evidence),
                       "coverage_estimate": s.coverage_estimate,
                       "coverage_bound": s.coverage_bound,
                       "point_coverage": s.point_coverage,
                       "point_coverage_seen": s.point_coverage_seen}
                      for s in self.steps],
        }


def stop_reason(record: EpisodeRecord, planner_has_estimate: bool) -> str | None:
    """Why the episode stops after its last step under its stop rule ("calibrated", "own",
    "true", or "cap" at the view budget), or None to go on."""
    step = record.steps[-1]
    if record.stop == "calibrated" and step.coverage_bound is not None:
        if step.calibrated_stop:
            return "calibrated"
    elif record.stop in ("own", "calibrated") and planner_has_estimate:
        if step.coverage_pred is not None and step.coverage_pred >= record.alpha:
            return "own"
    elif step.coverage_true is not None and step.coverage_true >= record.alpha:
        return "true"
    if record.views >= record.max_views:
        return "cap"
    return None


def _check_reachable(views: EpisodeViews, settings: EpisodeSettings,
                     ground_truth: GroundTruth | None) -> None:
    if settings.stop != "true":
        return
    if ground_truth is None:
        raise ValueError("stop='true' needs a ground truth to measure the true coverage")
    if isinstance(views.candidates, FixedCandidates):
        best = ground_truth.max_coverage(views.candidates.poses, views.first)
        if best < settings.alpha:
            raise UnreachableCoverageError(
                f"coverage {settings.alpha:.3f} is unreachable: all candidate views together "
                f"cover {best:.3f} of the visible surface; lower alpha or use more candidates")


class SnapshotTaker:
    """The observer that keeps the planner's belief of each step (``EpisodeStep.snapshot``,
    with the candidates and scores it chose from), for the episode viewers
    (``EpisodeSettings.snapshots``)."""

    def __init__(self) -> None:
        self.planner: Planner | None = None

    def on_start(self, planner: Planner) -> None:
        self.planner = planner

    def on_step(self, step: EpisodeStep) -> None:
        planner, cands = self.planner, step.candidates
        snap = planner.snapshot() if isinstance(planner, Snapshots) else None
        if snap is not None and cands is not None:
            gains = planner.last_gains if isinstance(planner, ScoresCandidates) else None
            snap.candidates = cands[:, :3, 3].copy()
            snap.gains = None if gains is None else np.asarray(gains, float).copy()
        step.snapshot = snap

    def on_end(self, record: EpisodeRecord) -> None:
        self.planner = None


class _TrueCoverage:
    """The union of the true surface points the views so far saw."""

    def __init__(self, ground_truth: GroundTruth | None):
        self.ground_truth = ground_truth
        self.seen: np.ndarray | None = None

    def add(self, pose: np.ndarray) -> float | None:
        if self.ground_truth is None:
            return None
        vis = self.ground_truth.visibility(pose[None])[0]
        self.seen = vis if self.seen is None else self.seen | vis
        return float(self.seen.mean())


def step_evidence(planner: Planner, alpha: float) -> dict[str, Any]:
    """The planner's evidence now, with its calibrated estimate, bound and stop for ``alpha``
    (the :class:`EpisodeStep` fields; empty where it has none)."""
    if not isinstance(planner, ReportsEvidence):
        return {}
    # The evidence once (it projects the belief into every image taken), then the calibration.
    evidence = planner.evidence()
    out: dict[str, Any] = {"evidence": evidence}
    if evidence is not None and planner.calibration is not None:
        estimate, bound, stop = planner.calibration.assess(evidence, alpha)
        out.update(coverage_estimate=estimate, coverage_bound=bound, calibrated_stop=stop)
    return out


def run_episode(planner: Planner, sensor: Sensor, views: EpisodeViews,
                settings: EpisodeSettings | None = None,
                ground_truth: GroundTruth | None = None) -> EpisodeRecord:
    """Drive ``planner`` with ``sensor`` from ``views.first`` until a stopping rule fires.

    A planner that ``ReportsEvidence`` has its evidence recorded after each view and, with a
    calibration, the calibrated estimate and lower bound (what ``stop="calibrated"`` stops on).
    Every step goes to the record, then (``settings.snapshots``) to a :class:`SnapshotTaker`,
    then to ``views.observers``.

    Raises UnreachableCoverageError when, with fixed candidates, the true stopping rule and a
    ground truth, not even all candidates together reach alpha; EmptyMaskError when an image
    does not show the object.
    """
    settings = settings or EpisodeSettings()
    _check_reachable(views, settings, ground_truth)
    record = EpisodeRecord(planner.name, settings.alpha, int(settings.max_views), settings.stop)
    observers: list[StepObserver] = [record, *([SnapshotTaker()] if settings.snapshots else []),
                                     *views.observers]
    for observer in observers:
        observer.on_start(planner)
    truth = _TrueCoverage(ground_truth)
    points = (PointCoverage(ground_truth, settings.point_coverage_points,
                            settings.point_coverage_tau)
              if ground_truth is not None and settings.point_coverage_points else None)
    bar = tqdm(total=settings.max_views, desc=planner.name, unit="view",
               disable=not settings.progress, leave=False)

    def take(pose: np.ndarray, index: int, choose_seconds: float,
             cands: np.ndarray | None = None, views_left: int | None = None) -> str | None:
        t0 = time.perf_counter()
        obs = sensor.capture(pose)
        capture_s = time.perf_counter() - t0
        require_object_in_view(obs)
        t0 = time.perf_counter()
        planner.reset(obs) if cands is None else planner.update(obs)
        plan_s = time.perf_counter() - t0 + choose_seconds
        true = truth.add(pose)
        field_cov: dict[str, Any] = {} if points is None else dict(
            zip(("point_coverage", "point_coverage_seen"), points.add(obs), strict=True))
        step = EpisodeStep(np.asarray(pose, float), index, planner.predicted_coverage(), true,
                           plan_s, capture_s, views_left, None, observation=obs,
                           candidates=cands, **step_evidence(planner, settings.alpha),
                           **field_cov)
        for observer in observers:
            observer.on_step(step)
        bar.update(1)
        return stop_reason(record, step.coverage_pred is not None)

    try:
        reason = take(np.asarray(views.first, float), -1, 0.0)
        while reason is None:
            cands = views.candidates(record.views)
            t0 = time.perf_counter()
            index = planner.next_view(cands)
            left = planner.views_left() if isinstance(planner, EstimatesViewsLeft) else None
            reason = take(cands[index], index, time.perf_counter() - t0, cands, left)
    finally:
        bar.close()
    record.stopped_by = reason
    if points is not None:
        recon = final_reconstruction(planner)
        record.reconstruction = None if recon is None else reconstruction_scores(recon,
                                                                                 points.points)
    for observer in observers:
        observer.on_end(record)
    return record
