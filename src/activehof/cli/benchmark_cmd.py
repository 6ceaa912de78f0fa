"""``activehof benchmark --suite NAME --planners ... --out DIR``: every planner on one object
suite under the field's measures, and a leaderboard (docs/benchmark.md).

Writes leaderboard.md / .html / .csv / .json and figures/coverage_curves.png into --out, with
results.csv / results.json / tables.md and the unit cache units/ (rerun to resume).
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
from pathlib import Path

from activehof.cli.common import (
    device_name,
    int_between,
    output_folder,
    positive_int,
    positive_ints,
    print_json,
    report_failures,
)


def _names(text: str) -> tuple[str, ...]:
    from activehof.planning.registry import planner_spec

    names = tuple(x.strip() for x in text.split(",") if x.strip())
    if not names:
        raise argparse.ArgumentTypeError("give at least one planner, comma-separated")
    for name in names:
        try:
            planner_spec(name)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return names


# (flag, config field, type, help): None keeps the config's default.
OPTIONS = [
    ("--planners", "planners", _names, "planners, comma-separated (default: pb-nbv, "
     "active-hof-depth, active-hof, active-hof-hull, info-gain, oracle, random, uniform)"),
    ("--reference", "reference", str, "planner the others are paired with (pb-nbv)"),
    ("--max-views", "max_views", positive_int, "views per episode (20)"),
    ("--budgets", "budgets", positive_ints, "view counts coverage is read at (5,10,20)"),
    ("--candidates", "candidates", positive_int, "candidate views per step (default: ε-net, 60)"),
    ("--size", "size", int_between(16, 2048), "image size in pixels (128)"),
    ("--gt-points", "gt_points", positive_int, "surface points of the ground truth (8192)"),
]


def register(sub: argparse._SubParsersAction) -> None:
    from activehof.experiments.benchmark_suite import SUITES

    p = sub.add_parser("benchmark", help="every planner on an object suite, under the field's "
                       "measures, with a leaderboard", description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", default="field", choices=sorted(SUITES),
                   help="; ".join(f"{s.name}: {s.description}" for s in SUITES.values()))
    p.add_argument("--out", type=output_folder, required=True, help="output folder")
    p.add_argument("--meshes", type=Path, default=None,
                   help="a mesh folder whose objects join the suite (one per sub-folder or "
                        "file, e.g. shared/data/real-dev; its manifest.csv licences are "
                        "recorded); required by --suite folder")
    p.add_argument("--model", default="default", help="shipped model name, run folder or file")
    p.add_argument("--objects", type=positive_int, default=None,
                   help="at most N objects per group (procedural, package, mesh folder)")
    p.add_argument("--seeds", type=positive_int, default=None,
                   help="first views per object (1)")
    p.add_argument("--workers", type=positive_int, default=1, help="worker processes (1)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run units on Ray: a cluster address, or 'local' to start one")
    p.add_argument("--device", type=device_name, default="auto",
                   help="predictor device: auto, cpu or cuda")
    p.add_argument("--quick", action="store_true",
                   help="CI-size run: one object per group, 4 views, 8 candidates, 64 px")
    p.add_argument("--no-resume", action="store_true", help="recompute cached units")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    for flag, fld, kind, text in OPTIONS:
        p.add_argument(flag, dest=f"cfg_{fld}", type=kind, default=None, help=text,
                       metavar=flag[2:].upper().replace("-", "_"))
    p.set_defaults(func=run)


def command_line(args: argparse.Namespace) -> str:
    """The canonical command line (recorded in the leaderboard): every option given."""
    words = ["activehof", "benchmark", "--suite", args.suite, "--out", str(args.out)]
    for flag in ("--meshes", "--model", "--objects", "--seeds", "--workers", "--ray"):
        value = getattr(args, flag[2:])
        if value is not None and not (flag == "--model" and value == "default") and not (
                flag == "--workers" and value == 1):
            words += [flag, str(value)]
    words += [flag for flag in ("--quick", "--no-resume") if getattr(args, flag[2:].replace(
        "-", "_"))]
    for flag, fld, _, _ in OPTIONS:
        value = getattr(args, f"cfg_{fld}")
        if value is not None:
            words += [flag, ",".join(map(str, value)) if isinstance(value, tuple) else
                      str(value)]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    from activehof.outdir import claimed_output

    with claimed_output(args.out, "benchmark", ("figures/*.png",)):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from activehof.experiments.benchmark import default_config
    from activehof.experiments.benchmark import run as run_benchmark
    from activehof.experiments.common import Context

    if args.meshes is not None and not args.meshes.is_dir():
        raise ValueError(f"--meshes {args.meshes}: no such folder; give a folder of meshes "
                         "(one object per sub-folder or file)")
    ctx = Context(out=args.out, model=args.model, meshes=args.meshes, quick=args.quick,
                  objects=args.objects, seeds=args.seeds, workers=args.workers, ray=args.ray,
                  device=args.device, resume=not args.no_resume,
                  progress=not (args.no_progress or args.json), command=command_line(args))
    overrides = {k[4:]: v for k, v in vars(args).items() if k.startswith("cfg_") and v is not None}
    cfg = dataclasses.replace(default_config(args.quick), suite=args.suite, **overrides)
    data = run_benchmark(ctx, cfg)
    if args.json:
        print_json({"out": str(args.out), "leaderboard": str(args.out / "leaderboard.md"),
                    "findings": data["findings"], "failures": data["failures"]})
    else:
        print((args.out / "leaderboard.md").read_text(), end="")
        print(f"leaderboard in {args.out} (leaderboard.md/.html/.csv/.json, figures/)")
    return report_failures(data["failures"])
