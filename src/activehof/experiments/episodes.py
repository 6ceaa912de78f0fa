"""The planning episode every experiment shares (coverage, multiview, novel-class).

One unit = one registered planner on one object from one first view, with the simulated camera
(:func:`activehof.planning.scene.plan`). Its params are plain data: the object source, the
planner, the seed, the level it runs to, the stopping rule, the episode settings
(``SweepSettings.planning()``) and the model with its sha256, so that the unit's digest changes
exactly when its result can.
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict, dataclass, field, fields

from activehof.experiments.common import Context, predictor, source_dict, source_from_dict
from activehof.experiments.runner import Unit
from activehof.planning.episode import EpisodeSettings, StopRule, first_reach
from activehof.planning.registry import planner_spec


@functools.lru_cache(maxsize=2)
def _scene(source_json: str, size: int, gt_points: int, gt_reference: int,
           depth_noise: bool = False):
    """One PlanningScene per object and process (the ground truth is the expensive part)."""
    from activehof.capture.noise import DepthNoise
    from activehof.planning.scene import PlanningScene

    mesh = source_from_dict(json.loads(source_json)).make_mesh()
    return PlanningScene.from_mesh(mesh, size=size, gt_points=gt_points,
                                   gt_reference=gt_reference, seed=0,
                                   depth_noise=DepthNoise() if depth_noise else None)


@functools.lru_cache(maxsize=2)
def _calibration(path: str):
    """One calibration per file and process (experiment stopping passes its file)."""
    from activehof.model.calibration import CoverageCalibration

    return CoverageCalibration.load(path)


@dataclass(frozen=True)
class EpisodeParams:
    """The params of one episode unit, typed; the unit holds them as plain data
    (:meth:`to_dict`), which its digest and cache file are made of."""

    source: dict
    """:func:`~activehof.experiments.common.source_dict` of the object."""
    group: str
    """"dataset" or "mesh folder"."""
    planner: str
    seed: int
    alpha: float
    """The level the episode runs to."""
    stop: StopRule
    config: dict
    """``SweepSettings.planning()``: max_views, candidates, size, ground truth, resolution."""
    model: str
    model_sha256: str | None
    device: str
    labels: dict = field(default_factory=dict)
    """Keys that only label the unit (they still enter its digest)."""

    def to_dict(self) -> dict:
        plain = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "labels"}
        return {**plain, **self.labels}

    @classmethod
    def from_dict(cls, params: dict) -> EpisodeParams:
        names = {f.name for f in fields(cls)} - {"labels"}
        return cls(**{k: params[k] for k in names},
                   labels={k: v for k, v in params.items() if k not in names})

    def settings(self) -> EpisodeSettings:
        cfg = self.config
        return EpisodeSettings(alpha=self.alpha, max_views=cfg["max_views"], stop=self.stop,
                               seed=self.seed, candidates=cfg["candidates"],
                               fixed_candidates=cfg.get("fixed_candidates", False),
                               resolution=cfg["resolution"], ig_metric=cfg["ig_metric"])


def scene_for(params: EpisodeParams):
    cfg = params.config
    return _scene(json.dumps(params.source, sort_keys=True), cfg["size"], cfg["gt_points"],
                  cfg["gt_reference"], cfg.get("depth_noise", False))


def episode_unit(params: dict) -> dict:
    """One planner on one object from one first view (:class:`EpisodeParams`): it runs to its
    level ``alpha`` under its stopping rule ``stop``."""
    from activehof.planning.base import UnreachableCoverageError
    from activehof.planning.scene import plan

    p = EpisodeParams.from_dict(params)
    scene = scene_for(p)
    net = predictor(p.model, p.device) if planner_spec(p.planner).needs_predictor else None
    if net is not None and p.config.get("calibration_file"):
        net.calibration = _calibration(p.config["calibration_file"])
    try:
        record, _ = plan(scene, p.planner, p.settings(), net)
    except UnreachableCoverageError as exc:
        return {"unreachable": True, "reason": str(exc), "views": None}
    return {"unreachable": False, "views": record.views, "stopped_by": record.stopped_by,
            "coverage_true": record.coverage_true, "coverage_pred": record.coverage_pred,
            "seconds": record.seconds, "external_fraction": scene.ground_truth.external_fraction,
            "views_left": [step.views_left for step in record.steps],
            "coverage_estimate": [step.coverage_estimate for step in record.steps],
            "coverage_bound": record.coverage_bound,
            "evidence": [None if step.evidence is None else asdict(step.evidence)
                         for step in record.steps],
            # The field's measures (issue 28; absent from units cached before it).
            "point_coverage": record.point_coverage,
            "point_coverage_seen": record.point_coverage_seen,
            "reconstruction": record.reconstruction,
            "seconds_per_view": record.seconds_per_view, "path_length": record.path_length}


def episode_params(ctx: Context, source, group: str, planner: str, seed: int, alpha: float,
                   stop: StopRule, config: dict, model: str, sha: str | None, **labels) -> dict:
    """The plain-data params of an :class:`EpisodeParams` unit (coverage, multiview and
    novel-class share it). source: an ObjectSource; labels: more keys that only label it."""
    return EpisodeParams(source_dict(source), group, planner, seed, alpha, stop, config, model,
                         sha, ctx.device, labels).to_dict()


def levels_run(planner: str, alphas: tuple[float, ...]) -> tuple[float, ...]:
    """The levels a planner's episodes run to: one per level for planners whose choices depend
    on the target (set-cover solves once per level), else the highest only, read off at each."""
    return alphas if planner_spec(planner).alpha_dependent else (max(alphas),)


def measures_level(params: dict, alpha: float) -> bool:
    """Whether the episode of ``params`` (an :class:`EpisodeParams` dict) measures ``alpha``."""
    p = EpisodeParams.from_dict(params)
    return not planner_spec(p.planner).alpha_dependent or abs(p.alpha - alpha) <= 1e-9


def views_to(unit: Unit, result: dict, alpha: float) -> int | None:
    """Views this episode needed to reach ``alpha`` true coverage (None: not reached)."""
    if result.get("unreachable") or "error" in result:
        return None
    if not measures_level(unit.params, alpha):
        return None
    return first_reach(result["coverage_true"], alpha)


def episodes(units: list[Unit], results: list[dict], alpha: float, planner: str,
             group: str | None = None) -> list[tuple[Unit, dict]]:
    """The successful episodes of ``planner`` that measure level ``alpha`` (and ``group``)."""
    out = []
    for u, r in zip(units, results, strict=True):
        p = u.params
        if p["planner"] != planner or "error" in r:
            continue
        if not measures_level(p, alpha):
            continue
        if group is not None and p["group"] != group:
            continue
        out.append((u, r))
    return out
