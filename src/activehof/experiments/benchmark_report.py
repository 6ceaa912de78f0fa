"""The benchmark's leaderboard: means with 95 % intervals, paired differences, curves, files.

Intervals are Student's t over the objects (an object's first-view episodes share its shape, so
they are not independent; :func:`activehof.experiments.coverage.object_interval`), for the means
and for the paired differences against the reference planner alike; with a single object there
is no interval (—).
"""

from __future__ import annotations

import html
import math

import numpy as np

from activehof.experiments.benchmark import (
    BenchmarkConfig,
    measure_names,
    observed_curve,
)
from activehof.experiments.benchmark_suite import Suite, SuiteObject
from activehof.experiments.common import (
    Context,
    figure_path,
    pyplot,
    save_figure,
    write_csv,
    write_outputs,
)
from activehof.experiments.coverage import object_interval
from activehof.experiments.runner import Unit, succeeded
from activehof.experiments.tables import MISSING, Table
from activehof.io import atomic_write_bytes, atomic_write_json
from activehof.planning.field_metrics import value_at
from activehof.planning.registry import planner_spec

LOWER_IS_BETTER = {"views_to_90", "chamfer_l1_mm", "s_per_view", "path_m"}
DIGITS = {"chamfer_l1_mm": 2, "s_per_view": 2, "path_m": 2, "views_to_90": 1}


def stat(objects: list[str], values: list[float]) -> dict:
    """{mean, ci95 [lo, hi] (None with < 2 objects: JSON has no NaN), n} of episode values
    and their objects."""
    if not values:
        return {"mean": None, "ci95": [None, None], "n": 0}
    v = np.asarray(values, dtype=float)
    low, high = object_interval(objects, v)
    return {"mean": float(v.mean()), "ci95": [_finite(low), _finite(high)], "n": len(v)}


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _values(rows: list[dict], planner: str, key: str) -> dict[tuple[str, str, int], float]:
    return {(r["group"], r["object"], r["seed"]): float(r[key]) for r in rows
            if r["planner"] == planner and r.get(key) is not None and not r.get("error")}


def _object(key: tuple[str, str, int]) -> str:
    """The object of an episode key (its group too: two groups may share an object id)."""
    return f"{key[0]}/{key[1]}"


def summarize(rows: list[dict], cfg: BenchmarkConfig, group: str | None = None) -> dict:
    """{planner: {measure: stat}} over the episodes (of ``group``)."""
    picked = [r for r in rows if group is None or r["group"] == group]
    out: dict = {}
    for planner in cfg.planners:
        out[planner] = {}
        for key in measure_names(cfg):
            found = _values(picked, planner, key)
            out[planner][key] = stat([_object(k) for k in found], list(found.values()))
    return out


def paired(rows: list[dict], cfg: BenchmarkConfig) -> dict:
    """{planner: {measure: stat of (planner - reference) on the episodes both measure}}."""
    out: dict = {}
    for planner in cfg.planners:
        if planner == cfg.reference:
            continue
        out[planner] = {}
        for key in measure_names(cfg):
            a, b = _values(rows, planner, key), _values(rows, cfg.reference, key)
            both = sorted(set(a) & set(b))
            out[planner][key] = stat([_object(k) for k in both], [a[k] - b[k] for k in both])
    return out


def cell(s: dict, key: str, signed: bool = False) -> str:
    """``mean [lo, hi]`` of a stat (the missing mark where it has none)."""
    if s["mean"] is None:
        return MISSING
    d = DIGITS.get(key, 3)
    sign = "+" if signed else ""
    text = f"{s['mean']:{sign}.{d}f}"
    low, high = s["ci95"]
    if low is not None and high is not None:
        text += f" [{low:{sign}.{d}f}, {high:{sign}.{d}f}]"
    return text


def _label(planner: str) -> str:
    """The registered planner's label and the name it was benchmarked by (which holds its
    settings: ``pb-nbv@sectors=2``)."""
    return f"{planner_spec(planner_spec(planner).name).label} (`{planner}`)"


