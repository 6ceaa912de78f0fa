"""A calibrated estimate of the true coverage, with a conformal lower bound (issue 27).

A planner on a robot knows only its own coverage estimate c = |X_V^{1:k}| / |X| on its belief,
and that estimate is off in both directions: too high on open shapes whose prediction has a lid
(the demo shoe: 0.80 at view 2, true 0.60), too low on closed everyday objects. After each view
the planner's *evidence* (:class:`Evidence`: its own coverage and how it moved, the views taken,
how much its belief changed, how much of its belief the masks taken contradict, how much of the
view sphere the views have looked from, and how much of the silhouettes the belief leaves
empty) is mapped to

* an estimate ŷ(x) of the true coverage: gradient-boosted trees of the evidence
  (:mod:`activehof.model.regressors`);
* for a target α, a lower bound L_α(x) = ŷ(x) − q_α σ(x): σ(x) trees of ŷ's absolute error,
  q_α the smallest margin for which stopping at the first view with L_α ≥ α ends below α in
  at most a share δ of the calibration episodes (conformal risk control, Angelopoulos et al.
  2022: with n episodes, q_α is the smallest q with (failures(q) + 1) / (n + 1) ≤ δ). ŷ and σ
  are fitted on half of the objects, q_α on the other half (split conformal).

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
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from activehof.capture.sensor import Observation
from activehof.geometry.camera import in_image, project
from activehof.io import CorruptFileError, atomic_write_json, read_json
from activehof.model.regressors import Regressor, fit_trees, regressor_from_dict

VERSION = 3
"""Format version of a calibration file (a file of another version is refused). 3: the
evidence of the view sphere and the silhouettes, and regressors named by their features."""
LEVELS = tuple(round(0.5 + 0.01 * i, 2) for i in range(50))
"""The targets a margin q_α is fitted for: 0.50, 0.51, ..., 0.99."""
SIGMA_FLOOR = 0.01
"""Smallest error scale σ, so that no step's score is divided by ~0."""


@dataclass(frozen=True)
class Evidence:
    """What a coverage planner knows after view k, the input of the calibration.

    The first five fields describe the belief; the last four the object as the images show it,
    which the belief cannot be wrong about: how much of the view sphere the views taken have
    looked from, and how much of the object's silhouettes the belief leaves empty."""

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
    sphere_near: float
    """Share of the directions around the object within 45 degrees of some view taken
    (:func:`sphere_coverage`): how densely the views have looked all round."""
    sphere_seen: float
    """Share of the directions within 90 degrees of some view taken: the union of the
    hemispheres the views face, the normals a convex object shows them."""
    spread: float
    """1 - |mean of the unit view directions|: 0 when every view looks from one side."""
    silhouette_missed: float
    """Mean over the images taken of the share of the mask's cells that no belief point
    projects near (:func:`silhouette_missed`): the object the belief lacks."""


SPHERE_DIRECTIONS = 256
"""Directions of the Fibonacci lattice the view-sphere shares are counted on."""
SILHOUETTE_CELLS = 32
"""Cells per image side on which the silhouette agreement is judged (4 px at 128 px): coarse
enough that a predicted point cloud of a few thousand points fills the object's cells."""
EVIDENCE_POINTS = 2048
"""At most this many of the belief's points (an even stride) judge the silhouette cells: a
share needs no more, and the cell marking is the costly part of the evidence."""


def view_directions(poses: np.ndarray) -> np.ndarray:
    """(V, 3) unit directions from the looked-at centre to each camera of poses (V, 4, 4):
    minus the optical axis, as every camera looks at the centre of the view space."""
    axes = -np.asarray(poses, float)[:, :3, 2]
    out: np.ndarray = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    return out


def sphere_coverage(directions: np.ndarray, angle_deg: float,
                    lattice: int = SPHERE_DIRECTIONS) -> float:
    """Share of a Fibonacci lattice of unit directions within ``angle_deg`` of some of the
    unit ``directions`` (V, 3): the solid angle the views taken have covered, up to the
    lattice's resolution (0 with no direction)."""
    from activehof.geometry.visibility import fibonacci_sphere

    if len(directions) == 0:
        return 0.0
    cosine = fibonacci_sphere(lattice) @ np.asarray(directions, float).T
    return float(np.mean(cosine.max(axis=1) >= np.cos(np.radians(angle_deg)) - 1e-12))


