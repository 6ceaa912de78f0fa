"""``activehof calibrate --model M``: fit the calibrated stop of a model's planners.

Runs each planner on procedural training objects (or the train split of ``--data``) with the
simulated camera until the true coverage reaches 0.97 or the view limit, and fits the estimate
of the true coverage (gradient-boosted trees) and its conformal lower bound
(activehof.model.calibration) from the evidence after every view. The fit is written beside
the model's weights (``<weights>.calibration.json``), where ``load_predictor`` reads it, or
to ``--out``.
Episodes are cached under ``--work`` and resume.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

from activehof.cli.common import (
    at_least,
    device_name,
    fraction_below_one,
    output_file,
    output_folder,
    positive_int,
    print_json,
)


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="fit the calibrated stop of a model's planners",
                       description=__doc__.split("\n\n")[1])
    p.add_argument("--model", default="default", help="shipped model name, run folder or file")
    p.add_argument("--data", type=Path, default=None,
                   help="dataset whose train split is used (default: the evaluation recipe's "
                        "procedural training objects, made on the fly)")
    p.add_argument("--planners", type=_names, default=None,
                   help="learned planners, comma-separated (active-hof, active-hof-hull, "
                        "active-hof-depth, active-hof-mesh)")
    p.add_argument("--objects", type=positive_int, default=60, help="training objects (60)")
    p.add_argument("--seeds", type=positive_int, default=None,
                   help="first views per object (default 1, 2 with --quick)")
    p.add_argument("--delta", type=fraction_below_one, default=None,
                   help="the bound may fail in at most this share of episodes (0.1)")
    p.add_argument("--max-views", type=positive_int, default=None, help="views per episode (20)")
    p.add_argument("--candidates", type=positive_int, default=None,
                   help="candidate views per step (default: the ε-net's, 60)")
    p.add_argument("--size", type=at_least(16), default=None, help="image size (128)")
    p.add_argument("--out", type=output_file, default=None,
                   help="calibration file (default: beside the model's weights)")
    p.add_argument("--work", type=output_folder, default=None,
                   help="folder of the cached episodes (default: in ~/.cache/activehof)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes (default: all cores)")
    p.add_argument("--device", type=device_name, default="auto", help="auto, cpu or cuda")
    p.add_argument("--quick", action="store_true", help="CI-size: few views and candidates")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from activehof.data.default import cache_dir
    from activehof.experiments import stopping
    from activehof.experiments.common import Context, model_identity
    from activehof.model.calibration import VERSION, calibration_path
    from activehof.model.predictor import resolve_weights

    sha = model_identity(args.model)
    # The evidence an episode records changes with the file format: one cache per version.
    work = args.work or cache_dir() / f"calibration-{sha[:12]}-v{VERSION}"
    ctx = Context(out=work, data=args.data, model=args.model, quick=args.quick,
                  objects=args.objects,
                  workers=args.workers or os.cpu_count() or 1, device=args.device,
                  progress=not args.json)
    overrides = {k: v for k, v in (("planners", args.planners), ("delta", args.delta),
                                   ("calibration_seeds", args.seeds),
                                   ("max_views", args.max_views),
                                   ("candidates", args.candidates), ("size", args.size))
                 if v is not None}
    cfg = dataclasses.replace(stopping.default_config(args.quick), **overrides)
    out = args.out or calibration_path(resolve_weights(args.model))
    calibration = stopping.calibrate(ctx, cfg, out)
    shown = (0.7, 0.8, 0.9)
    summary = {"file": str(out), "model": sha, "planners": {
        name: {"episodes": c.episodes, "delta": c.delta,
               "margins": {str(a): c.quantile(a) for a in shown}}
        for name, c in calibration.planners.items()}}
    if args.json:
        print_json(summary)
    else:
        print(f"margins q at {' / '.join(f'{a:.0%}' for a in shown)} (the stop ends below its "
              f"target in at most {cfg.delta:.0%} of episodes like the calibration's):")
        for name, c in calibration.planners.items():
            margins = " / ".join(f"{c.quantile(a):.2f}" for a in shown)
            print(f"  {name:24s} {margins} over {c.episodes} calibration episodes")
        print(f"wrote {out}")
    return 0
