"""Experiment 2 (Table II, Fig. 4): views to cover 70 / 80 / 90 % of the true surface.

Every planner runs on every test object (held-out dataset objects and, with ``--meshes``, the
real development meshes) from several first views (seeds), with the simulated camera, until
the *true* coverage reaches the highest level or the 20-view limit; the views to each level are
read off the true-coverage curve (the planners' choices do not depend on the level, except
set-cover's, which is solved once per level). Episodes that do not reach a level count as 20
views (the paper's hard limit) and are counted as unreached.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from activehof.configs import option
from activehof.experiments.common import (
    FRACTION,
    Context,
    SweepSettings,
    error_of,
    failures_of,
    figure_path,
    model_identity,
    pyplot,
    require_data,
    result_fields,
    save_figure,
    test_objects,
    views_stats,
    with_dataset_size,
    write_outputs,
)
from activehof.experiments.episodes import (
    EpisodeParams,
    EpisodeResult,
    episode_params,
    episode_unit,
    episodes,
    levels_run,
    views_to,
)
from activehof.experiments.runner import Unit, succeeded
from activehof.experiments.tables import PAPER, Table, fmt_pair
from activehof.planning.registry import REGISTRY, planner_spec

NAME = "coverage"
PLANNERS = ("oracle", "info-gain", "active-hof", "active-hof-hull", "active-hof-depth",
            "active-hof-cover", "active-hof-hull-cover", "active-hof-depth-cover", "set-cover",
            "random")
PAIRS = (("active-hof-hull", "active-hof"),
         *((spec.cover_variant, spec.name) for spec in REGISTRY.values() if spec.cover_variant),
         ("set-cover", "oracle"))
"""Planners compared episode by episode (same object, first view and seed): the silhouette-carved
belief with Algorithm 1's, each cover planner with its greedy counterpart (the registry's
``cover_variant``), and the exact optimum on the true surface with the greedy oracle."""


def planner_label(planner: str) -> str:
    """The planner's column label (from the registry)."""
    return planner_spec(planner).label


@dataclass(frozen=True)
class CoverageConfig(SweepSettings):
    planners: tuple[str, ...] = option(PLANNERS, "planners, comma-separated")
    alphas: tuple[float, ...] = option((0.7, 0.8, 0.9), "true-coverage levels",
                                       bounds=FRACTION)
    ig_metric: str = "rear-side-entropy"
    depth_noise: bool = option(False, "RealSense-like depth noise instead of exact depth")
    """RealSense-like depth noise on the camera (what info-gain and Active-HOF with depth
    read); False = exact depth."""
    fixed_candidates: bool = option(
        False, "one candidate set per episode for every planner (with --candidates: the same "
        "set for all, so greedy and cover planners differ only in their choice)")
    """One candidate set per episode for every planner (with ``candidates``, the same set for
    all of them: greedy and cover planners then differ only in their choice rule)."""

    def __post_init__(self) -> None:
        for planner in self.planners:
            planner_spec(planner)  # a clear error names the registered planners
        if not self.alphas or not all(0 < a <= 1 for a in self.alphas):
            raise ValueError(f"coverage levels must be fractions in (0, 1], got {self.alphas}")


def default_config(quick: bool) -> CoverageConfig:
    if quick:
        return CoverageConfig(max_views=6, candidates=10, seeds=1, gt_points=1024,
                              gt_reference=64)
    return CoverageConfig()


def make_units(ctx: Context, cfg: CoverageConfig, sources: list[tuple], sha: str | None
               ) -> list[Unit[EpisodeParams]]:
    """Units object x seed x planner (x level for set-cover); sources: (ObjectSource, group)."""
    # Only what changes an episode's result goes into its digest (not the other planners or
    # the seed count), so adding a planner or a seed reuses every cached episode.
    config = replace(cfg.planning(cfg.ig_metric), depth_noise=cfg.depth_noise,
                     fixed_candidates=cfg.fixed_candidates)
    units = []
    for s, group in sources:
        for seed in range(ctx.n_seeds(cfg.seeds)):
            for planner in cfg.planners:
                spec = planner_spec(planner)
                for alpha in levels_run(planner, cfg.alphas):
                    tag = f"__a{round(100 * alpha)}" if spec.alpha_dependent else ""
                    model_sha = sha if spec.needs_predictor else None
                    units.append(Unit(f"{s.object_id}__{planner}__s{seed}{tag}", episode_params(
                        ctx, s, group, planner, seed, alpha, "true", config, ctx.model,
                        model_sha)))
    return units


