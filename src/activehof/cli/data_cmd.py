"""`activehof data build|show`: render many objects into a dataset, and look at one."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from activehof.cli.capture_cmd import add_render_options, render_config
from activehof.cli.common import (
    fraction_below_one,
    output_file,
    output_folder,
    positive_int,
    positive_ints,
    print_json,
)
from activehof.objects.mesh import UNIT_SCALE


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("data", help="build or inspect datasets")
    data_sub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)

    b = data_sub.add_parser(
        "build", help="render objects into an on-disk dataset (resumable)",
        description="Render procedural classes (--classes) and/or a folder of meshes (--meshes) "
                    "into a dataset: per object RGB, masks, depth, poses, intrinsics, surface "
                    "points and normals, metadata; a train/test split by object. Re-running "
                    "the same command resumes an interrupted build.")
    b.add_argument("--out", type=output_folder, required=True, help="dataset folder")
    b.add_argument("--classes", default=None,
                   help="procedural classes, e.g. shoe,mug (see `activehof shapes list`); "
                        "CLASS:wide draws from the wide variety (open shoes, lids, shallow and "
                        "deep vessels), e.g. shoe,shoe:wide")
    b.add_argument("--count", type=positive_ints, default=(20,),
                   help="objects per class: one number, or one per class (200,100)")
    b.add_argument("--meshes", type=Path, default=None,
                   help="folder of meshes: one object per sub-folder or per file")
    b.add_argument("--meshes-split", choices=("train", "test", "auto"), default="test",
                   help="split of the --meshes objects (auto: seeded by --test-fraction)")
    b.add_argument("--pybullet", type=positive_int, default=None, metavar="N",
                   help="also N (1-1000) of the random objects that the pybullet wheel ships "
                        "(pybullet_data/random_urdfs, zlib licence), all in the train split")
    b.add_argument("--units", choices=sorted(UNIT_SCALE), default="m",
                   help="length unit of the --meshes files")
    b.add_argument("--test-fraction", type=fraction_below_one, default=0.2,
                   help="share of test objects")
    b.add_argument("--points", type=positive_int, default=10000, help="surface points per object")
    b.add_argument("--workers", type=positive_int, default=2, help="worker processes")
    b.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    add_render_options(b)
    b.set_defaults(func=run_build)

    s = data_sub.add_parser("show", help="draw a contact sheet of a dataset")
    s.add_argument("data", type=Path, help="dataset folder")
    s.add_argument("--out", type=output_file, required=True, help="PNG file to write")
    s.add_argument("--objects", type=positive_int, default=12, help="objects to show (rows)")
    s.add_argument("--views-per-object", type=positive_int, default=8, help="views per row")
    s.add_argument("--split", choices=("train", "test"), default=None)
    s.add_argument("--masks", action="store_true", help="show masked RGB (the network input)")
    s.set_defaults(func=run_show)


def _counts(classes: list[str], count: tuple[int, ...]) -> dict[str, int]:
    numbers = list(count)
    if len(numbers) == 1:
        numbers = numbers * len(classes)
    if len(numbers) != len(classes):
        raise ValueError(f"--count needs one positive number or one per class ({len(classes)})")
    return dict(zip(classes, numbers, strict=True))


def run_build(args: argparse.Namespace) -> int:
    from activehof.data.build import BuildConfig, build_dataset
    from activehof.data.sources import mesh_folder_sources, procedural_sources, pybullet_sources

    if not args.classes and not args.meshes and not args.pybullet:
        raise ValueError("give --classes (procedural objects), --meshes (a mesh folder) and/or "
                         "--pybullet N (pybullet's random objects)")
    render = render_config(args)
    sources = []
    if args.classes:
        classes = [c.strip() for c in args.classes.split(",") if c.strip()]
        sources += procedural_sources(_counts(classes, args.count), args.test_fraction, args.seed)
    if args.meshes:
        sources += mesh_folder_sources(args.meshes, args.meshes_split, args.test_fraction,
                                       args.seed, args.units)
    if args.pybullet:
        sources += pybullet_sources(args.pybullet)
    summary = build_dataset(args.out, sources, BuildConfig(render=render, points=args.points),
                            workers=args.workers, progress=not args.json)
    if args.json:
        print_json(summary)
    else:
        print(f"dataset {args.out}: {summary['objects']} objects ({summary['train']} train, "
              f"{summary['test']} test) in {summary['seconds']:.0f} s")
        if summary["skipped"]:
            print(f"skipped {len(summary['skipped'])} unusable mesh(es), listed above")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from activehof.data.store import Dataset
    from activehof.io import atomic_save_png
    from activehof.viz.sheets import contact_sheet

    dataset = Dataset(args.data)
    ids = dataset.object_ids(args.split)[: args.objects]
    if not ids:
        where = f" in split {args.split}" if args.split else ""
        raise ValueError(f"{args.data} has no objects{where}")
    images, labels = [], []
    for object_id in ids:
        views = dataset.views(object_id)
        picks = np.linspace(0, len(views) - 1, min(args.views_per_object, len(views))).astype(int)
        for j, i in enumerate(picks):
            rgb = views.rgb[i]
            images.append(np.where(views.mask[i][..., None], rgb, 0) if args.masks else rgb)
            labels.append(object_id if j == 0 else f"view {i}")
    atomic_save_png(args.out, contact_sheet(images, labels, columns=len(picks)))
    print(f"wrote {args.out} ({len(ids)} objects)")
    return 0
