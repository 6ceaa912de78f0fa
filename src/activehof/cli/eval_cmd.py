"""`activehof eval recon`: reconstruction quality of a model for every number of views k."""

from __future__ import annotations

import argparse
from pathlib import Path

from activehof.cli.common import (
    device_name,
    non_negative_int,
    output_file,
    output_folder,
    positive_int,
    print_json,
    view_counts,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate models")
    ev = p.add_subparsers(dest="eval_command", metavar="WHAT", required=True)
    r = ev.add_parser(
        "recon", help="voxel IoU, Chamfer and F-score per number of views",
        description="Reconstruct every object of a split from k = 1, 2, ... views (nested, drawn "
                    "from --seed) and report voxel IoU (32^3 over the true bounding cube), "
                    "Chamfer-L1 (m) / L2 (m^2) (mean of both directions) and F-score at 1%% of "
                    "the true bounding-box diagonal: mean and std over objects.")
    r.add_argument("--model", default="default", help="shipped model name, run folder or file")
    r.add_argument("--data", type=Path, required=True, help="dataset folder")
    r.add_argument("--views", type=view_counts, default="1..11",
                   help="values of k: 1..11, 1,2,4 or 3")
    r.add_argument("--split", default="test", help="dataset split")
    r.add_argument("--points", type=positive_int, default=None,
                   help="predicted points (default: as many as the true points)")
    r.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed of view order and unit-ball points")
    r.add_argument("--threads", type=positive_int, default=None, help="CPU threads for torch")
    r.add_argument("--device", type=device_name, default=None, help="auto, cpu or cuda")
    _correction_options(r)
    r.add_argument("--out", type=output_folder, default=None,
                   help="write per_object.csv, summary.json and summary.md here")
    r.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    r.set_defaults(func=run_recon)

    f = ev.add_parser(
        "figure", help="input images beside predicted and true point sets",
        description="Reconstruct some objects of a dataset from k views and draw, per object, "
                    "the k masked input images, the predicted and the true point set.")
    f.add_argument("--model", default="default", help="shipped model name, run folder or file")
    f.add_argument("--data", type=Path, required=True, help="dataset folder")
    f.add_argument("--split", default="test", help="dataset split")
    f.add_argument("--objects", default="6",
                   help="how many objects (spread over the classes), or comma-separated ids")
    f.add_argument("--views", type=positive_int, default=3, help="input views k")
    f.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed of view order and unit-ball points")
    _correction_options(f)
    f.add_argument("--out", type=output_file, required=True, help="PNG file to write")
    f.set_defaults(func=run_figure)


def _correction_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--depth", dest="correction", action="store_const", const="depth",
                       default="none",
                       help="correct each prediction with the views' depth images (the shape "
                            "Active-HOF with depth plans on)")
    group.add_argument("--hull", dest="correction", action="store_const", const="hull",
                       help="keep only the predicted points inside every view's mask and above "
                            "the table (the silhouettes: what active-hof-hull plans on; RGB "
                            "only)")


def run_recon(args: argparse.Namespace) -> int:
    from activehof.data.store import Dataset
    from activehof.model.evaluate import evaluate_recon, markdown_table, write_report
    from activehof.model.predictor import load_model

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    dataset = Dataset(args.data)  # a damaged manifest is refused before the model is loaded
    model, _ = load_model(args.model, device=args.device)
    result = evaluate_recon(model, dataset, list(args.views), split=args.split,
                            n_points=args.points, seed=args.seed, progress=not args.json,
                            correction=args.correction)
    if args.out is not None:
        write_report(result, args.out)
    if args.json:
        print_json({"model": args.model, "split": args.split, "correction": args.correction,
                    "objects": result["objects"],
                    "per_k": {str(k): v for k, v in result["per_k"].items()},
                    "ceiling": result["ceiling"]})
    else:
        print(markdown_table(result), end="")
    return 0


def _pick_objects(dataset, split: str, spec: str) -> list[str]:
    ids = dataset.object_ids(split)
    if not spec.isdigit():
        wanted = [s.strip() for s in spec.split(",") if s.strip()]
        missing = [w for w in wanted if w not in ids]
        if missing:
            raise ValueError(f"objects not in split {split!r}: {', '.join(missing)}")
        return wanted
    from activehof.data.sources import round_robin

    if int(spec) < 1:
        raise ValueError(f"--objects must be at least 1 (or a list of ids), got {spec}")
    if not ids:
        raise ValueError(f"{dataset.root} has no objects in split {split!r}")
    return round_robin(ids, dataset.object_class)[: int(spec)]


def run_figure(args: argparse.Namespace) -> int:
    import numpy as np

    from activehof.data.store import Dataset
    from activehof.geometry.voxels import occupancy_iou
    from activehof.model.evaluate import CORRECTION_LABELS, reconstruct_object
    from activehof.model.predictor import Predictor, load_model
    from activehof.viz.recon import ReconstructionRow, reconstruction_figure

    dataset = Dataset(args.data)
    predictor = Predictor(load_model(args.model)[0])
    rows = []
    for oid in _pick_objects(dataset, args.split, args.objects):
        preds, true, order = reconstruct_object(predictor, dataset, oid, [args.views],
                                                seed=args.seed, correction=args.correction)
        views = dataset.views(oid)
        images = [np.where(views.mask[v][..., None], views.rgb[v], 0) for v in order]
        pred = preds[args.views]
        source = CORRECTION_LABELS[args.correction]
        rows.append(ReconstructionRow(oid, images, pred, true,
                                      f"k={args.views} {source}, IoU "
                                      f"{occupancy_iou(pred, true, 32):.2f}"))
    reconstruction_figure(rows, args.out)
    print(f"wrote {args.out} ({len(rows)} objects)")
    return 0