def summarize(units, results, cfg: CoverageConfig, group: str | None = None) -> dict:
    """{alpha: {planner: {mean, std, n, unreached, infeasible}}}."""
    out: dict = {}
    for alpha in cfg.alphas:
        out[str(alpha)] = {}
        for planner in cfg.planners:
            eps = episodes(units, results, alpha, planner, group)
            feasible = [(u, r) for u, r in eps if not r.unreachable]
            stats = views_stats([views_to(u, r, alpha) for u, r in feasible], cfg.max_views)
            stats["infeasible"] = len(eps) - len(feasible)
            out[str(alpha)][planner] = stats
    return out


def _cell(stats: dict) -> str:
    text = fmt_pair(stats["mean"], stats["std"])
    if stats["unreached"]:
        text += f" ({stats['unreached']}/{stats['n']} capped)"
    if stats.get("infeasible"):
        text += f" [{stats['infeasible']} infeasible]"
    return text


def make_table(summary: dict, cfg: CoverageConfig, label: str, table_id: str = "II") -> Table:
    header = ["Coverage"]
    for planner in cfg.planners:
        header.append(f"{planner_label(planner)} (ours)")
        if planner in PAPER["II"][0.7]:
            header.append(f"{planner_label(planner)} (paper)")
    rows = []
    for alpha in cfg.alphas:
        row = [f"{round(100 * alpha)}%"]
        paper = PAPER["II"].get(round(alpha, 2), {})
        for planner in cfg.planners:
            row.append(_cell(summary[str(alpha)][planner]))
            if planner in PAPER["II"][0.7]:
                row.append(fmt_pair(*paper[planner]) if planner in paper else "—")
        rows.append(row)
    return Table(table_id, f"Views to cover a share of the true object surface ({label})",
                 header, rows,
                 [f"mean / std over object x first-view episodes; an episode that does not reach "
                  f"the level within {cfg.max_views} views counts as {cfg.max_views} "
                  "('capped'). Set-cover: the exact minimum over one fixed candidate set; "
                  "'infeasible' = those candidates together cannot reach the level."])


def paired(units, results, cfg: CoverageConfig) -> dict:
    """{alpha: {"a vs b": {n, a, b, diff}}}: mean views of both planners over the episodes (object
    x seed) that both measure at that level and where neither is infeasible; unreached levels
    count as the cap, as in Table II."""
    out: dict = {}
    for alpha in cfg.alphas:
        out[str(alpha)] = {}
        for a, b in PAIRS:
            if a not in cfg.planners or b not in cfg.planners:
                continue
            views: list[dict[tuple[str, int], int]] = [{}, {}]
            for side, planner in enumerate((a, b)):
                for u, r in episodes(units, results, alpha, planner):
                    if not r.unreachable:
                        v = views_to(u, r, alpha)
                        key = (u.params.source.object_id, u.params.seed)
                        views[side][key] = cfg.max_views if v is None else v
            both = sorted(set(views[0]) & set(views[1]))
            if both:
                va = np.array([views[0][k] for k in both], float)
                vb = np.array([views[1][k] for k in both], float)
                low, high = object_interval([k[0] for k in both], va - vb)
                out[str(alpha)][f"{a} vs {b}"] = {
                    "n": len(both), "a": float(va.mean()), "b": float(vb.mean()),
                    "diff": float((va - vb).mean()), "ci95": [low, high],
                    "fewer": int((va < vb).sum()), "more": int((va > vb).sum())}
    return out


def object_interval(objects: list[str], diffs: np.ndarray) -> tuple[float, float]:
    """95 % confidence interval of the mean paired difference, with the objects as the sample.

    An object's first-view episodes share its shape, so they are not independent: the interval
    is Student's t over the per-object mean differences (each object weighted by its episodes,
    so its centre is the episodes' mean). NaN with fewer than 2 objects."""
    from scipy import stats

    names, index = np.unique(np.asarray(objects), return_inverse=True)
    if len(names) < 2:
        return float("nan"), float("nan")
    counts = np.bincount(index)
    means = np.bincount(index, weights=diffs) / counts
    centre = float(np.average(means, weights=counts))
    # Spread of the weighted mean: the weighted residuals' variance, n / (n - 1) corrected.
    w = counts / counts.sum()
    se = float(np.sqrt(len(names) / (len(names) - 1) * np.sum(w ** 2 * (means - centre) ** 2)))
    half = float(stats.t.ppf(0.975, len(names) - 1)) * se
    return centre - half, centre + half


