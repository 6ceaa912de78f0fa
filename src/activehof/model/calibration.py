"""A calibrated estimate of the true coverage, with a conformal lower bound (issue 27).

A planner on a robot knows only its own coverage estimate c = |X_V^{1:k}| / |X| on its belief,
and that estimate is off in both directions: too high on open shapes whose prediction has a lid
(the demo shoe: 0.80 at view 2, true 0.60), too low on closed everyday objects. After each view
the planner's *evidence* (:class:`Evidence`: its own coverage and how it moved, the views taken,
how much its belief changed, and how much of its belief the masks taken contradict) is mapped to

* an estimate ŷ(x) of the true coverage: least squares on a fixed basis of the evidence;
* for a target α, a lower bound L_α(x) = ŷ(x) − q_α σ(x): σ(x) a fitted scale of the error,
  q_α the smallest margin for which stopping at the first view with L_α ≥ α ends below α in
  at most a share δ of the calibration episodes (conformal risk control, Angelopoulos et al.
  2022: with n episodes, q_α is the smallest q with (failures(q) + 1) / (n + 1) ≤ δ).

**The guarantee**: the true coverage never falls as views are added, so a larger margin can
only stop later (or not at all), and the failure "the stop fired below α" is monotone in q.
Conformal risk control then gives, for a new episode exchangeable with the calibration
episodes, P(the calibrated stop fires at a true coverage below α) ≤ δ. An episode whose target
is out of reach within the view limit never stops early; it ends at the limit, as under any
rule (the reports count those "capped"). Margins are fitted on a grid of targets
(:data:`LEVELS`); a target between two is served by the next level up (stopping at true
coverage >= that level is stopping at >= the target). It holds for objects, first views and
candidates drawn like those of the calibration episodes (procedural training objects, the
simulated camera, the same settings); on other objects (real scans, captures) it is an
assumption, measured in docs/planning.md.

The calibration of a model is a JSON file beside its weights (``<name>.calibration.json``,
versioned, one entry per planner), read by :func:`activehof.model.load_predictor`; refit it with
``activehof calibrate``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from activehof.capture.sensor import Observation
from activehof.geometry.camera import in_image, project
from activehof.io import CorruptFileError, atomic_write_json, read_json

VERSION = 2
"""Format version of a calibration file (a file of another version is refused)."""
LEVELS = tuple(round(0.5 + 0.01 * i, 2) for i in range(50))
"""The targets a margin q_α is fitted for: 0.50, 0.51, ..., 0.99."""
SIGMA_FLOOR = 0.01
"""Smallest error scale σ, so that no step's score is divided by ~0."""


@dataclass(frozen=True)
class Evidence:
    """What a coverage planner knows after view k, the input of the calibration."""

    own: float
    """Its own coverage estimate |X_V^{1:k}| / |X| on the current belief."""
    views: int
    """Views taken (k)."""
    own_change: float
    """own minus the own estimate after view k - 1 (0 after the first view)."""
    target_change: float
    """|X| now over |X| after view k - 1, minus 1 (clipped to [-1, 1]): how much the belief
    moved with the last image."""
    outside_masks: float
    """Share of the belief's points that some image taken shows off the object (projected
    inside the image, but off its mask): what the masks contradict."""