def leaderboard_tables(summary: dict, pairs: dict, cfg: BenchmarkConfig, suite: Suite,
                       n_objects: int) -> list[Table]:
    names = measure_names(cfg)
    ranked = sorted(cfg.planners, key=lambda p: -(summary["all"][p]["auc"]["mean"] or -1.0))
    coverage_keys = [k for k in names if k.startswith("cov@")] + ["auc", "surface@10",
                                                                   "views_to_90"]
    cloud_keys = [k for k in names if k.startswith("dcov@")]
    depth = [p for p in ranked if planner_spec(p).reads_depth]
    cost_keys = ["chamfer_l1_mm", "fscore", "s_per_view", "path_m"]
    note = (f"mean [95 % interval, Student's t over the objects] over {n_objects} objects of "
            f"suite {suite.label} x {cfg.seeds} first view(s); {cfg.max_views} views per "
            "episode (an episode whose true coverage is complete earlier keeps its last value).")
    tables = [
        Table("B1", "Coverage: PB-NBV's point coverage at 5 mm and the project's surface "
              "coverage (ranked by the AUC)",
              ["Planner", *[names[k] for k in coverage_keys]],
              [[_label(p), *[cell(summary["all"][p][k], k) for k in coverage_keys]]
               for p in ranked],
              [note, "point coverage: share of 10,000 true-mesh samples with an observed point "
               "within 5 mm, the observed points being the true surface points the views see "
               "(the same for every planner). Surface coverage: share of the externally "
               "visible surface seen (views to 90 %: the view limit where never reached)."]),
        Table("B1-d", "PB-NBV's point coverage on the measured depth cloud (planners that "
              "read depth)", ["Planner", *[names[k] for k in cloud_keys]],
              [[_label(p), *[cell(summary["all"][p][k], k) for k in cloud_keys]]
               for p in depth],
              [note, "observed points: the object pixels of the depth images, back-projected "
               "(PB-NBV's definition); the image's pixel spacing (1-3 mm on the object at "
               "128 px) lowers it below the B1 value."]),
        Table("B2", "Reconstruction and cost", ["Planner", *[names[k] for k in cost_keys]],
              [[_label(p), *[cell(summary["all"][p][k], k) for k in cost_keys]]
               for p in ranked],
              [note, "Chamfer-L1 and F-score (threshold 1 % of the true bounding-box diagonal) "
               "of the final reconstruction against the 10,000 true samples: planners that "
               "make one (Active-HOF's prediction, PB-NBV's measured cloud). Time: planner "
               "time per view on this machine (choosing the view and taking it in)."]),
    ]
    keys = [*coverage_keys, *cloud_keys, *cost_keys]
    tables.append(Table(
        "B3", f"Paired differences against {_label(cfg.reference)} (planner - reference)",
        ["Planner", *[names[k] for k in keys]],
        [[_label(p), *[cell(pairs[p][k], k, signed=True) for k in keys]] for p in pairs],
        ["same object and first view; mean [95 % interval, t over the objects]; lower is "
         "better for views, Chamfer, time and path."]))
    groups = [g for g in summary if g != "all"]
    if len(groups) > 1:
        tables.append(Table(
            "B4", "Point coverage after 10 views by object group", ["Planner", *groups],
            [[_label(p), *[cell(summary[g][p].get("cov@10", {"mean": None}), "cov@10")
                           for g in groups]] for p in ranked], [note]))
    return tables


def suite_table(suite: Suite, objects: list[SuiteObject]) -> Table:
    return Table("B0", f"Objects of suite {suite.label}", ["Object", "Group", "Mesh", "Licence"],
                 [[o.source.object_id, o.group, o.origin, o.licence] for o in objects],
                 [suite.description])


def _curves(units: list[Unit], results: list, planner: str, views: np.ndarray
            ) -> dict[tuple[str, int], np.ndarray]:
    """(object, seed) -> the planner's point-coverage curve read at ``views``."""
    out = {}
    for u, r in succeeded(units, results):
        curve = observed_curve(planner, r)
        if u.params.planner == planner and curve:
            key = (u.params.source.object_id, u.params.seed)
            out[key] = np.array([value_at(curve, int(k)) for k in views], dtype=np.float64)
    return out


def _band(ax, views: np.ndarray, rows: np.ndarray, color: str, label: str) -> None:
    """The mean of the rows (E, V) and its 95 % band (t over the E episodes)."""
    from scipy import stats

    mean = rows.mean(0)
    ax.plot(views, mean, color=color, label=label)
    if len(rows) > 1:
        half = stats.t.ppf(0.975, len(rows) - 1) * rows.std(0, ddof=1) / np.sqrt(len(rows))
        ax.fill_between(views, mean - half, mean + half, color=color, alpha=0.12, lw=0)


def draw_curves(ctx: Context, units: list[Unit], results: list[dict], cfg: BenchmarkConfig
                ) -> str:
    """Left: mean point coverage against views, one line per planner, with its 95 % band (t
    over the episodes at each view). Right: each planner minus the reference on the same
    episodes, with the band of the paired difference (narrower: the objects' spread cancels)."""
    plt = pyplot()
    fig, (ax, dx) = plt.subplots(1, 2, figsize=(11.5, 4.2))
    views = np.arange(1, cfg.max_views + 1)
    reference = _curves(units, results, cfg.reference, views)
    for i, planner in enumerate(cfg.planners):
        curves = _curves(units, results, planner, views)
        if not curves:
            continue
        _band(ax, views, np.stack(list(curves.values())), f"C{i}", planner)
        both = sorted(set(curves) & set(reference))
        if planner != cfg.reference and both:
            _band(dx, views, np.stack([curves[k] - reference[k] for k in both]), f"C{i}",
                  planner)
    ax.set(xlabel="views", ylabel="point coverage at 5 mm", ylim=(0, 1.02),
           xlim=(1, cfg.max_views))
    dx.axhline(0, color="0.4", lw=0.8)
    dx.set(xlabel="views", ylabel=f"minus {cfg.reference} (same episodes)",
           xlim=(1, cfg.max_views))
    for a in (ax, dx):
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, figure_path(ctx, "coverage_curves.png"))
    return "coverage_curves.png"