def paired_table(pairs: dict, cfg: CoverageConfig) -> Table:
    header = ["Coverage", "Pair", "Episodes", "Views (first)", "Views (second)",
              "Difference", "95 % CI", "Fewer / more"]
    rows = [[f"{round(100 * float(alpha))}%",
             f"{planner_label(k.split(' vs ')[0])} vs {planner_label(k.split(' vs ')[1])}",
             str(v["n"]), f"{v['a']:.2f}", f"{v['b']:.2f}", f"{v['diff']:+.2f}",
             "—" if np.isnan(v["ci95"][0]) else f"{v['ci95'][0]:+.2f} to {v['ci95'][1]:+.2f}",
             f"{v['fewer']} / {v['more']}"]
            for alpha, by_pair in pairs.items() for k, v in by_pair.items()]
    return Table("II-c", "Paired views to coverage: each planner against its counterpart on the "
                 "same episodes", header, rows,
                 ["episodes both planners measure at the level, infeasible ones left out; "
                  f"unreached = {cfg.max_views} views; 95 % CI: of the mean difference, "
                  "Student's t over the objects (an object's episodes are not independent); "
                  "fewer / more: episodes where the first needs fewer / more views than the "
                  "second."])


def step_times(units, results, cfg: CoverageConfig) -> Table:
    """Median planner time per view (choosing it and taking it in, solve included)."""
    rows = []
    done = [(u, r) for u, r in succeeded(units, results) if isinstance(r, EpisodeResult)]
    for planner in cfg.planners:
        per_view = [1e3 * r.seconds / r.views for u, r in done
                    if u.params.planner == planner and r.views and r.seconds is not None]
        left = [v for u, r in done if u.params.planner == planner for v in r.views_left
                if v is not None]
        rows.append([planner_label(planner),
                     f"{np.median(per_view):.0f}" if per_view else "—",
                     f"{np.mean(left):.2f}" if left else "—"])
    return Table("II-d", "Planner time per view and the cover planners' own estimate of the "
                 "views left", ["Planner", "ms per view (median)", "views left (mean, own)"],
                 rows, ["time on this machine, 2 workers with one torch thread each; views "
                        "left: the size of the cover a cover planner was executing at each "
                        "choice."])


def findings(summary: dict, cfg: CoverageConfig) -> list[str]:
    lines = []

    def compare(a: str, b: str, paper_count: int | None) -> None:
        if a not in cfg.planners or b not in cfg.planners:
            return
        levels = [s for s in summary.values() if s[a]["mean"] is not None
                  and s[b]["mean"] is not None]
        wins = sum(s[a]["mean"] <= s[b]["mean"] for s in levels)
        paper = f" (paper: {paper_count} of 3)" if paper_count is not None else ""
        lines.append(f"{planner_label(a)} needs no more views than {planner_label(b)} at {wins} of "
                     f"{len(levels)} levels{paper}.")

    def ratio(a: str, b: str, levels: list[str]) -> None:
        """Mean views of ``a`` over those of ``b`` at each level (the issue's acceptance)."""
        if a not in cfg.planners or b not in cfg.planners:
            return
        means = [(summary[k][a]["mean"], summary[k][b]["mean"]) for k in levels]
        if any(x is None or y is None or y == 0 for x, y in means):
            return
        text = " / ".join(f"{x / y:.2f}" for x, y in means)
        at = " / ".join(f"{round(100 * float(k))}%" for k in levels)
        lines.append(f"{planner_label(a)} needs {text}x the views of {planner_label(b)} at {at}.")

    compare("active-hof", "info-gain", 3)
    compare("oracle", "active-hof", 3)
    compare("set-cover", "oracle", None)
    compare("active-hof", "random", None)
    compare("active-hof-hull", "info-gain", None)
    compare("active-hof-hull", "active-hof", None)
    compare("active-hof-depth", "active-hof", None)
    levels = list(summary)
    for planner in ("active-hof", "active-hof-hull", "active-hof-depth"):
        ratio(planner, "oracle", levels)
        ratio("info-gain", planner, levels[-1:])
    return lines