def _mask_votes(points: np.ndarray, observations: Sequence[Observation], margin: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """(judged, held) (N,) counts: the images a point projects into (in front of the camera),
    and those of them whose mask, grown by ``margin`` pixels, holds it."""
    from scipy import ndimage

    judged = np.zeros(len(points), int)
    held = np.zeros(len(points), int)
    for obs in observations:
        uv, z = project(points, obs.camera_to_world, obs.intrinsics)
        inside = in_image(uv, z, obs.intrinsics)
        mask = obs.mask if not margin else ndimage.binary_dilation(obs.mask, iterations=margin)
        px = np.clip(uv[:, 0].astype(int), 0, obs.intrinsics.width - 1)
        py = np.clip(uv[:, 1].astype(int), 0, obs.intrinsics.height - 1)
        judged += inside
        held += inside & mask[py, px]
    return judged, held


def outside_masks(points: np.ndarray, observations: Sequence[Observation],
                  margin: int = 1) -> np.ndarray:
    """(N,) bool: points (N, 3) that project inside some observation's image, in front of it,
    but off its mask grown by ``margin`` pixels (the evidence that the belief is wrong there)."""
    judged, held = _mask_votes(points, observations, margin)
    off: np.ndarray = judged > held
    return off


def mask_confidence(points: np.ndarray, observations: Sequence[Observation],
                    margin: int = 1) -> np.ndarray:
    """(N,) in [0, 1]: per point of a belief, the share of the images that see its direction
    (it projects into them) whose mask holds it; 1 where no image judges it. 1 = backed by
    every silhouette taken, 0 = contradicted by all of them (the episode page colours by it)."""
    judged, held = _mask_votes(points, observations, margin)
    confidence: np.ndarray = np.where(judged > 0, held / np.maximum(judged, 1), 1.0)
    return confidence


def evidence_after(own: list[float], targets: list[int], points: np.ndarray,
                   observations: Sequence[Observation]) -> Evidence:
    """The evidence after the last of k views: own estimates and |X| after each view so far,
    the belief's points now and the observations taken."""
    k = len(own)
    change = own[-1] - own[-2] if k > 1 else 0.0
    moved = targets[-1] / max(targets[-2], 1) - 1.0 if k > 1 else 0.0
    return Evidence(float(own[-1]), k, float(change), float(np.clip(moved, -1.0, 1.0)),
                    float(outside_masks(points, observations).mean()) if len(points) else 0.0)


def _basis(e: Evidence) -> np.ndarray:
    """The regression basis of one step's evidence."""
    c, m, k = e.own, e.outside_masks, max(int(e.views), 1)
    return np.array([1.0, c, c * c, 1.0 / k, e.own_change, e.target_change, m, c * m, c / k])


def _sigma_basis(e: Evidence) -> np.ndarray:
    return np.array([1.0, e.own, 1.0 / max(int(e.views), 1), e.outside_masks])


def _level_index(alpha: float) -> int:
    """Index into :data:`LEVELS` of the first level at or above ``alpha`` (len: none)."""
    return int(np.searchsorted(np.asarray(LEVELS), alpha - 1e-9))


@dataclass(frozen=True)
class PlannerCalibration:
    """The fitted estimate and the margins of one planner (see the module docstring)."""

    coefficients: tuple[float, ...]
    sigma_coefficients: tuple[float, ...]
    quantiles: tuple[float, ...]
    """q_α for each of :data:`LEVELS` (inf: no margin stops safely often enough)."""
    delta: float
    """The calibrated stop ends below its target in at most this share of episodes."""
    episodes: int
    """Calibration episodes (those the margins were fitted on)."""

    def estimate(self, evidence: Evidence) -> float:
        """ŷ: the estimated true coverage, in [0, 1]."""
        return float(np.clip(_basis(evidence) @ np.asarray(self.coefficients), 0.0, 1.0))

    def sigma(self, evidence: Evidence) -> float:
        return max(float(_sigma_basis(evidence) @ np.asarray(self.sigma_coefficients)),
                   SIGMA_FLOOR)

    def quantile(self, alpha: float) -> float:
        """q_α: the margin of the first level at or above ``alpha`` (inf above 0.99)."""
        index = _level_index(alpha)
        return self.quantiles[index] if index < len(LEVELS) else math.inf

    def level(self, alpha: float) -> float:
        """The level whose margin serves ``alpha`` (inf above the last)."""
        index = _level_index(alpha)
        return LEVELS[index] if index < len(LEVELS) else math.inf

    def bound(self, evidence: Evidence, alpha: float) -> float:
        """L_α: the lower bound on the true coverage for a stop at target ``alpha``: stop when
        it reaches the level that serves alpha (0 where there is no margin)."""
        return self._bound(self.estimate(evidence), evidence, alpha)

    def _bound(self, estimate: float, evidence: Evidence, alpha: float) -> float:
        q = self.quantile(alpha)
        if not math.isfinite(q):
            return 0.0
        return float(np.clip(estimate - q * self.sigma(evidence), 0.0, 1.0))

    def stops(self, evidence: Evidence, alpha: float) -> bool:
        """Whether the calibrated stop for target ``alpha`` ends the episode now."""
        return self.assess(evidence, alpha)[2]

    def assess(self, evidence: Evidence, alpha: float) -> tuple[float, float, bool]:
        """(estimate, lower bound for target ``alpha``, whether the calibrated stop fires)."""
        estimate = self.estimate(evidence)
        bound = self._bound(estimate, evidence, alpha)
        return estimate, bound, bound >= self.level(alpha) - 1e-12


@dataclass(frozen=True)
class Trajectory:
    """One calibration episode: the evidence and the true coverage after each view."""

    evidence: list[Evidence]
    true: list[float]
    group: str = ""
    """What the episode belongs to (its object): fit and calibration halves split by it."""


def _lstsq(x: np.ndarray, y: np.ndarray, ridge: float = 1e-4) -> np.ndarray:
    coef: np.ndarray = np.linalg.solve(x.T @ x + ridge * np.eye(x.shape[1]), x.T @ y)
    return coef


def fit_planner(trajectories: Sequence[Trajectory], delta: float = 0.1, seed: int = 0
                ) -> PlannerCalibration:
    """Fit ŷ and σ on half of the objects, and the margins on the other half."""
    if not 0 < delta < 1:
        raise ValueError(f"delta is the share of episodes the stop may end below its target, "
                         f"in (0, 1); got {delta}")
    groups = sorted({t.group for t in trajectories})
    if len(trajectories) < 4 or len(groups) < 2:
        raise ValueError(f"calibration needs at least 4 episodes on 2 objects, got "
                         f"{len(trajectories)} on {len(groups)}")
    rng = np.random.default_rng(seed)
    fit_groups = set(rng.permutation(groups)[: len(groups) // 2].tolist())
    fit = [t for t in trajectories if t.group in fit_groups]
    cal = [t for t in trajectories if t.group not in fit_groups]
    x = np.stack([_basis(e) for t in fit for e in t.evidence])
    y = np.array([v for t in fit for v in t.true])
    coef = _lstsq(x, y)
    residual = np.abs(np.clip(x @ coef, 0, 1) - y)
    sigma_coef = _lstsq(np.stack([_sigma_basis(e) for t in fit for e in t.evidence]), residual)
    partial = PlannerCalibration(tuple(coef.tolist()), tuple(sigma_coef.tolist()), (), delta,
                                 len(cal))
    quantiles = tuple(margin(partial, cal, level, delta) for level in LEVELS)
    return PlannerCalibration(partial.coefficients, partial.sigma_coefficients, quantiles,
                              delta, len(cal))


def _scores(calibration: PlannerCalibration, trajectory: Trajectory
            ) -> tuple[np.ndarray, np.ndarray]:
    """(ŷ, σ) after each view of an episode."""
    est = np.array([calibration.estimate(e) for e in trajectory.evidence])
    sig = np.array([calibration.sigma(e) for e in trajectory.evidence])
    return est, sig


def _fires_below(est: np.ndarray, sig: np.ndarray, true: Sequence[float], level: float,
                 q: float) -> bool:
    """:func:`stopped_below` on an episode's precomputed (ŷ, σ)."""
    fired = np.flatnonzero(est - q * sig >= level - 1e-12)
    return bool(len(fired)) and true[int(fired[0])] < level - 1e-12


def stopped_below(calibration: PlannerCalibration, trajectory: Trajectory, level: float,
                  q: float) -> bool:
    """Whether the stop at the first view with ŷ - q σ >= level fires below ``level`` (an
    episode where it never fires runs to the view limit: not a wrong stop, and counted apart,
    as "capped", where the reports show the stops)."""
    return _fires_below(*_scores(calibration, trajectory), trajectory.true, level, q)


def margin(calibration: PlannerCalibration, episodes: Sequence[Trajectory], level: float,
           delta: float) -> float:
    """q_level: the smallest margin whose stop ends below ``level`` in few enough episodes,
    (failures + 1) / (n + 1) <= delta (inf: none does)."""
    n = len(episodes)
    allowed = math.floor(delta * (n + 1) - 1 + 1e-9)
    if allowed < 0:
        return math.inf
    scores = [(*_scores(calibration, t), t.true) for t in episodes]
    # The stop changes only where some step's (ŷ - level) / σ crosses q: try those values.
    candidates = sorted({float(v) for est, sig, _ in scores for v in (est - level) / sig}
                        | {0.0})
    for q in [c for c in candidates if c >= 0.0]:
        if sum(_fires_below(est, sig, true, level, q) for est, sig, true in scores) <= allowed:
            return q
    return math.inf


@dataclass
class CoverageCalibration:
    """The calibrations of a model's planners, as saved beside its weights."""

    model: str
    """The weights' name or digest the episodes ran with."""
    planners: dict[str, PlannerCalibration] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    """How the calibration episodes ran (objects, image size, candidates, ...)."""

    def for_planner(self, name: str) -> PlannerCalibration | None:
        return self.planners.get(name)

    def save(self, path: str | Path) -> None:
        """Write it atomically (a level without a margin, q = inf, is saved as null)."""
        planners = {k: {**asdict(v), "levels": list(LEVELS),
                        "quantiles": [q if math.isfinite(q) else None for q in v.quantiles]}
                    for k, v in self.planners.items()}
        atomic_write_json(path, {"version": VERSION, "model": self.model,
                                 "settings": self.settings, "planners": planners})

    @classmethod
    def load(cls, path: str | Path) -> CoverageCalibration:
        """Read a calibration file; CorruptFileError names the file and what is wrong."""
        data = read_json(path, "calibration file")
        if not isinstance(data, dict) or data.get("version") != VERSION:
            found = data.get("version") if isinstance(data, dict) else type(data).__name__
            raise CorruptFileError(f"{path}: not a version-{VERSION} calibration file (version "
                                   f"{found!r}); refit it with `activehof calibrate`")
        planners = {}
        try:
            for name, entry in dict(data["planners"]).items():
                if [round(float(v), 2) for v in entry["levels"]] != list(LEVELS):
                    raise ValueError("its levels are not this version's")
                planners[str(name)] = PlannerCalibration(
                    tuple(float(v) for v in entry["coefficients"]),
                    tuple(float(v) for v in entry["sigma_coefficients"]),
                    tuple(math.inf if q is None else float(q) for q in entry["quantiles"]),
                    float(entry["delta"]), int(entry["episodes"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise CorruptFileError(f"{path}: a planner entry is damaged ({exc!r}); refit it "
                                   "with `activehof calibrate`") from exc
        return cls(str(data.get("model", "")), planners, dict(data.get("settings") or {}))


def calibration_path(weights: str | Path) -> Path:
    """The calibration file beside a weights file: ``<stem>.calibration.json``."""
    weights = Path(weights)
    return weights.with_name(weights.stem + ".calibration.json")

