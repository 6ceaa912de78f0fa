"""`activehof train`: train (or resume) a Multi-HOF model on a dataset, optionally export it."""

from __future__ import annotations

import argparse
import contextlib
import os
from pathlib import Path
from typing import Any

from activehof.cli.common import (
    device_name,
    int_between,
    non_negative_int,
    output_folder,
    positive_float,
    positive_int,
    print_json,
)


def _model_name(text: str) -> str:
    """argparse type of --export: checked before training, not after it."""
    from activehof.model.export import check_model_name

    try:
        return check_model_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(sub: argparse._SubParsersAction) -> None:
    from activehof.model.config import MAX_IMAGE_SIZE, MODES, PRESETS

    p = sub.add_parser(
        "train", help="train the Multi-HOF reconstruction network",
        description="Train Multi-HOF with the Chamfer loss on k in 1..4 random views per object "
                    "(--max-views; docs/model.md). RUN gets config.json, log.jsonl, loss.png, a "
                    "resumable checkpoint and model.safetensors.")
    p.add_argument("--data", type=Path, required=True, help="dataset folder (activehof data build)")
    p.add_argument("--out", type=output_folder, required=True, help="run folder")
    p.add_argument("--config", default=None, choices=sorted(PRESETS),
                   help="preset (default: default; a resume keeps the run's)")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--steps", type=positive_int, default=None, help="total optimisation steps")
    length.add_argument("--epochs", type=positive_float, default=None,
                        help="total epochs over the train objects")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="seed (default: the preset's, 0)")
    p.add_argument("--device", type=device_name, default="auto", help="auto, cpu, cuda or cuda:N")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="CPU threads for torch (1 is fastest on a busy 2-core machine)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--init", metavar="MODEL", default=None,
                   help="fine-tune: start from this model's weights (a shipped name such as "
                        "default, a run folder or a .safetensors file) with a fresh optimizer "
                        "and schedule; its architecture is kept (--image-size may change)")
    p.add_argument("--mode", choices=MODES, default=None, help="override the preset's mode")
    p.add_argument("--encoder", choices=("resnet18", "resnet34"), default=None)
    p.add_argument("--image-size", type=int_between(16, MAX_IMAGE_SIZE), default=None,
                   help="network input size (pixels)")
    p.add_argument("--batch-size", type=positive_int, default=None)
    p.add_argument("--points", type=positive_int, default=None,
                   help="points per sample: unit-ball samples mapped by f_theta and target "
                        "surface points compared by the Chamfer loss (at most the dataset's "
                        "surface points, see data build --points; more is refused)")
    p.add_argument("--max-views", type=positive_int, default=None, metavar="K",
                   help="draw k in 1..K views per sample (default 4, as the paper trains); "
                        "more teaches the max-pooling to fuse more views, at the encoder's cost "
                        "per extra image")
    p.add_argument("--lr", type=positive_float, default=None)
    p.add_argument("--real-augment", type=float, default=None, metavar="S",
                   help="strength in [0, 1] of the augmentation toward real photographs "
                        "(exposure, white balance, shading, blur, noise, mask errors; "
                        "docs/model.md); default off")
    p.add_argument("--val-every", type=positive_int, default=None,
                   help="validate/checkpoint interval")
    p.add_argument("--export", metavar="NAME", type=_model_name, default=None,
                   help="afterwards export as shipped model NAME (weights/NAME.safetensors, "
                        "NAME.json, docs/model-card-NAME.md)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from activehof.model.export import export_model
    from activehof.model.train import train

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    overrides = {"mode": args.mode, "encoder": args.encoder, "image_size": args.image_size,
                 "batch_size": args.batch_size, "lr": args.lr, "val_every": args.val_every,
                 "n_points": args.points, "n_target": args.points, "max_views": args.max_views,
                 "real_augment": args.real_augment}
    from activehof.outdir import claimed_output

    # One writer per run folder (a second `train` into it is refused at once); under torchrun
    # only rank 0 writes, so only it takes the lock.
    lock = (claimed_output(args.out, "train") if int(os.environ.get("RANK", "0")) == 0
            else contextlib.nullcontext(args.out))
    with lock:
        result = train(args.data, args.out, preset=args.config, steps=args.steps,
                       epochs=args.epochs, seed=args.seed, device=args.device,
                       resume=args.resume, overrides=overrides,
                       progress=not args.no_progress, init=args.init)
    summary: dict[str, Any] = {
        "run": str(result.run), "step": result.step, "val_chamfer_l2": result.val_chamfer_l2,
        "samples_per_s": result.samples_per_s}
    if args.export:
        summary["export"] = export_model(result.run, args.export)
    if args.json:
        print_json(summary)
    else:
        print(f"run {result.run}: step {result.step}, val Chamfer {result.val_chamfer_l2}, "
              f"{result.samples_per_s:.1f} samples/s")
        if args.export:
            print(f"exported model {args.export!r} ({summary['export']['size_mb']} MB)")
    return 0