def findings(summary: dict, cfg: BenchmarkConfig) -> list[str]:
    """The issue's acceptance, measured: who rises fastest, and Active-HOF + depth vs PB-NBV."""
    s = summary["all"]
    out = []

    def mean(p: str, k: str) -> float | None:
        return s[p][k]["mean"] if p in s and k in s[p] else None

    first = min(cfg.budgets)
    depth = [p for p in cfg.planners if planner_spec(p).reads_depth and mean(p, f"cov@{first}")
             is not None]
    for key, what in ((f"cov@{first}", "point coverage"),
                      (f"dcov@{first}", "depth-cloud coverage")):
        values = {p: v for p in depth if (v := mean(p, key)) is not None}
        if values:
            best = max(values, key=values.__getitem__)
            out.append(f"Fastest rise among the depth planners ({what} after {first} views): "
                       f"{best}; " + ", ".join(f"{p} {v:.3f}" for p, v in values.items()) + ".")
    if "pb-nbv" in s:
        for other in ("random", "uniform"):
            a, b = mean("pb-nbv", "cov@10"), mean(other, "cov@10")
            if a is not None and b is not None:
                out.append(f"pb-nbv {'beats' if a > b else 'does not beat'} {other} after 10 "
                           f"views: {a:.3f} vs {b:.3f}.")
        ta, tb = mean("active-hof-depth", "s_per_view"), mean("pb-nbv", "s_per_view")
        for key, what in (("cov@10", "point coverage"), ("dcov@10", "depth-cloud coverage")):
            a, b = mean("active-hof-depth", key), mean("pb-nbv", key)
            if a is not None and b is not None and ta is not None and tb is not None:
                out.append(f"active-hof-depth vs pb-nbv, {what} after 10 views: {a:.3f} vs "
                           f"{b:.3f} ({'>=' if a >= b else '<'}); time per view {ta:.2f} s vs "
                           f"{tb:.2f} s ({'<=' if ta <= tb else '>'}).")
    return out


def write_leaderboard(ctx: Context, cfg: BenchmarkConfig, suite: Suite,
                      objects: list[SuiteObject], units: list[Unit], results: list[dict],
                      rows: list[dict], settings: dict, failures: list[dict]) -> dict:
    """Write the leaderboard (md, html, csv, json), the curves and the experiment outputs."""
    summary = {"all": summarize(rows, cfg)}
    for group in sorted({o.group for o in objects}):
        summary[group] = summarize(rows, cfg, group)
    pairs = paired(rows, cfg)
    tables = [*leaderboard_tables(summary, pairs, cfg, suite, len(objects)),
              suite_table(suite, objects)]
    figure = draw_curves(ctx, units, results, cfg)
    lines = findings(summary, cfg)
    data = write_outputs(ctx, "benchmark", settings, rows, {**summary, "paired": pairs},
                         tables, lines, [figure], failures)
    head = (f"# Benchmark: suite {suite.label}\n\nCommand: `{ctx.command}`\n\nModel: "
            f"`{ctx.model}`. Measures: docs/benchmark.md.\n\n")
    body = "\n".join(t.to_markdown() for t in tables)
    extra = "".join(f"- {line}\n" for line in lines)
    atomic_write_bytes(ctx.out / "leaderboard.md", (
        head + body + ("\n" + extra if extra else "")
        + f"\n![coverage curves](figures/{figure})\n").encode())
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>activehof benchmark"
            "</title><style>body{font-family:sans-serif;max-width:1200px;margin:auto}"
            "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;"
            "padding:2px 6px;font-size:90%}</style></head><body>"
            f"<h1>Benchmark: suite {html.escape(suite.label)}</h1>"
            f"<p>Command: <code>{html.escape(ctx.command)}</code></p>"
            + "".join(t.to_html() for t in tables)
            + "<ul>" + "".join(f"<li>{html.escape(line)}</li>" for line in lines) + "</ul>"
            + f"<img src='figures/{figure}' alt='coverage curves'></body></html>")
    atomic_write_bytes(ctx.out / "leaderboard.html", page.encode())
    flat = [{"planner": p, "group": g, "measure": k, "mean": v["mean"], "ci95_low": v["ci95"][0],
             "ci95_high": v["ci95"][1], "n": v["n"]}
            for g, by_planner in summary.items() for p, measures in by_planner.items()
            for k, v in measures.items()]
    flat += [{"planner": p, "group": f"paired vs {cfg.reference}", "measure": k,
              "mean": v["mean"], "ci95_low": v["ci95"][0], "ci95_high": v["ci95"][1],
              "n": v["n"]} for p, measures in pairs.items() for k, v in measures.items()]
    write_csv(ctx.out / "leaderboard.csv", flat)
    atomic_write_json(ctx.out / "leaderboard.json", {
        "suite": suite.name, "version": suite.version, "command": ctx.command,
        "model": ctx.model, "settings": settings, "measures": measure_names(cfg),
        "objects": [{"id": o.source.object_id, "group": o.group, "mesh": o.origin,
                     "licence": o.licence} for o in objects],
        "summary": summary, "paired": pairs, "reference": cfg.reference, "findings": lines,
        "failures": failures})
    return data