def draw_figures(ctx: Context, units, results, cfg: CoverageConfig) -> list[str]:
    """Fig. 4: histograms of views per planner at each level; mean true-coverage curves."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(cfg.alphas), figsize=(4.2 * len(cfg.alphas), 3.4),
                             squeeze=False)
    bins = np.arange(1, cfg.max_views + 2) - 0.5
    for ax, alpha in zip(axes[0], cfg.alphas, strict=True):
        data, labels = [], []
        for planner in cfg.planners:
            v = [views_to(u, r, alpha) for u, r in episodes(units, results, alpha, planner)
                 if not r.unreachable]
            data.append([cfg.max_views if x is None else x for x in v])
            labels.append(planner_label(planner))
        ax.hist(data, bins=bins, label=labels)
        ax.set(title=f"{round(100 * alpha)}% true coverage", xlabel="views", ylabel="episodes")
    axes[0][0].legend(fontsize=7)
    save_figure(fig, figure_path(ctx, "coverage_hist.png"))

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for planner in cfg.planners:
        curves = [list(r.coverage_true) for u, r in episodes(units, results, max(cfg.alphas),
                                                             planner)
                  if not r.unreachable and r.coverage_true]
        if not curves:
            continue
        # Episodes stop when they reach the level: carry their last value to the cap.
        padded = np.array([c + [c[-1]] * (cfg.max_views - len(c)) for c in curves])
        ax.plot(np.arange(1, cfg.max_views + 1), padded.mean(0), label=planner_label(planner))
    for alpha in cfg.alphas:
        ax.axhline(alpha, color="0.8", lw=0.8)
    ax.set(xlabel="views", ylabel="mean true coverage", ylim=(0, 1.02))
    ax.legend(fontsize=7)
    save_figure(fig, figure_path(ctx, "coverage_curves.png"))
    return ["coverage_hist.png", "coverage_curves.png"]


def run(ctx: Context, cfg: CoverageConfig | None = None) -> dict:
    cfg = cfg or default_config(ctx.quick)
    dataset = require_data(ctx, "experiment coverage")
    cfg = with_dataset_size(cfg, dataset)
    sources = test_objects(ctx, dataset)
    if not sources:
        raise ValueError(f"{ctx.data} has no test objects for experiment coverage")
    needs_model = any(planner_spec(p).needs_predictor for p in cfg.planners)
    sha = model_identity(ctx.model) if needs_model else None
    units = make_units(ctx, cfg, sources, sha)
    results = ctx.sweep(episode_unit, units, "coverage")
    rows = []
    for u, r in zip(units, results, strict=True):
        p = u.params
        row = {"object": p.source.object_id, "class": p.source.class_name,
               "group": p.group, "planner": p.planner, "seed": p.seed, "run_alpha": p.alpha,
               **result_fields(r, ("views", "stopped_by", "unreachable")),
               "error": error_of(r)}
        for alpha in cfg.alphas:
            row[f"views_to_{round(100 * alpha)}"] = views_to(u, r, alpha)
        rows.append(row)
    summary = {"all": summarize(units, results, cfg)}
    tables = [make_table(summary["all"], cfg, "all test objects")]
    groups = sorted({u.params.group for u in units})
    if len(groups) > 1:
        for i, g in enumerate(groups):
            summary[g] = summarize(units, results, cfg, g)
            tables.append(make_table(summary[g], cfg, f"{g} objects only", f"II-{'ab'[i]}"))
    summary["paired"] = paired(units, results, cfg)
    if any(summary["paired"].values()):
        tables.append(paired_table(summary["paired"], cfg))
    tables.append(step_times(units, results, cfg))
    figures = draw_figures(ctx, units, results, cfg)
    return write_outputs(ctx, NAME, {**asdict(cfg), "seeds": ctx.n_seeds(cfg.seeds),
                                     "objects": [s.object_id for s, _ in sources]},
                         rows, summary, tables, findings(summary["all"], cfg), figures,
                         failures_of(units, results))
