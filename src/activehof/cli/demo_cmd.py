"""``activehof demo``: Active-HOF against two baselines on a built-in shoe, in about a minute.

Generates procedural shoe ``--seed`` (a sneaker) and runs Active-HOF, the oracle (greedy on
the true surface) and the information-gain baseline until each reaches ``--coverage`` by its own
rule (info-gain, which has no estimate, by the true coverage) or 20 views. Prints a table
(views, true coverage, time) and writes each planner's images and poses, the coverage plot and
Active-HOF's reconstruction under ``--out``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

DEMO_PLANNERS = ("active-hof", "oracle", "info-gain")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="Active-HOF vs oracle vs info-gain on a built-in shoe",
        description="Plan views of a built-in procedural shoe with Active-HOF and two "
                    "baselines; print views / true coverage / time and write images, a "
                    "coverage plot and the reconstruction.")
    p.add_argument("--out", type=Path, default=Path("activehof-demo"), help="output folder")
    p.add_argument("--model", default="default", help="shipped model name or weights path")
    p.add_argument("--coverage", type=float, default=0.8, help="target coverage alpha")
    p.add_argument("--seed", type=int, default=0, help="shoe and first-view seed")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from activehof.cli.plan_cmd import load_planner_predictor, plot_coverage, write_episode
    from activehof.objects.procedural import generate
    from activehof.planning.base import check_alpha
    from activehof.planning.scene import PlanningScene, plan

    check_alpha(args.coverage)
    predictor = load_planner_predictor("active-hof", args.model)
    mesh = generate("shoe", args.seed, type="sneaker")
    scene = PlanningScene.from_mesh(mesh, seed=args.seed)
    records, rows = {}, []
    for name in DEMO_PLANNERS:
        t0 = time.perf_counter()
        record, planner = plan(scene, name, args.coverage, seed=args.seed,
                               predictor=predictor, progress=True)
        wall = time.perf_counter() - t0
        write_episode(record, planner, args.out / name, seed=args.seed)
        records[name] = record
        rows.append({"planner": name, "views": record.views,
                     "coverage_true": record.coverage_true[-1],
                     "coverage_pred": record.coverage_pred and record.coverage_pred[-1],
                     "stopped_by": record.stopped_by, "seconds": wall})
    plot_coverage(records, args.coverage, args.out / "coverage.png")
    if args.json:
        from activehof.cli.common import print_json

        print_json({"alpha": args.coverage, "out": str(args.out), "planners": rows})
        return 0
    print(f"shoe seed {args.seed}, target coverage {args.coverage:.0%}, max 20 views")
    print(f"{'planner':<12} {'views':>5} {'true cov.':>9} {'stopped by':>10} {'time (s)':>8}")
    for row in rows:
        print(f"{row['planner']:<12} {row['views']:>5} {row['coverage_true']:>9.3f} "
              f"{row['stopped_by']:>10} {row['seconds']:>8.1f}")
    print(f"images, coverage.png and active-hof/reconstruction.ply in {args.out}")
    return 0
