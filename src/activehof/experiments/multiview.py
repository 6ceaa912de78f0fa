"""Experiment 3 (Tables III-V): multi-view reconstruction quality and static vs dynamic planning.

* IoU for k = 1..4 views (what the network is trained with) and k = 5..11 (more than trained
  with): per test object its dataset views are fed in a fixed shuffled order (the order of
  ``activehof eval recon``, :func:`activehof.model.evaluate.view_order`), nested in k; IoU of
  32^3 voxels over the true points' bounding cube, as ``activehof eval recon`` computes it.
* Static vs dynamic Active-HOF: views until the *predicted* coverage |X_V^{1:k}| / |X| reaches
  80 / 85 / 90 / 95 % (the paper's Table V), with the true coverage at that view beside it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from activehof.configs import option
from activehof.data.sources import round_robin
from activehof.experiments.common import (
    COUNT,
    FRACTION,
    Context,
    SweepSettings,
    failures_of,
    figure_path,
    mean_std,
    model_identity,
    pyplot,
    require_data,
    save_figure,
    test_objects,
    views_stats,
    with_dataset_size,
    write_outputs,
)
from activehof.experiments.episodes import EpisodeResult, episode_params, episode_unit
from activehof.experiments.reconstructions import ReconResult, iou_by_k, recon_unit, recon_units
from activehof.experiments.runner import Unit
from activehof.experiments.tables import MISSING, PAPER, Table, fmt, fmt_pair, fmt_paper
from activehof.planning.episode import first_reach

NAME = "multiview"
MODES = {"active-hof-static": "static", "active-hof": "dynamic"}


@dataclass(frozen=True)
class MultiviewConfig(SweepSettings):
    views: tuple[int, ...] = option(tuple(range(1, 12)), "k values for the IoU tables",
                                    bounds=COUNT)
    """Numbers of input views k for the IoU tables (1..4: Table III, 5..11: Table IV)."""
    points: int | None = option(None, "predicted points (None: as many as true)", bounds=COUNT)
    """Predicted points per reconstruction (None: as many as the true points)."""
    alphas: tuple[float, ...] = option((0.8, 0.85, 0.9, 0.95), "predicted-coverage levels",
                                       bounds=FRACTION)
    """Predicted-coverage levels of Table V."""


def default_config(quick: bool) -> MultiviewConfig:
    if quick:
        return MultiviewConfig(views=tuple(range(1, 7)), points=512, max_views=5, candidates=10,
                               seeds=1, gt_points=1024, gt_reference=64)
    return MultiviewConfig()


def iou_tables(per_k: dict) -> list[Table]:
    ks = [int(k) for k in per_k]
    low = [k for k in ks if k <= 4]
    high = [k for k in ks if k >= 5]
    tables = []
    if low:
        tables.append(Table(
            "III", "Mean / std IoU for single-view (k = 1) vs multi-view HOF with k = 2, 3, 4",
            ["", *[f"k = {k}" for k in low]],
            [["ours", *[fmt_pair(per_k[str(k)]["iou"], per_k[str(k)]["iou_std"], 3, 2)
                        for k in low]],
             ["paper", *[fmt_paper(PAPER["III"].get(k), 3, 2) for k in low]]],
            [f"ours over {per_k[str(low[0])]['n']} test objects; IoU of 32^3 voxels over the "
             "true points' bounding cube (activehof eval recon)."]))
    if high:
        def row(label: str, values) -> list[str]:
            return [label, *values]

        paper = [PAPER["IV"].get(k) for k in high]
        tables.append(Table(
            "IV", "Mean and std of IoU for k-view HOF with more views than trained with",
            ["k", *[str(k) for k in high]],
            [row("Mean (ours)", [fmt(per_k[str(k)]["iou"]) for k in high]),
             row("σ (ours)", [fmt(per_k[str(k)]["iou_std"], 2) for k in high]),
             row("Mean (paper)", [fmt(p[0]) if p else MISSING for p in paper]),
             row("σ (paper)", [fmt(p[1], 2) if p else MISSING for p in paper])],
            ["objects with fewer dataset views than k are left out of that column (n per k in "
             "results.json)."]))
    return tables


def static_dynamic(units: list[Unit], results: list[dict], cfg: MultiviewConfig) -> dict:
    """{alpha: {mode: views stats + true coverage at that view}} over the planning episodes."""
    out: dict = {}
    for alpha in cfg.alphas:
        out[str(alpha)] = {}
        for planner, mode in MODES.items():
            views, true = [], []
            for u, r in zip(units, results, strict=True):
                if u.params.planner != planner or not isinstance(r, EpisodeResult):
                    continue
                k = first_reach(r.coverage_pred, alpha)
                views.append(k)
                if k is not None and r.coverage_true:
                    true.append(r.coverage_true[k - 1])
            stats = views_stats(views, cfg.max_views)
            stats["true_coverage"] = mean_std(true)[0]
            out[str(alpha)][mode] = stats
    return out


def static_dynamic_table(summary: dict, cfg: MultiviewConfig) -> Table:
    rows = []
    for alpha in cfg.alphas:
        s = summary[str(alpha)]
        paper = PAPER["V"].get(round(alpha, 2), {})
        cells = []
        for mode in ("static", "dynamic"):
            text = fmt_pair(s[mode]["mean"], s[mode]["std"], 2, 3)
            if s[mode]["unreached"]:
                text += f" ({s[mode]['unreached']}/{s[mode]['n']} capped)"
            cells.append(text)
        rows.append([f"{round(100 * alpha)}%", *cells,
                     *[fmt_paper(paper.get(m), 2, 3) for m in ("static", "dynamic")],
                     *[fmt(s[m]["true_coverage"]) for m in ("static", "dynamic")]])
    return Table("V", "Views to cover a share of the predicted object surface, static vs "
                      "dynamic reconstruction",
                 ["Coverage", "Static (ours)", "Dynamic (ours)", "Static (paper)",
                  "Dynamic (paper)", "Static: true cov.", "Dynamic: true cov."], rows,
                 [f"views until |X_V^(1:k)| / |X| first reaches the level; capped at "
                  f"{cfg.max_views}. 'true cov.': mean true surface coverage at that view."])


def findings(per_k: dict, sd: dict) -> list[str]:
    lines = []
    iou = {int(k): v["iou"] for k, v in per_k.items() if v["iou"] is not None}
    low = [iou[k] for k in sorted(iou) if k <= 4]
    if len(low) > 1:
        rises = all(b >= a for a, b in zip(low, low[1:], strict=False))
        lines.append(f"IoU for k = 1..4 {'rises' if rises else 'does not rise monotonically'} "
                     f"({', '.join(fmt(v) for v in low)}; paper: rises 0.429 -> 0.438).")
    if 4 in iou and any(k > 4 for k in iou):
        high = [iou[k] for k in sorted(iou) if k > 4]
        lines.append(f"Beyond the 4 training views IoU stays within "
                     f"{min(high) - iou[4]:+.3f}..{max(high) - iou[4]:+.3f} of k = 4 "
                     "(paper: -0.005..+0.001).")
    pairs = [(v["static"]["mean"], v["dynamic"]["mean"]) for v in sd.values()
             if v["static"]["mean"] is not None and v["dynamic"]["mean"] is not None]
    fewer = sum(d <= s for s, d in pairs)
    lines.append(f"Dynamic reconstruction needs no more views than static at {fewer} of "
                 f"{len(pairs)} levels (paper: 4 of 4).")
    return lines


def draw_figures(ctx: Context, per_k: dict, sd: dict, cfg: MultiviewConfig) -> list[str]:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    ks = [int(k) for k, v in per_k.items() if v["iou"] is not None]
    mean = np.array([per_k[str(k)]["iou"] for k in ks])
    std = np.array([per_k[str(k)]["iou_std"] for k in ks])
    ax.errorbar(ks, mean, yerr=std, marker="o", capsize=3, label="ours")
    paper = {**PAPER["III"], **PAPER["IV"]}
    ax.plot(sorted(paper), [paper[k][0] for k in sorted(paper)], "s--", label="paper")
    ax.axvline(4.5, color="0.8", lw=0.8)
    ax.set(xlabel="input views k", ylabel="IoU", title="Multi-HOF IoU vs number of views")
    ax.legend()
    save_figure(fig, figure_path(ctx, "iou_vs_k.png"))

    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    x = [100 * a for a in cfg.alphas]
    for mode, marker in (("static", "o"), ("dynamic", "s")):
        ax.plot(x, [sd[str(a)][mode]["mean"] for a in cfg.alphas], marker + "-",
                label=f"{mode} (ours)")
        ax.plot(x, [PAPER["V"].get(round(a, 2), {}).get(mode, (np.nan,))[0] for a in cfg.alphas],
                marker + "--", alpha=0.6, label=f"{mode} (paper)")
    ax.set(xlabel="predicted coverage (%)", ylabel="views", title="Static vs dynamic")
    ax.legend(fontsize=8)
    save_figure(fig, figure_path(ctx, "static_dynamic.png"))
    return ["iou_vs_k.png", "static_dynamic.png"]


def run(ctx: Context, cfg: MultiviewConfig | None = None) -> dict:
    cfg = cfg or default_config(ctx.quick)
    dataset = require_data(ctx, "experiment multiview")
    cfg = with_dataset_size(cfg, dataset)
    sha = model_identity(ctx.model)
    ids = ctx.limit(round_robin(dataset.object_ids("test"), dataset.object_class),
                    quick_default=2)
    if not ids:
        raise ValueError(f"{ctx.data} has no test objects for experiment multiview")
    r_units = recon_units(ctx, dataset, ids, cfg.views, cfg.points, ctx.model, sha)
    r_results = ctx.sweep(recon_unit, r_units, "multiview IoU")
    per_k = iou_by_k(r_results, cfg.views)

    planning = cfg.planning()
    p_units = [Unit(f"{s.object_id}__{planner}__s{seed}", episode_params(
        ctx, s, group, planner, seed, max(cfg.alphas), "own", planning, ctx.model, sha))
        for s, group in test_objects(ctx, dataset) for seed in range(ctx.n_seeds(cfg.seeds))
        for planner in MODES]
    p_results = ctx.sweep(episode_unit, p_units, "static vs dynamic")
    sd = static_dynamic(p_units, p_results, cfg)

    rows = [{"object": u.params.object_id, "k": row.k, "iou": row.iou,
             "chamfer_l1": row.chamfer_l1, "fscore": row.fscore}
            for u, r in zip(r_units, r_results, strict=True) if isinstance(r, ReconResult)
            for row in r.rows]
    rows += [{"object": u.params.source.object_id, "planner": u.params.planner,
              "seed": u.params.seed, "views": ok.views if ok else None,
              **{f"views_to_pred_{round(100 * a)}": first_reach(ok.coverage_pred if ok else None, a)
                 for a in cfg.alphas}}
             for u, r in zip(p_units, p_results, strict=True)
             for ok in [r if isinstance(r, EpisodeResult) else None]]
    tables = [*iou_tables(per_k), static_dynamic_table(sd, cfg)]
    return write_outputs(ctx, NAME, {**asdict(cfg), "seeds": ctx.n_seeds(cfg.seeds),
                                     "objects": ids},
                         rows, {"iou": per_k, "static_dynamic": sd}, tables,
                         findings(per_k, sd), draw_figures(ctx, per_k, sd, cfg),
                         failures_of(r_units + p_units, r_results + p_results))
