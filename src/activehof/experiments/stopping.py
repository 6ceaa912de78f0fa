"""Stopping at a coverage target: the calibrated stop against the paper's own-estimate rule.

Two sweeps of planning episodes with the simulated camera:

* **calibration** (:func:`calibrate`, ``activehof calibrate``): each planner on procedural
  *training* objects (the train split of the evaluation recipe, never its test split, real scans
  or captures), run until the true coverage reaches 0.97 or the view limit; the evidence and the
  true coverage after every view fit :mod:`activehof.model.calibration`, which is written beside
  the model's weights;
* **evaluation** (``activehof experiment stopping``): each planner on the held-out objects of
  Table II (and with ``--meshes`` a mesh folder's, e.g. real scans: Table IX-b), once per
  level α with ``stop="calibrated"`` and once with ``stop="own"``, and the oracle to the
  highest level. Table IX: per planner, level and rule, the true coverage at stop
  (mean and 10th percentile), the share of episodes that stopped at true coverage >= α, and the
  views at stop against the oracle's views to α and against the planner's own views to α (its
  episode run with ``stop="true"``: what a perfect stop would take on the same path). Fig. 9:
  the estimates (own and calibrated) against the true coverage, over every view of the
  calibrated episodes.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from activehof.configs import Bounds, option
from activehof.data.default import recipe_sources
from activehof.data.sources import ObjectSource, round_robin
from activehof.experiments.common import (
    FRACTION,
    Context,
    EpisodeConfig,
    SweepSettings,
    dataset_sources,
    error_of,
    failures_of,
    figure_path,
    last_value,
    mesh_folder_objects,
    model_identity,
    pyplot,
    result_fields,
    save_figure,
    write_outputs,
)
from activehof.experiments.episodes import (
    EpisodeParams,
    EpisodeResult,
    episode_params,
    episode_unit,
)
from activehof.experiments.runner import Unit, succeeded
from activehof.experiments.tables import Table
from activehof.model.calibration import (
    CoverageCalibration,
    Trajectory,
    calibration_path,
    fit_planner,
)
from activehof.model.predictor import resolve_weights
from activehof.planning.episode import StopRule, first_reach
from activehof.planning.registry import planner_spec

NAME = "stopping"
PLANNERS = ("active-hof", "active-hof-hull", "active-hof-depth", "active-hof-mesh")
REFERENCE = "oracle"
"""The planner whose views to each level the stops are compared with (greedy on the truth)."""
CALIBRATION_ALPHA = 0.97
"""Calibration episodes run until this true coverage (or the view limit), past every level."""


@dataclass(frozen=True)
class StoppingConfig(SweepSettings):
    planners: tuple[str, ...] = option(PLANNERS, "learned planners, comma-separated")
    alphas: tuple[float, ...] = option((0.7, 0.8, 0.9), "coverage targets", bounds=FRACTION)
    size: int | None = option(128, "image size in pixels (128: the evaluation dataset's)",
                              bounds=Bounds(16))
    """Image size (128 px: the evaluation dataset's)."""
    delta: float = option(0.1, "the bound may fail in at most this share of episodes",
                          bounds=Bounds(0.0, low_open=True))
    """Calibration: the stop may fire below its target in at most this share of episodes."""
    calibration_seeds: int = 1
    """First views per training object in the calibration episodes."""

    def __post_init__(self) -> None:
        for planner in self.planners:
            if not planner_spec(planner).needs_predictor:
                raise ValueError(f"planner {planner!r} has no learned belief to calibrate; "
                                 f"choose among {', '.join(PLANNERS)} and their variants")


def default_config(quick: bool) -> StoppingConfig:
    if quick:
        return StoppingConfig(planners=("active-hof",), max_views=6, candidates=10, seeds=1,
                              size=64, gt_points=1024, gt_reference=64, calibration_seeds=2)
    return StoppingConfig()


def objects(ctx: Context, split: str) -> list[ObjectSource]:
    """The objects of ``split``: the dataset's (``--data``), else the evaluation recipe's
    procedural objects (docs/results.md), whose meshes are made on the fly; each class in
    turn, limited by ``--objects`` (--quick: 2, as a calibration needs 2 objects)."""
    from activehof.data.store import Dataset

    if ctx.data is not None:
        sources = dataset_sources(Dataset(ctx.data), split)
    else:
        sources = [s for s in recipe_sources("quick" if ctx.quick else "full")
                   if s.split == split]
    return ctx.limit(round_robin(sources, lambda s: s.class_name), quick_default=2)


def held_out(ctx: Context) -> list[tuple[ObjectSource, str]]:
    """The evaluation's objects with their group: the held-out objects ("dataset") and, with
    ``--meshes``, the mesh folder's ("mesh folder"), each limited by ``--objects``."""
    return [(s, "dataset") for s in objects(ctx, "test")] + mesh_folder_objects(ctx)


def _units(ctx: Context, sources: list[tuple[ObjectSource, str]], seeds: int, planner: str,
           alpha: float, stop: StopRule, config: EpisodeConfig, sha: str | None, role: str
           ) -> list[Unit[EpisodeParams]]:
    """One unit per (object, group) and first view. ``role`` names it in its key and labels its
    params ("calibration", "reference": the oracle's views to each level, "<stop><level>")."""
    return [Unit(f"{s.object_id}__{planner}__s{seed}__{role}",
                 episode_params(ctx, s, group, planner, seed, alpha, stop, config,
                                ctx.model, sha, label=role))
            for s, group in sources for seed in range(seeds)]


def calibrate(ctx: Context, cfg: StoppingConfig | None = None, out: Path | None = None
              ) -> CoverageCalibration:
    """Fit the calibration of ``cfg.planners`` on training objects and save it (default:
    beside the model's weights, where :func:`~activehof.model.load_predictor` reads it)."""
    cfg = cfg or default_config(ctx.quick)
    sources = objects(ctx, "train")
    if len(sources) < 2:
        raise ValueError("calibration needs at least 2 training objects (--objects)")
    sha = model_identity(ctx.model)
    config = cfg.planning()
    units = [u for planner in cfg.planners
             for u in _units(ctx, [(s, "dataset") for s in sources], cfg.calibration_seeds,
                             planner, CALIBRATION_ALPHA,
                             "true", config, sha, "calibration")]
    results = ctx.sweep(episode_unit, units, "calibration episodes", "calibration-units")
    calibration = CoverageCalibration(sha, settings={
        **asdict(cfg), "objects": [s.object_id for s in sources],
        "alpha": CALIBRATION_ALPHA})
    for planner in cfg.planners:
        trajectories = [trajectory(u, r) for u, r in succeeded(units, results)
                        if u.params.planner == planner and r.evidence
                        and None not in r.evidence]
        calibration.planners[planner] = fit_planner(trajectories, cfg.delta)
    calibration.save(out or calibration_path(resolve_weights(ctx.model)))
    return calibration


def trajectory(unit: Unit[EpisodeParams], result: EpisodeResult) -> Trajectory:
    """An episode's evidence and true coverage per view, grouped by its object."""
    return Trajectory([e for e in result.evidence if e is not None],
                      list(result.coverage_true or ()), unit.params.source.object_id)


def calibration_for(ctx: Context, cfg: StoppingConfig) -> Path:
    """The calibration file the evaluation uses: the model's own (beside its weights) when it
    calibrates every planner of ``cfg``, else one fitted now into ``OUT/calibration.json``."""
    def calibrates_all(path: Path) -> bool:
        return path.is_file() and set(cfg.planners) <= set(CoverageCalibration.load(path).planners)

    own = calibration_path(resolve_weights(ctx.model))
    if calibrates_all(own):
        return own
    fitted = ctx.out / "calibration.json"
    if not calibrates_all(fitted):
        calibrate(ctx, cfg, fitted)
    return fitted


def run(ctx: Context, cfg: StoppingConfig | None = None) -> dict:
    cfg = cfg or default_config(ctx.quick)
    sources = held_out(ctx)
    if not sources:
        raise ValueError("experiment stopping: no test objects")
    sha = model_identity(ctx.model)
    calibration = calibration_for(ctx, cfg)
    # The calibration's digest enters every unit's, so a refit reruns the episodes.
    config = replace(cfg.planning(), calibration_file=str(calibration.resolve()),
                     calibration_sha256=hashlib.sha256(calibration.read_bytes()).hexdigest())
    seeds = ctx.n_seeds(cfg.seeds)
    units = _units(ctx, sources, seeds, REFERENCE, max(cfg.alphas), "true", cfg.planning(),
                   None, "reference")
    for planner in cfg.planners:
        # The planner's own path to the highest level with a perfect stop: its views to each
        # level are the least any stop rule can take (the choices do not depend on the rule).
        units += _units(ctx, sources, seeds, planner, max(cfg.alphas), "true", cfg.planning(),
                        sha, "true")
        for alpha in cfg.alphas:
            for stop in ("calibrated", "own"):
                units += _units(ctx, sources, seeds, planner, alpha, stop, config, sha,
                                f"{stop}{round(100 * alpha)}")
    results = ctx.sweep(episode_unit, units, "stopping")
    rows = [{"object": u.params.source.object_id, "group": u.params.group,
             "planner": u.params.planner, "seed": u.params.seed, "alpha": u.params.alpha,
             "stop": u.params.stop,
             **result_fields(r, ("views", "stopped_by")),
             "true_at_stop": last_value(r.coverage_true if isinstance(r, EpisodeResult)
                                        else None), "error": error_of(r)}
            for u, r in zip(units, results, strict=True)]
    # {"all": ..., and per group where there are two}, as experiment coverage's summary
    summary = {"all": summarize(units, results, cfg)}
    tables = [stop_table(summary["all"], cfg)]
    lines = findings(summary["all"], cfg)
    groups = sorted({u.params.group for u in units})
    if len(groups) > 1:  # IX-a: the held-out procedural objects, IX-b: the mesh folder's
        for i, group in enumerate(groups):
            summary[group] = summarize(units, results, cfg, group)
            tables.append(stop_table(summary[group], cfg, f"IX-{'ab'[i]}", f"{group} objects"))
            lines += [f"{group} objects: {line}" for line in findings(summary[group], cfg)]
    figures = [reliability_figure(ctx, units, results, cfg)]
    return write_outputs(ctx, NAME, {**asdict(cfg), "seeds": ctx.n_seeds(cfg.seeds),
                                     "objects": [s.object_id for s, _ in sources],
                                     "calibration": str(calibration)},
                         rows, summary, tables, lines, figures, failures_of(units, results))


def summarize(units: list[Unit[EpisodeParams]], results: list, cfg: StoppingConfig,
              group: str | None = None) -> dict:
    """{planner: {alpha: {stop: {n, true_mean, true_p10, reached, views, capped, oracle, ratio,
    own_path, over_path}}}} for the stops "calibrated", "own" and "true" (the planner's first
    view at true coverage >= alpha, from its ``stop="true"`` episode); over the episodes of
    ``group`` ("dataset", "mesh folder"), or all."""
    done = [(u, r) for u, r in succeeded(units, results)
            if group is None or u.params.group == group]
    # Views to each level of the episodes run with the true stop: the oracle's ("reference")
    # and each planner's ("true"), by (planner, object, first view).
    reach: dict[tuple[str, str, int], dict[float, int]] = {}
    for u, r in done:
        if u.params.label in ("reference", "true") and not r.unreachable:
            reach[(u.params.planner, u.params.source.object_id, u.params.seed)] = {
                a: first_reach(r.coverage_true, a) or cfg.max_views for a in cfg.alphas}

    def cell(alpha: float, true: np.ndarray, views: np.ndarray, capped: np.ndarray,
             oracle: np.ndarray, path: np.ndarray) -> dict:
        n = len(true)
        if not n:
            return dict.fromkeys(("true_mean", "true_p10", "reached", "views", "capped",
                                  "oracle", "ratio", "own_path", "over_path"), None) | {"n": 0}

        def mean(a: np.ndarray) -> float | None:
            return float(np.nanmean(a)) if np.isfinite(a).any() else None

        at_stop, best, least = float(views.mean()), mean(oracle), mean(path)
        return {"n": n, "true_mean": float(true.mean()),
                "true_p10": float(np.percentile(true, 10)),
                "reached": float((true >= alpha - 1e-12).mean()), "views": at_stop,
                "capped": float(capped.mean()), "oracle": best, "own_path": least,
                "ratio": at_stop / best if best else None,
                "over_path": at_stop / least if least else None}

    def lookup(table: dict, planner: str, u: Unit[EpisodeParams], alpha: float) -> float:
        return table.get((planner, u.params.source.object_id, u.params.seed),
                         {}).get(alpha, np.nan)

    out: dict = {}
    for planner in cfg.planners:
        out[planner] = {}
        for alpha in cfg.alphas:
            out[planner][str(alpha)] = {}
            for stop in ("calibrated", "own"):
                eps = [(u, r) for u, r in done
                       if u.params.planner == planner and u.params.stop == stop
                       and abs(u.params.alpha - alpha) < 1e-9 and not r.unreachable]
                out[planner][str(alpha)][stop] = cell(
                    alpha, np.array([r.coverage_true[-1] for _, r in eps]),
                    np.array([r.views for _, r in eps], float),
                    np.array([r.stopped_by == "cap" for _, r in eps]),
                    np.array([lookup(reach, REFERENCE, u, alpha) for u, _ in eps], float),
                    np.array([lookup(reach, planner, u, alpha) for u, _ in eps], float))
            paths = [(u, r) for u, r in done if u.params.planner == planner
                     and u.params.label == "true" and not r.unreachable]
            views = np.array([lookup(reach, planner, u, alpha) for u, _ in paths], float)
            out[planner][str(alpha)]["true"] = cell(
                alpha, np.array([r.coverage_true[int(k) - 1]
                                 for (_, r), k in zip(paths, views, strict=True)]),
                views, np.array([first_reach(r.coverage_true, alpha) is None for _, r in paths]),
                np.array([lookup(reach, REFERENCE, u, alpha) for u, _ in paths], float), views)
    return out


def _f(value: float | None, digits: int = 2) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def stop_table(summary: dict, cfg: StoppingConfig, table_id: str = "IX",
               objects: str | None = None) -> Table:
    """Table IX (or IX-a / IX-b: only the episodes of ``objects``)."""
    header = ["Planner", "Target", "Stop", "Episodes", "True cov. at stop (mean)",
              "10th percentile", "Stopped at >= target", "Capped", "Views at stop",
              "Oracle views", "Ratio", "Over the true stop"]
    rows = []
    for planner, by_alpha in summary.items():
        for alpha, by_stop in by_alpha.items():
            for stop, c in by_stop.items():
                rows.append([planner_spec(planner).label, f"{round(100 * float(alpha))}%", stop,
                             str(c["n"]), _f(c["true_mean"], 3), _f(c["true_p10"], 3),
                             "—" if c["reached"] is None else f"{100 * c['reached']:.0f} %",
                             "—" if c["capped"] is None else f"{100 * c['capped']:.0f} %",
                             _f(c["views"]), _f(c["oracle"]), _f(c["ratio"]),
                             _f(c["over_path"])])
    title = ("Stopping at a coverage target: the calibrated lower bound against the paper's "
             "own estimate" + (f", {objects} only" if objects else ""))
    return Table(table_id, title, header, rows,
                 [f"the calibrated stop ends an episode when the lower bound on the true "
                  "coverage reaches the target (fitted on training objects so that it fires "
                  f"below the target in at most {cfg.delta:.0%} of such episodes); 'own': "
                  "when the planner's own estimate does; 'true': at the planner's first view whose "
                  "true coverage reaches the target (a perfect stop on the same path: no rule "
                  "can stop earlier at the target). Capped: the rule never fired within "
                  f"{cfg.max_views} views. Ratio: views at stop over the oracle's views to the "
                  "target on the same object and first view; over the true stop: over the "
                  "planner's own views to the target (the stop rule's own cost; mean over "
                  "mean)."])


def reliability_figure(ctx: Context, units: list[Unit[EpisodeParams]], results: list,
                       cfg: StoppingConfig) -> str:
    """Mean true coverage per bin of the estimate (own and calibrated), per planner."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(cfg.planners), figsize=(4 * len(cfg.planners), 3.6),
                             squeeze=False)
    bins = np.linspace(0, 1, 11)
    for ax, planner in zip(axes[0], cfg.planners, strict=True):
        pairs: dict[str, list[tuple[float, float]]] = {"own": [], "calibrated": [],
                                                       "bound": []}
        for u, r in succeeded(units, results):
            if (u.params.planner != planner or u.params.stop != "calibrated"
                    or r.unreachable):
                continue
            for k, true in enumerate(r.coverage_true or ()):
                for name, values in (("own", r.coverage_pred), ("calibrated",
                                                                r.coverage_estimate),
                                     ("bound", r.coverage_bound)):
                    values = values or ()
                    if k < len(values) and values[k] is not None:
                        pairs[name].append((values[k], true))
        for name, style in (("own", "o-"), ("calibrated", "s-"), ("bound", "^--")):
            if not pairs[name]:
                continue
            est, true = np.array(pairs[name]).T
            index = np.clip(np.digitize(est, bins) - 1, 0, len(bins) - 2)
            centres = [(est[index == i].mean(), true[index == i].mean())
                       for i in range(len(bins) - 1) if np.any(index == i)]
            x, y = np.array(centres).T
            ax.plot(x, y, style, label=name, ms=4)
        ax.plot([0, 1], [0, 1], color="0.6", lw=0.8)
        ax.set_xlabel("estimated coverage")
        ax.set_ylabel("true coverage (mean per bin)")
        ax.set_title(planner)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.legend(fontsize=8)
    fig.tight_layout()
    name = "fig9_reliability.png"
    save_figure(fig, figure_path(ctx, name))
    return name


def findings(summary: dict, cfg: StoppingConfig) -> list[str]:
    lines = []
    for planner, by_alpha in summary.items():
        cal = [by_alpha[str(a)]["calibrated"] for a in cfg.alphas]
        own = [by_alpha[str(a)]["own"] for a in cfg.alphas]
        true = [by_alpha[str(a)]["true"] for a in cfg.alphas]
        if all(c["reached"] is not None for c in cal + own):
            lines.append(
                f"{planner_spec(planner).label}: stopped at true coverage >= the target in "
                + " / ".join(f"{100 * c['reached']:.0f}" for c in cal) + " % of episodes with "
                "the calibrated stop (own estimate: "
                + " / ".join(f"{100 * c['reached']:.0f}" for c in own) + " %), at "
                + " / ".join(_f(c["ratio"]) for c in cal) + "x the oracle's views "
                f"(levels {', '.join(f'{round(100 * a)}%' for a in cfg.alphas)}); "
                "a perfect stop on the same path takes "
                + " / ".join(_f(c["ratio"]) for c in true) + "x, so the calibrated stop "
                "costs " + " / ".join(_f(c["over_path"]) for c in cal) + "x the views the "
                "path needs.")
    return lines
