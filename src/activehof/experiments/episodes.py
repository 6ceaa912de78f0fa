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

from activehof.experiments.common import Context, predictor, source_dict, source_from_dict
from activehof.experiments.runner import Unit
from activehof.planning.episode import first_reach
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


def scene_for(params: dict):
    cfg = params["config"]
    return _scene(json.dumps(params["source"], sort_keys=True), cfg["size"], cfg["gt_points"],
                  cfg["gt_reference"], cfg.get("depth_noise", False))


def episode_unit(params: dict) -> dict:
    """One planner on one object from one first view; ``params["alpha"]`` is the level it runs
    to (stop on the true coverage) and ``params["stop"]`` the stopping rule."""
    from activehof.planning.base import UnreachableCoverageError
    from activehof.planning.episode import EpisodeSettings
    from activehof.planning.scene import plan

    cfg = params["config"]
    scene = scene_for(params)
    net = (predictor(params["model"], params["device"])
           if planner_spec(params["planner"]).needs_predictor else None)
    settings = EpisodeSettings(alpha=params["alpha"], max_views=cfg["max_views"],
                               stop=params["stop"], seed=params["seed"],
                               candidates=cfg["candidates"], resolution=cfg["resolution"],
                               ig_metric=cfg["ig_metric"])
    try:
        record, _ = plan(scene, params["planner"], settings, net)
    except UnreachableCoverageError as exc:
        return {"unreachable": True, "reason": str(exc), "views": None}
    return {"unreachable": False, "views": record.views, "stopped_by": record.stopped_by,
            "coverage_true": record.coverage_true, "coverage_pred": record.coverage_pred,
            "seconds": record.seconds, "external_fraction": scene.ground_truth.external_fraction,
            "views_left": [step.views_left for step in record.steps]}


def episode_params(ctx: Context, source, group: str, planner: str, seed: int, alpha: float,
                   stop: str, config: dict, model: str, sha: str | None, **extra) -> dict:
    """The params :func:`episode_unit` reads (coverage, multiview and novel-class share it).

    source: an ObjectSource; config: ``EpisodeSettings.planning()``; extra: more keys that only
    label the unit (they still enter its digest).
    """
    return {"source": source_dict(source), "group": group, "planner": planner, "seed": seed,
            "alpha": alpha, "stop": stop, "config": config, "model": model,
            "model_sha256": sha, "device": ctx.device, **extra}


def levels_run(planner: str, alphas: tuple[float, ...]) -> tuple[float, ...]:
    """The levels a planner's episodes run to: one per level for planners whose choices depend
    on the target (set-cover solves once per level), else the highest only, read off at each."""
    return alphas if planner_spec(planner).alpha_dependent else (max(alphas),)


def measures_level(params: dict, alpha: float) -> bool:
    """Whether the episode of ``params`` measures level ``alpha``."""
    return (not planner_spec(params["planner"]).alpha_dependent
            or abs(params["alpha"] - alpha) <= 1e-9)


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
