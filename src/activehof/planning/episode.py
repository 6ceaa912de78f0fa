"""The episode runner: any planner, any Sensor, one stopping rule, every step recorded.

Stopping rules, checked after every view:

* ``stop="own"``: the planner's own estimate reaches alpha (Active-HOF: |X_V^{1:k}| >= alpha |X|).
  Planners without an estimate (random, uniform, info-gain) stop on the true coverage instead,
  when a ground truth is given; the record says which rule fired.
* ``stop="true"``: the true coverage reaches alpha (needs a ground truth).
* always: the hard limit of ``max_views`` views (20 by default, as in the paper).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from activehof.capture.sensor import Observation, Sensor, require_object_in_view
from activehof.planning.base import (
    CandidateSource,
    FixedCandidates,
    Planner,
    UnreachableCoverageError,
    check_alpha,
)
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.snapshot import PlannerSnapshot

STOP_RULES = ("own", "true")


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
    snapshot: PlannerSnapshot | None = None
    """The planner's belief after this view, with the candidates and gains it was chosen from
    (``run_episode(..., snapshots=True)`` and a planner with ``snapshot()``; else None)."""


@dataclass
class EpisodeRecord:
    """Everything an episode did, in order; ``observations`` are kept but not serialised."""

    planner: str
    alpha: float
    max_views: int
    stop: str
    stopped_by: str = "cap"
    """Which rule ended the episode: "own", "true" or "cap"."""
    steps: list[EpisodeStep] = field(default_factory=list)
    observations: list[Observation] = field(default_factory=list, repr=False)

    @property
    def views(self) -> int:
        return len(self.steps)

    @property
    def poses(self) -> np.ndarray:
        """(K, 4, 4) poses of the views, in order."""
        return np.stack([s.pose for s in self.steps])

    @property
    def coverage_true(self) -> list[float] | None:
        if any(s.coverage_true is None for s in self.steps):
            return None
        return [float(s.coverage_true) for s in self.steps]

    @property
    def coverage_pred(self) -> list[float] | None:
        if any(s.coverage_pred is None for s in self.steps):
            return None
        return [float(s.coverage_pred) for s in self.steps]

    @property
    def seconds(self) -> float:
        """Total planner time (sensor time excluded)."""
        return float(sum(s.seconds for s in self.steps))

    def views_to(self, alpha: float) -> int | None:
        """Views needed until the true coverage first reached alpha, or None if it never did."""
        for k, value in enumerate(self.coverage_true or [], start=1):
            if value >= alpha - 1e-12:
                return k
        return None

    def to_dict(self) -> dict:
        """Plain data for JSON (poses as nested lists)."""
        return {
            "planner": self.planner, "alpha": self.alpha, "max_views": self.max_views,
            "stop": self.stop, "stopped_by": self.stopped_by, "views": self.views,
            "coverage_true": self.coverage_true, "coverage_pred": self.coverage_pred,
            "seconds": self.seconds,
            "steps": [{"index": s.index, "pose": s.pose.tolist(),
                       "coverage_pred": s.coverage_pred, "coverage_true": s.coverage_true,
                       "seconds": s.seconds, "capture_seconds": s.capture_seconds}
                      for s in self.steps],
        }


def _stop_reason(record: EpisodeRecord, planner_has_estimate: bool) -> str | None:
    step = record.steps[-1]
    if record.stop == "own" and planner_has_estimate:
        if step.coverage_pred >= record.alpha:
            return "own"
    elif step.coverage_true is not None and step.coverage_true >= record.alpha:
        return "true"
    if record.views >= record.max_views:
        return "cap"
    return None


def run_episode(planner: Planner, sensor: Sensor, first_pose: np.ndarray,
                candidates: CandidateSource, alpha: float, max_views: int = 20,
                stop: str = "own", ground_truth: GroundTruth | None = None,
                progress: bool = False, snapshots: bool = False) -> EpisodeRecord:
    """Drive ``planner`` with ``sensor`` from ``first_pose`` (4, 4) until a stopping rule fires.

    snapshots: keep the planner's belief of every step (``EpisodeStep.snapshot``) for the
    episode viewers.

    candidates(k) gives the candidate poses (n, 4, 4) for the k-th chosen view (k = 1, 2, ...).
    Raises UnreachableCoverageError for alpha outside (0, 1] or, with fixed candidates and a
    ground truth, an alpha that not even all candidates together reach; EmptyMaskError when an
    image does not show the object.
    """
    alpha = check_alpha(alpha)
    if stop not in STOP_RULES:
        raise ValueError(f"unknown stopping rule {stop!r}; use one of {STOP_RULES}")
    if max_views < 1:
        raise ValueError(f"max_views must be >= 1, got {max_views}")
    if stop == "true" and ground_truth is None:
        raise ValueError("stop='true' needs a ground truth to measure the true coverage")
    if stop == "true" and isinstance(candidates, FixedCandidates):
        best = ground_truth.max_coverage(candidates.poses, first_pose)
        if best < alpha:
            raise UnreachableCoverageError(
                f"coverage {alpha:.3f} is unreachable: all candidate views together cover "
                f"{best:.3f} of the visible surface; lower alpha or use more candidates")
    record = EpisodeRecord(planner.name, alpha, int(max_views), stop)
    seen = None
    bar = tqdm(total=max_views, desc=planner.name, unit="view", disable=not progress,
               leave=False)

    def take(pose: np.ndarray, index: int, choose_seconds: float, first: bool,
             cands: np.ndarray | None = None) -> str | None:
        nonlocal seen
        t0 = time.perf_counter()
        obs = sensor.capture(pose)
        capture_s = time.perf_counter() - t0
        require_object_in_view(obs)
        t0 = time.perf_counter()
        planner.reset(obs) if first else planner.update(obs)
        plan_s = time.perf_counter() - t0 + choose_seconds
        true = None
        if ground_truth is not None:
            vis = ground_truth.visibility(pose[None])[0]
            seen = vis if seen is None else seen | vis
            true = float(seen.mean())
        snap = None
        if snapshots and callable(getattr(planner, "snapshot", None)):
            snap = planner.snapshot()
            if snap is not None and cands is not None:
                gains = getattr(planner, "last_gains", None)
                snap.candidates = cands[:, :3, 3].copy()
                snap.gains = None if gains is None else np.asarray(gains, float).copy()
        record.steps.append(EpisodeStep(np.asarray(pose, float), index,
                                        planner.predicted_coverage(), true, plan_s, capture_s,
                                        snap))
        record.observations.append(obs)
        bar.update(1)
        return _stop_reason(record, record.steps[-1].coverage_pred is not None)

    try:
        reason = take(np.asarray(first_pose, float), -1, 0.0, first=True)
        while reason is None:
            cands = candidates(record.views)
            t0 = time.perf_counter()
            index = planner.next_view(cands)
            reason = take(cands[index], index, time.perf_counter() - t0, first=False,
                          cands=cands)
    finally:
        bar.close()
    record.stopped_by = reason
    return record
