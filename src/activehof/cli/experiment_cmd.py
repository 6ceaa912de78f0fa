"""``activehof experiment NAME --out DIR``: the paper's experiments, and the report.

NAME is one of the registered experiments (activehof.experiments.registry: entropy, coverage,
multiview, novel-class, robot, stopping) or report. Every experiment writes results.csv,
results.json, tables.md and figures/ into --out, caches one JSON per unit under --out/units and
resumes from it (docs/experiments.md).
"""

from __future__ import annotations

import argparse
import os
import shlex
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from activehof.cli.common import (
    bounded_number,
    device_name,
    output_folder,
    positive_int,
    print_json,
    report_failures,
)
from activehof.configs import Bounds, FlatOption, flat_options, flat_values, with_flat_values

if TYPE_CHECKING:
    from activehof.experiments.registry import ExperimentSpec


# --- the options of an experiment, derived from its config's option fields ---------------------

def _optional(annotation: Any) -> Any:
    """``X`` of ``X | None`` (the annotation itself otherwise)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return annotation


def _listed(kind: type, bounds: Bounds | None) -> Callable[[str], tuple]:
    """argparse type: values separated by commas; whole numbers also as ranges ``1..11``."""
    one = bounded_number(kind, None)
    what = "whole numbers" if kind is int else "finite numbers"

    def parse(text: str) -> tuple:
        spans: list[tuple] = []  # (first, last) of each comma-separated part
        try:
            for token in text.split(","):
                low, dots, high = token.partition("..")
                spans.append((one(low), one(high)) if kind is int and dots else (one(token),))
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected {what} separated by commas, got "
                                             f"{text!r}") from None
        values: list = []
        for span in spans:
            if len(span) == 2 and span[1] < span[0]:
                raise argparse.ArgumentTypeError(
                    f"the range {span[0]}..{span[1]} is empty; write the smaller number first "
                    f"({span[1]}..{span[0]})")
            values += range(span[0], span[1] + 1) if len(span) == 2 else span
        bad = [v for v in values if bounds is not None and not bounds.allows(v)]
        if bounds is not None and bad:
            raise argparse.ArgumentTypeError(f"each value {bounds.describe()}, got {bad[0]:g} "
                                             f"in {text!r}")
        # Whole numbers are counts (views k, covers): each once, in order, as --views had them.
        return tuple(sorted(set(values))) if kind is int else tuple(values)
    return parse


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def argument_type(option: FlatOption) -> Callable[[str], Any]:
    """The argparse type of an option field, from its annotation and bounds."""
    kind = _optional(option.annotation)
    bounds = option.metadata.get("bounds")
    if typing.get_origin(kind) is tuple:
        item = typing.get_args(kind)[0]
        return _names if item is str else _listed(item, bounds)
    if kind in (int, float):
        return bounded_number(kind, bounds)
    return str


def flag_of(option: FlatOption, default: Any) -> str:
    """``--name-with-dashes``; a switch that is on by default is ``--no-name``."""
    name = option.name.replace("_", "-")
    return f"--no-{name}" if _optional(option.annotation) is bool and default else f"--{name}"


def _shown(value: Any) -> str:
    """A default as the user would type it: ``0,90,180``, ``0.8``."""
    if isinstance(value, tuple):
        return ",".join(_shown(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _help(option: FlatOption, full: Any, quick: Any) -> str:
    text = option.metadata["help"]
    if _optional(option.annotation) is bool or full is None:
        return text
    shown = f"default {_shown(full)}"
    if quick != full:
        shown += f"; --quick: {_shown(quick)}"
    return f"{text} ({shown})"


def experiment_options(spec: ExperimentSpec) -> list[tuple[FlatOption, str]]:
    """(option field, flag) of each CLI option of an experiment."""
    defaults = flat_values(spec.default_config(False))
    return [(o, flag_of(o, defaults[o.name])) for o in flat_options(spec.config)
            if o.metadata.get("cli", True)]


def _add_options(q: argparse.ArgumentParser, spec: ExperimentSpec) -> None:
    full, quick = flat_values(spec.default_config(False)), flat_values(spec.default_config(True))
    for option, flag in experiment_options(spec):
        name = option.name
        text = _help(option, full[name], quick[name])
        if _optional(option.annotation) is bool:
            q.add_argument(flag, dest=f"cfg_{name}", action="store_const",
                           const=not full[name], default=None, help=text)
        elif typing.get_origin(_optional(option.annotation)) is Literal:
            q.add_argument(flag, dest=f"cfg_{name}", choices=option.choices, default=None,
                           help=text)
        else:
            q.add_argument(flag, dest=f"cfg_{name}", type=argument_type(option), default=None,
                           help=text, metavar=option.metadata.get("metavar")
                           or name.upper())


# --- the command ----------------------------------------------------------------------------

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
    from activehof.experiments.registry import EXPERIMENTS

    p = sub.add_parser("experiment", help="run one of the paper's experiments, or the report",
                       description=__doc__.split("\n\n")[1])
    ex = p.add_subparsers(dest="experiment", metavar="NAME", required=True)
    for name, spec in EXPERIMENTS.items():
        q = ex.add_parser(name, help=spec.title, description=f"{spec.title}; see "
                          "docs/experiments.md.")
        _add_common(q)
        _add_options(q, spec)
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
    from activehof.experiments.registry import experiment_spec

    for option, flag in experiment_options(experiment_spec(args.experiment)):
        value = getattr(args, f"cfg_{option.name}")
        if value is None:
            continue
        if _optional(option.annotation) is bool:
            words.append(flag)
        else:
            text = ",".join(str(v) for v in value) if isinstance(value, tuple) else str(value)
            words += [flag, text]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    from activehof.experiments.registry import EXPERIMENTS
    from activehof.outdir import claimed_output

    if args.meshes is not None and not EXPERIMENTS.spec(args.experiment).reads_meshes:
        readers = ", ".join(n for n, e in EXPERIMENTS.items() if e.reads_meshes)
        raise ValueError(f"experiment {args.experiment} plans on objects of its own and reads "
                         f"no --meshes; leave it out (these experiments read one: {readers})")

    # Locked, and refused where another experiment (or command) wrote the folder, before any
    # work; the units cache is kept (resume), figures of an earlier run not remade are removed.
    with claimed_output(args.out, f"experiment {args.experiment}", ("figures/*.png",)):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from activehof.experiments.common import Context
    from activehof.experiments.registry import experiment_spec

    spec = experiment_spec(args.experiment)
    workers = args.workers or (1 if args.quick else os.cpu_count() or 1)
    if args.data is None and spec.needs_data:
        from activehof.data.default import default_dataset

        args.data = default_dataset("quick" if args.quick else "full", args.cache,
                                    workers=os.cpu_count() or 1,
                                    progress=not (args.no_progress or args.json))
    ctx = Context(out=args.out, data=args.data, model=args.model, meshes=args.meshes,
                  quick=args.quick, objects=args.objects, seeds=args.seeds, workers=workers,
                  ray=args.ray, device=args.device, resume=not args.no_resume,
                  progress=not (args.no_progress or args.json), command=command_line(args))
    overrides = {k[4:]: v for k, v in vars(args).items() if k.startswith("cfg_") and v is not None}
    cfg = with_flat_values(spec.default_config(args.quick), overrides)
    data = spec.run(ctx, cfg)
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