def direction_spread(directions: np.ndarray) -> float:
    """1 - the length of the mean of unit ``directions`` (V, 3): 0 for one direction (or
    none), near 1 for directions spread evenly all round."""
    if len(directions) == 0:
        return 0.0
    return float(1.0 - np.linalg.norm(np.asarray(directions, float).mean(axis=0)))


def _mask_votes(points: np.ndarray, observations: Sequence[Observation], margin: int,
                cells: int = 0) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """(judged, held) (N,) counts: the images a point projects into (in front of the camera),
    and those of them whose mask, grown by ``margin`` pixels, holds it; with ``cells``, also
    each image's :func:`silhouette_missed` share on those cells (of at most
    :data:`EVIDENCE_POINTS` of the points, an even stride). One projection per image."""
    from scipy import ndimage

    stride = -(-len(points) // EVIDENCE_POINTS) if len(points) else 1
    judged = np.zeros(len(points), int)
    held = np.zeros(len(points), int)
    missed = []
    for obs in observations:
        uv, z = project(points, obs.camera_to_world, obs.intrinsics)
        inside = in_image(uv, z, obs.intrinsics)
        mask = obs.mask if not margin else ndimage.binary_dilation(obs.mask, iterations=margin)
        px = np.clip(uv[:, 0].astype(int), 0, obs.intrinsics.width - 1)
        py = np.clip(uv[:, 1].astype(int), 0, obs.intrinsics.height - 1)
        judged += inside
        held += inside & mask[py, px]
        if cells:
            missed.append(_missed_cells(uv[::stride], inside[::stride], obs.mask, cells))
    return judged, held, missed


def outside_masks(points: np.ndarray, observations: Sequence[Observation],
                  margin: int = 1) -> np.ndarray:
    """(N,) bool: points (N, 3) that project inside some observation's image, in front of it,
    but off its mask grown by ``margin`` pixels (the evidence that the belief is wrong there)."""
    judged, held, _ = _mask_votes(points, observations, margin)
    off: np.ndarray = judged > held
    return off


def mask_confidence(points: np.ndarray, observations: Sequence[Observation],
                    margin: int = 1) -> np.ndarray:
    """(N,) in [0, 1]: per point of a belief, the share of the images that see its direction
    (it projects into them) whose mask holds it; 1 where no image judges it. 1 = backed by
    every silhouette taken, 0 = contradicted by all of them (the episode page colours by it)."""
    judged, held, _ = _mask_votes(points, observations, margin)
    confidence: np.ndarray = np.where(judged > 0, held / np.maximum(judged, 1), 1.0)
    return confidence


def _object_cells(mask: np.ndarray, cells: int) -> np.ndarray:
    """(cells, cells) bool: the cells of a mask (H, W) at least half of whose pixels are on it."""
    h, w = mask.shape
    if h % cells == 0 and w % cells == 0:  # the usual square image: one reshape
        cell: np.ndarray = 2 * mask.reshape(cells, h // cells, cells, w // cells).sum(
            axis=(1, 3)) >= (h // cells) * (w // cells)
        return cell
    rows = np.arange(cells) * h // cells
    cols = np.arange(cells) * w // cells
    on = np.add.reduceat(np.add.reduceat(mask.astype(np.int32), rows, axis=0), cols, axis=1)
    size = np.diff(np.append(rows, h))[:, None] * np.diff(np.append(cols, w))[None, :]
    cell = 2 * on >= size
    return cell


def _missed_cells(uv: np.ndarray, inside: np.ndarray, mask: np.ndarray, cells: int) -> float:
    """Share of a mask's object cells that no projected point (pixel coordinates uv (N, 2),
    ``inside`` the image and in front) falls into or next to."""
    h, w = mask.shape
    obj = _object_cells(mask, cells)
    if not obj.any():
        return 0.0
    hit = np.zeros((cells + 2, cells + 2), bool)
    hit[1 + np.clip((uv[inside, 1] * cells / h).astype(int), 0, cells - 1),
        1 + np.clip((uv[inside, 0] * cells / w).astype(int), 0, cells - 1)] = True
    # Grown by one cell: a 3 x 3 maximum as nine shifted views of the padded grid.
    near = np.zeros((cells, cells), bool)
    for dv in range(3):
        for du in range(3):
            near |= hit[dv:dv + cells, du:du + cells]
    return float(np.mean(~near[obj]))


def silhouette_missed(points: np.ndarray, observation: Observation,
                      cells: int = SILHOUETTE_CELLS) -> float:
    """Share of an observation's object cells (its image cut into ``cells`` x ``cells``; a
    cell is on the object where half its pixels are on the mask) that no point (N, 3) in
    front of the camera projects into or next to (one cell around): where the belief lacks
    the object the image shows. 0 when the mask has no cell."""
    uv, z = project(points, observation.camera_to_world, observation.intrinsics)
    return _missed_cells(uv, in_image(uv, z, observation.intrinsics), observation.mask, cells)


def evidence_after(own: list[float], targets: list[int], points: np.ndarray,
                   observations: Sequence[Observation]) -> Evidence:
    """The evidence after the last of k views: own estimates and |X| after each view so far,
    the belief's points now and the observations taken (their poses and masks)."""
    k = len(own)
    change = own[-1] - own[-2] if k > 1 else 0.0
    moved = targets[-1] / max(targets[-2], 1) - 1.0 if k > 1 else 0.0
    directions = view_directions(np.stack([o.camera_to_world for o in observations]))
    judged, held, missed = _mask_votes(points, observations, 1, SILHOUETTE_CELLS)
    outside = float(np.mean(judged > held)) if len(points) else 0.0
    return Evidence(float(own[-1]), k, float(change), float(np.clip(moved, -1.0, 1.0)),
                    outside, sphere_coverage(directions, 45.0), sphere_coverage(directions, 90.0),
                    direction_spread(directions), float(np.mean(missed)))


EVIDENCE_FIELDS = tuple(f.name for f in fields(Evidence))
FEATURES = EVIDENCE_FIELDS
"""The evidence fields the shipped kind of fit (:func:`fit_planner`) reads."""


def features_of(evidence: Sequence[Evidence], names: Sequence[str]) -> np.ndarray:
    """(n, len(names)) the fields ``names`` of each step's evidence, as floats."""
    return np.array([[float(getattr(e, name)) for name in names] for e in evidence],
                    float).reshape(len(evidence), len(names))


def _level_index(alpha: float) -> int:
    """Index into :data:`LEVELS` of the first level at or above ``alpha`` (len: none)."""
    return int(np.searchsorted(np.asarray(LEVELS), alpha - 1e-9))


@dataclass(frozen=True)
class PlannerCalibration:
    """The fitted estimate and the margins of one planner (see the module docstring)."""

    estimator: Regressor
    """ŷ: the estimated true coverage (clipped to [0, 1]) from the evidence."""
    scale: Regressor
    """σ: the scale of ŷ's error from the evidence (at least :data:`SIGMA_FLOOR`)."""
    quantiles: tuple[float, ...]
    """q_α for each of :data:`LEVELS` (inf: no margin stops safely often enough)."""
    delta: float
    """The calibrated stop ends below its target in at most this share of episodes."""
    episodes: int
    """Calibration episodes (those the margins were fitted on)."""

    def __post_init__(self) -> None:
        for model in (self.estimator, self.scale):
            unknown = [f for f in model.features if f not in EVIDENCE_FIELDS]
            if unknown:
                raise ValueError(f"evidence features {unknown} are not fields of Evidence "
                                 f"({', '.join(EVIDENCE_FIELDS)})")

    def scores(self, evidence: Sequence[Evidence]) -> tuple[np.ndarray, np.ndarray]:
        """(ŷ (n,), σ (n,)) for each step of ``evidence``."""
        est = np.clip(self.estimator.predict(features_of(evidence, self.estimator.features)),
                      0.0, 1.0)
        sig = np.maximum(self.scale.predict(features_of(evidence, self.scale.features)),
                         SIGMA_FLOOR)
        return est, sig

    def estimate(self, evidence: Evidence) -> float:
        """ŷ: the estimated true coverage, in [0, 1]."""
        return float(self.scores([evidence])[0][0])

    def sigma(self, evidence: Evidence) -> float:
        """σ: the scale of the estimate's error after this step."""
        return float(self.scores([evidence])[1][0])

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
        return self.assess(evidence, alpha)[1]

    def stops(self, evidence: Evidence, alpha: float) -> bool:
        """Whether the calibrated stop for target ``alpha`` ends the episode now."""
        return self.assess(evidence, alpha)[2]

    def assess(self, evidence: Evidence, alpha: float) -> tuple[float, float, bool]:
        """(estimate, lower bound for target ``alpha``, whether the calibrated stop fires)."""
        est, sig = self.scores([evidence])
        q = self.quantile(alpha)
        bound = float(np.clip(est[0] - q * sig[0], 0.0, 1.0)) if math.isfinite(q) else 0.0
        return float(est[0]), bound, bound >= self.level(alpha) - 1e-12


@dataclass(frozen=True)
class Trajectory:
    """One calibration episode: the evidence and the true coverage after each view."""

    evidence: list[Evidence]
    true: list[float]
    group: str = ""
    """What the episode belongs to (its object): fit and calibration halves split by it."""


def fit_planner(trajectories: Sequence[Trajectory], delta: float = 0.1, seed: int = 0,
                features: Sequence[str] = FEATURES) -> PlannerCalibration:
    """Fit ŷ and σ on half of the objects, and the margins on the other half (split
    conformal: the margins see only episodes the estimate was not fitted on).

    ŷ: gradient-boosted trees of the true coverage on the evidence ``features``; σ: the same
    kind of trees of ŷ's absolute error on the fit half (:func:`~activehof.model.regressors.
    fit_trees`)."""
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
    x = features_of([e for t in fit for e in t.evidence], features)
    y = np.array([v for t in fit for v in t.true])
    estimator = fit_trees(x, y, features)
    residual = np.abs(np.clip(estimator.predict(x), 0.0, 1.0) - y)
    partial = PlannerCalibration(estimator, fit_trees(x, residual, features), (), delta,
                                 len(cal))
    scored = [(*partial.scores(t.evidence), np.asarray(t.true, float)) for t in cal]
    quantiles = tuple(_margin(scored, level, delta) for level in LEVELS)
    return replace(partial, quantiles=quantiles)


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
    return _fires_below(*calibration.scores(trajectory.evidence), trajectory.true, level, q)


def margin(calibration: PlannerCalibration, episodes: Sequence[Trajectory], level: float,
           delta: float) -> float:
    """q_level: the smallest margin whose stop ends below ``level`` in few enough episodes,
    (failures + 1) / (n + 1) <= delta (inf: none does)."""
    return _margin([(*calibration.scores(t.evidence), np.asarray(t.true, float))
                    for t in episodes], level, delta)


def _margin(scored: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], level: float,
            delta: float) -> float:
    """:func:`margin` on each episode's precomputed (ŷ, σ, true coverage) per view."""
    allowed = math.floor(delta * (len(scored) + 1) - 1 + 1e-9)
    if allowed < 0:
        return math.inf
    # The stop changes only where some step's (ŷ - level) / σ crosses q: try those values.
    candidates = np.array(sorted({float(v) for est, sig, _ in scored
                                  for v in (est - level) / sig} | {0.0}))
    candidates = candidates[candidates >= 0.0]
    failures = np.zeros(len(candidates), int)
    for est, sig, true in scored:
        # With margin q the stop fires at the first view whose score reaches q, which is the
        # first view whose running maximum of the score reaches it: a sorted search.
        running = np.maximum.accumulate((est - level) / sig)
        first = np.searchsorted(running, candidates, side="left")
        fired = first < len(running)
        failures += fired & (true[np.minimum(first, len(running) - 1)] < level - 1e-12)
    # A candidate is one step's own score, so it fires at that step (searchsorted "left").
    ok = np.flatnonzero(failures <= allowed)
    return float(candidates[ok[0]]) if len(ok) else math.inf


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
        planners = {k: {"estimator": v.estimator.to_dict(), "scale": v.scale.to_dict(),
                        "levels": list(LEVELS),
                        "quantiles": [q if math.isfinite(q) else None for q in v.quantiles],
                        "delta": v.delta, "episodes": v.episodes}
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
                quantiles = tuple(math.inf if q is None else float(q)
                                  for q in entry["quantiles"])
                if len(quantiles) != len(LEVELS):
                    raise ValueError(f"{len(quantiles)} margins for {len(LEVELS)} levels")
                planners[str(name)] = PlannerCalibration(
                    regressor_from_dict(entry["estimator"]), regressor_from_dict(entry["scale"]),
                    quantiles, float(entry["delta"]), int(entry["episodes"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise CorruptFileError(f"{path}: a planner entry is damaged ({exc!r}); refit it "
                                   "with `activehof calibrate`") from exc
        return cls(str(data.get("model", "")), planners, dict(data.get("settings") or {}))


def calibration_path(weights: str | Path) -> Path:
    """The calibration file beside a weights file: ``<stem>.calibration.json``."""
    weights = Path(weights)
    return weights.with_name(weights.stem + ".calibration.json")

