"""``activehof demo``: Active-HOF against two baselines on a built-in shoe, in about a minute.

Generates procedural shoe ``--seed`` (a sneaker) and runs Active-HOF (Algorithm 1), Active-HOF
hull (the prediction carved by the masks), Active-HOF with depth (the prediction corrected by
the measured depth), the oracle (greedy on the true surface) and the information-gain baseline
until the true coverage reaches ``--coverage`` or 20 views: views to alpha of the true surface,
the paper's Table II measure. The table also gives the view at which each planner's own
stopping rule (its predicted coverage >= alpha) fired, so over- or under-confidence shows, and
where the calibrated stop (the default of ``plan`` and ``replay``: the lower bound on the true
coverage reaches alpha) fired, with the true coverage there.
Writes each planner's images and poses, the coverage plot and Active-HOF's reconstruction under
``--out``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from activehof.cli.common import (
    coverage_fraction,
    fmt_coverage,
    last_coverage,
    non_negative_int,
    output_folder,
)

DEMO_PLANNERS = ("active-hof", "active-hof-hull", "active-hof-depth", "oracle", "info-gain")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="Active-HOF (Algorithm 1, hull, with depth) vs oracle vs info-gain on a shoe",
        description="Plan views of a built-in procedural shoe with Active-HOF, Active-HOF "
                    "hull, Active-HOF with depth and two baselines; print views / true "
                    "coverage / time and write images, a coverage plot and the reconstruction.")
    p.add_argument("--out", type=output_folder, default=Path("activehof-demo"),
                   help="output folder")
    p.add_argument("--model", default="default", help="shipped model name or weights path")
    p.add_argument("--coverage", type=coverage_fraction, default=0.8, help="target coverage alpha")
    p.add_argument("--seed", type=non_negative_int, default=0, help="shoe and first-view seed")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from activehof.cli.episode_args import planner_from_args, settings_from_args
    from activehof.cli.plan_cmd import load_planner_predictor, plot_coverage, write_episode
    from activehof.objects.procedural import generate
    from activehof.planning.episode import first_reach
    from activehof.planning.scene import PlanningScene, plan
    from activehof.viz.episode_page import PageEpisode, write_episode_page

    predictor = load_planner_predictor("active-hof", args.model)
    mesh = generate("shoe", args.seed, type="sneaker")
    scene = PlanningScene.from_mesh(mesh, seed=args.seed)
    records = {}
    rows: list[dict[str, Any]] = []  # one JSON object per planner
    for name in DEMO_PLANNERS:
        # Views to the true coverage (the paper's measure); each planner's default options.
        settings = settings_from_args(args, name, predictor, stop="true", progress=True,
                                      snapshots=True)
        spec = planner_from_args(args, name)
        t0 = time.perf_counter()
        record, planner = plan(scene, spec, settings, predictor)
        wall = time.perf_counter() - t0
        write_episode(record, planner, args.out / name, seed=args.seed)
        records[name] = record
        calibrated = next((k for k, step in enumerate(record.steps, 1)
                           if step.calibrated_stop), None)
        rows.append({"planner": name, "views": record.views,
                     "coverage_true": last_coverage(record.coverage_true),
                     "coverage_pred": last_coverage(record.coverage_pred),
                     "own_rule_view": first_reach(record.coverage_pred, args.coverage),
                     "calibrated_view": calibrated,
                     "coverage_true_at_calibrated": None if calibrated is None
                     else record.steps[calibrated - 1].coverage_true,
                     "stopped_by": record.stopped_by, "seconds": wall})
    plot_coverage(records, args.coverage, args.out / "coverage.png")
    page_bytes = write_episode_page(
        args.out / "episode.html", [PageEpisode(n, r) for n, r in records.items()], mesh,
        scene.intrinsics, f"activehof demo: shoe seed {args.seed}, target {args.coverage:.0%}")
    if args.json:
        from activehof.cli.common import print_json

        print_json({"alpha": args.coverage, "out": str(args.out), "planners": rows,
                    "html": str(args.out / "episode.html"), "html_bytes": page_bytes})
        return 0
    print(f"shoe seed {args.seed}, target coverage {args.coverage:.0%}, max 20 views")
    print(f"{'planner':<16} {'views':>5} {'true cov.':>9} {'own rule at':>11} "
          f"{'calibrated at':>13} {'(true there)':>12} {'time (s)':>8}")
    for row in rows:
        own = "-" if row["own_rule_view"] is None else f"view {row['own_rule_view']}"
        cal = "-" if row["calibrated_view"] is None else f"view {row['calibrated_view']}"
        there = ("" if row["calibrated_view"] is None
                 else f"({fmt_coverage(row['coverage_true_at_calibrated'])})")
        views = f"{row['views']}" if row["stopped_by"] == "true" else f">{row['views']}"
        true = fmt_coverage(row["coverage_true"])  # n/a: no ground truth
        print(f"{row['planner']:<16} {views:>5} {true:>9} {own:>11} {cal:>13} {there:>12} "
              f"{row['seconds']:>8.1f}")
    print("views: to the true coverage target (> = not reached in 20); own rule at: the view "
          "where the planner's own estimate first reached it; calibrated at: where the "
          "calibrated stop fired (the learned planners; - = not within these views)")
    print(f"images, coverage.png and active-hof/reconstruction.ply in {args.out}; open "
          f"{args.out / 'episode.html'} ({page_bytes / 2**20:.1f} MB) in a browser to see the "
          "episodes in 3D")
    return 0
