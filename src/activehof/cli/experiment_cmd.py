"""``activehof experiment NAME --out DIR``: the paper's experiments, and the report.

NAME is entropy (Exp. 1), coverage (Exp. 2), multiview (Exp. 3), novel-class (Exp. 4), robot
(Exp. 5) or report. Every experiment writes results.csv, results.json, tables.md and figures/
into --out, caches one JSON per unit under --out/units and resumes from it (docs/experiments.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import os
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Any

from activehof.cli.common import (
    at_least,
    coverage_fraction,
    device_name,
    finite_float,
    finite_floats,
    non_negative_float,
    non_negative_int,
    output_folder,
    positive_float,
    positive_int,
    print_json,
    report_failures,
    view_counts,
)


def _fractions(text: str) -> tuple[float, ...]:
    values = finite_floats(text)
    if not all(0 < v <= 1 for v in values):
        raise argparse.ArgumentTypeError(f"coverage levels are fractions in (0, 1] (for 90% "
                                         f"pass 0.9), got {text!r}")
    return values


def _counts(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected whole numbers separated by commas, got "
                                         f"{text!r}") from exc
    if not all(v >= 2 for v in values):
        raise argparse.ArgumentTypeError(f"each count must be >= 2, got {text!r}")
    return values


def _stop_rule(text: str) -> str:
    if text not in ("calibrated", "own"):
        raise argparse.ArgumentTypeError(f"a robot stops on 'calibrated' or 'own', got {text!r}")
    return text


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


# Per experiment: (flag, config field, type, help); None values keep the config's default.
Option = tuple[str, str, Callable[[str], Any], str]
PLANNING: list[Option] = [
    ("--max-views", "max_views", positive_int, "hard limit of views per episode (20)"),
    ("--candidates", "candidates", positive_int, "candidate views per step (default: ε-net, 60)"),
    ("--size", "size", at_least(16), "image size in pixels (default: the dataset's)")]
OPTIONS: dict[str, list[Option]] = {
    "entropy": [("--views", "views", view_counts,
                 "numbers of consecutive views k, e.g. 5,8,11"),
                ("--step-deg", "step_deg", positive_float, "azimuth between consecutive views (5)"),
                ("--elevation-deg", "elevation_deg", finite_float, "elevation of the views (30)"),
                ("--points", "points", positive_int, "points per single-view reconstruction"),
                ("--size", "size", at_least(16), "image size in pixels (default: the dataset's)")],
    "coverage": [("--planners", "planners", _names, "planners, comma-separated"),
                 ("--alphas", "alphas", _fractions, "true-coverage levels (0.7,0.8,0.9)"),
                 *PLANNING],
    "multiview": [("--views", "views", view_counts, "k values for the IoU tables (1..11)"),
                  ("--alphas", "alphas", _fractions, "predicted-coverage levels"),
                  ("--points", "points", positive_int,
                   "predicted points (default: as many as true)"),
                  *PLANNING],
    "novel-class": [("--mug-model", "mug_model", str, "model trained on mugs only "
                                                     "(default: train one into OUT/models)"),
                    ("--shoe-model", "shoe_model", str, "model trained on shoes only"),
                    ("--train-data", "train_data", str, "dataset whose mugs and shoes train "
                     "those models (default: --data's train split)"),
                    ("--train-config", "train_config", str,
                     "trainer preset for those models (cpu-long)"),
                    ("--train-steps", "train_steps", positive_int,
                     "first-stage training steps of those models (4500)"),
                    ("--train-points", "train_points", positive_int,
                     "points per sample in the first stage's training loss"),
                    ("--finetune-config", "finetune_config", str,
                     "trainer preset of the second stage, a fine-tune (cpu-dense)"),
                    ("--finetune-steps", "finetune_steps", non_negative_int,
                     "second-stage steps (1500; 0: one stage only)"),
                    ("--views", "views", view_counts, "k values for Table VI (1..7)"),
                    ("--alphas", "alphas", _fractions, "true mug coverage levels"),
                    *PLANNING],
    "robot": [("--alpha", "alpha", coverage_fraction, "predicted coverage to reach (0.8)"),
              ("--stop", "stop", _stop_rule, "calibrated (default: the model's calibrated "
               "bound on the true coverage) or own (the paper's rule: the own estimate)"),
              ("--yaws", "yaws_deg", finite_floats, "object yaws in degrees, e.g. 0,90,180,270"),
              ("--motion-weight", "motion_weight", non_negative_float,
               "trade coverage against arm motion: utility = gain/|X| - w * cost (rad); 0 = off"),
              ("--planner", "planner", str, "a planner that sees only the images: active-hof "
                                             "(default), active-hof-depth, info-gain, ..."),
              ("--cover-alternatives", "cover_alternatives", _counts,
               "with --motion: the cover-plus-tour rows, each the shortest arm tour of this "
               "many minimum covers (4)"),
              *PLANNING],
    "stopping": [("--planners", "planners", _names, "learned planners, comma-separated"),
                 ("--alphas", "alphas", _fractions, "coverage targets (0.7,0.8,0.9)"),
                 ("--delta", "delta", positive_float,
                  "the bound may fail in at most this share of episodes (0.1)"),
                 *PLANNING],
}

SWITCHES: dict[str, list[tuple[str, str, bool, str]]] = {
    # experiment -> (flag, config field, the value it sets, help)
    "coverage": [("--depth-noise", "depth_noise", True,
                  "RealSense-like depth noise instead of exact depth"),
                 ("--fixed-candidates", "fixed_candidates", True,
                  "one candidate set per episode for every planner (with --candidates: the "
                  "same set for all, so greedy and cover planners differ only in their choice)")],
    "robot": [("--no-noise", "noise", False, "exact depth instead of RealSense-like noise"),
              ("--motion", "motion", True,
               "also compare the arm's path of greedy next-best-view, the motion-aware "
               "wrapper and the replanned cover in a short tour (Table VIII-b)")],
}


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=output_folder, required=True,
                   help="output folder of this experiment")
    p.add_argument("--data", type=Path, default=None,
                   help="dataset folder (activehof data build): its test split is evaluated. "
                        "Default: a dataset built once into the cache (--cache): 12 small "
                        "objects with --quick (seconds), else the 460-object evaluation set "
                        "of docs/results.md (about 2 minutes, 1.2 GB)")
    p.add_argument("--cache", type=output_folder, default=None,
                   help="folder of the default datasets (default: $ACTIVEHOF_CACHE or "
                        "~/.cache/activehof)")
    p.add_argument("--model", default="default", help="shipped model name, run folder or file")
    p.add_argument("--meshes", type=Path, default=None,
                   help="extra mesh folder evaluated too (e.g. shared/data/real-dev)")
    p.add_argument("--quick", action="store_true",
                   help="CI-size run: 1-2 objects, few views and candidates")
    p.add_argument("--objects", type=positive_int, default=None,
                   help="at most N objects per source")
    p.add_argument("--seeds", type=positive_int, default=None,
                   help="first views / trials per object (default: the experiment's)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes (default: 1 with --quick, else all cores)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run units on Ray: a cluster address, or 'local' to start one")
    p.add_argument("--device", type=device_name, default="auto",
                   help="predictor device: auto, cpu or cuda")
    p.add_argument("--no-resume", action="store_true", help="recompute cached units")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")


def register(sub: argparse._SubParsersAction) -> None:
    from activehof.experiments import EXPERIMENTS
    from activehof.experiments.report import TITLES

    p = sub.add_parser("experiment", help="run one of the paper's experiments, or the report",
                       description=__doc__.split("\n\n")[1])
    ex = p.add_subparsers(dest="experiment", metavar="NAME", required=True)
    for name in EXPERIMENTS:
        q = ex.add_parser(name, help=TITLES[name], description=f"{TITLES[name]}; see "
                          "docs/experiments.md.")
        _add_common(q)
        for flag, fld, kind, text in OPTIONS[name]:
            q.add_argument(flag, dest=f"cfg_{fld}", type=kind, default=None, help=text,
                           metavar=flag[2:].upper().replace("-", "_"))
        for flag, fld, value, text in SWITCHES.get(name, []):
            q.add_argument(flag, dest=f"cfg_{fld}", action="store_const", const=value,
                           default=None, help=text)
        q.set_defaults(func=run)
    r = ex.add_parser("report", help="gather every experiment into results.md / results.html")
    r.add_argument("--results", type=Path, required=True,
                   help="folder holding the experiments' --out folders")
    r.add_argument("--out", type=output_folder, default=Path("docs"), help="where to write (docs)")
    r.add_argument("--preamble", type=Path, default=None,
                   help="Markdown file written under the title (docs/results-preamble.md: how "
                        "the datasets were built, on which machine)")
    r.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    r.set_defaults(func=run_report)


COMMON_FLAGS = ("--data", "--model", "--meshes", "--objects", "--seeds", "--workers", "--ray",
                "--device")


def command_line(args: argparse.Namespace) -> str:
    """The canonical command line of a parsed experiment invocation (recorded in results.json):
    the experiment, --out and every option that was given."""
    words = ["activehof", "experiment", args.experiment, "--out", str(args.out)]
    for flag in COMMON_FLAGS:
        value = getattr(args, flag[2:].replace("-", "_"))
        if value is not None and not (flag == "--device" and value == "auto") and not (
                flag == "--model" and value == "default"):
            words += [flag, str(value)]
    words += [flag for flag in ("--quick", "--no-resume") if getattr(args, flag[2:].replace(
        "-", "_"))]
    for flag, fld, _, _ in OPTIONS[args.experiment]:
        value = getattr(args, f"cfg_{fld}")
        if value is not None:
            text = ",".join(str(v) for v in value) if isinstance(value, tuple) else str(value)
            words += [flag, text]
    words += [flag for flag, fld, _, _ in SWITCHES.get(args.experiment, [])
              if getattr(args, f"cfg_{fld}") is not None]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    from activehof.outdir import claimed_output

    # Locked, and refused where another experiment (or command) wrote the folder, before any
    # work; the units cache is kept (resume), figures of an earlier run not remade are removed.
    with claimed_output(args.out, f"experiment {args.experiment}", ("figures/*.png",)):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from activehof.experiments import EXPERIMENTS
    from activehof.experiments.common import Context

    module = importlib.import_module(EXPERIMENTS[args.experiment])
    workers = args.workers or (1 if args.quick else os.cpu_count() or 1)
    if args.data is None and getattr(module, "NEEDS_DATA", True):
        from activehof.data.default import default_dataset

        args.data = default_dataset("quick" if args.quick else "full", args.cache,
                                    workers=os.cpu_count() or 1,
                                    progress=not (args.no_progress or args.json))
    ctx = Context(out=args.out, data=args.data, model=args.model, meshes=args.meshes,
                  quick=args.quick, objects=args.objects, seeds=args.seeds, workers=workers,
                  ray=args.ray, device=args.device, resume=not args.no_resume,
                  progress=not (args.no_progress or args.json), command=command_line(args))
    overrides = {k[4:]: v for k, v in vars(args).items() if k.startswith("cfg_") and v is not None}
    cfg = dataclasses.replace(module.default_config(args.quick), **overrides)
    data = module.run(ctx, cfg)
    if args.json:
        print_json({"experiment": args.experiment, "out": str(args.out),
                    "tables": [{"id": t["id"], "rows": len(t["rows"]),
                                "columns": len(t["header"])} for t in data["tables"]],
                    "figures": data["figures"], "failures": data["failures"]})
    else:
        print((args.out / "tables.md").read_text(), end="")
        print(f"results in {args.out} (results.csv, results.json, tables.md, figures/)")
    return report_failures(data["failures"])


def run_report(args: argparse.Namespace) -> int:
    from activehof.experiments.report import build_report

    preamble = None
    if args.preamble is not None:
        if not args.preamble.is_file():
            raise ValueError(f"no preamble file at {args.preamble}; give a Markdown file, or "
                             "leave --preamble out for the default line")
        preamble = args.preamble.read_text()
    summary = build_report(args.results, args.out, preamble)
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {summary['md']} and {summary['html']} "
              f"({len(summary['experiments'])} experiments; not run: "
              f"{', '.join(summary['missing']) or 'none'})")
    return 0
