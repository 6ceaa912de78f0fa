"""``activehof shapes``: list the procedural classes and sample meshes with a contact sheet.

    activehof shapes list
    activehof shapes sample --class shoe --count 12 --out DIR [--seed S] [--size 160] [--json]
"""

from __future__ import annotations

import argparse
import time
from typing import cast

import numpy as np
import trimesh

from activehof.cli.common import at_least, non_negative_int, output_folder, positive_int
from activehof.geometry.camera import Intrinsics, look_at
from activehof.geometry.viewspace import fit_radius

PREVIEW_AZIMUTH_DEG = -50.0  # from the front (+x) and the right (-y): a shoe's toe and outside
PREVIEW_ELEVATION_DEG = 38.0


def register(subparsers) -> None:
    from activehof.objects.procedural import VARIETIES

    parser = subparsers.add_parser("shapes", help="procedural object classes: list, sample",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="shapes_command", metavar="SUBCOMMAND", required=True)
    lister = sub.add_parser("list", help="print the classes and their parameters")
    lister.add_argument("--json", action="store_true", help="print one JSON object")
    lister.set_defaults(func=_list)
    sample = sub.add_parser("sample", help="write COUNT meshes (PLY) and a contact sheet")
    sample.add_argument("--class", dest="class_name", required=True, help="object class")
    sample.add_argument("--count", type=positive_int, default=12,
                        help="how many objects (default 12)")
    sample.add_argument("--out", type=output_folder, required=True, help="output folder")
    sample.add_argument("--seed", type=non_negative_int, default=0,
                        help="first seed; objects use seeds S, S+1, ... (default 0)")
    sample.add_argument("--size", type=at_least(16), default=160,
                        help="contact-sheet cell size in pixels (default 160)")
    sample.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="fix a class parameter, e.g. --param type=boot (repeatable)")
    sample.add_argument("--variety", choices=VARIETIES, default="standard",
                        help="standard: the shipped models' ranges; wide: wider ranges and open "
                             "shoes, lids, shallow and deep vessels")
    sample.add_argument("--columns", type=positive_int, default=4, help="contact-sheet columns")
    sample.add_argument("--json", action="store_true", help="print one JSON object at the end")
    sample.set_defaults(func=_sample)


def render_preview(mesh: trimesh.Trimesh, size: int = 160, supersample: int = 2,
                   azimuth_deg: float = PREVIEW_AZIMUTH_DEG,
                   elevation_deg: float = PREVIEW_ELEVATION_DEG) -> np.ndarray:
    """One (size, size, 3) uint8 render of ``mesh`` from a 3/4 view above, on light grey."""
    from activehof.capture.camera_sim import SimulatedCamera

    intrinsics = Intrinsics.square(size)
    lo, hi = mesh.bounds
    center = (lo + hi) / 2
    radius = fit_radius(0.5 * float(np.linalg.norm(hi - lo)), intrinsics, margin=1.02)
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    eye = center + radius * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                      np.sin(el)])
    camera = SimulatedCamera(mesh, intrinsics, supersample=supersample,
                             background=(0.93, 0.93, 0.93))
    return camera.capture(look_at(eye, center)).rgb


def _parse_params(items: list[str]) -> dict[str, str | float]:
    params: dict[str, str | float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
        try:
            params[name] = float(value)
        except ValueError:
            params[name] = value
            continue
        if not np.isfinite(params[name]):
            raise ValueError(f"--param {item}: expected a finite number")
    return params


def _sample(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from activehof.cli.common import print_json
    from activehof.io import atomic_save_png, atomic_write_bytes
    from activehof.objects.procedural import CLASSES, generate
    from activehof.viz.sheets import contact_sheet

    if args.class_name not in CLASSES:
        raise ValueError(f"unknown class {args.class_name!r}; known classes: {', '.join(CLASSES)}")
    if args.count < 1 or args.size < 16 or args.seed < 0:
        raise ValueError("--count must be >= 1, --size >= 16 and --seed >= 0")
    params = _parse_params(args.param)
    args.out.mkdir(parents=True, exist_ok=True)
    files, images, labels = [], [], []
    generate_seconds = 0.0
    for seed in tqdm(range(args.seed, args.seed + args.count), desc=f"{args.class_name}",
                     unit="obj", disable=args.json):
        start = time.perf_counter()
        mesh = generate(args.class_name, seed, args.variety, **params)
        generate_seconds += time.perf_counter() - start
        path = args.out / f"{args.class_name}-{seed}.ply"
        # trimesh types export() for every format (dict, str or bytes); binary PLY is bytes
        atomic_write_bytes(path, cast(bytes, mesh.export(file_type="ply")))
        files.append(str(path))
        images.append(render_preview(mesh, args.size))
        labels.append(_label(mesh.metadata))
    sheet_path = args.out / "contact-sheet.png"
    atomic_save_png(sheet_path, contact_sheet(images, labels, args.columns))
    result = {"class": args.class_name, "count": args.count, "files": files,
              "contact_sheet": str(sheet_path), "seconds": round(generate_seconds, 3),
              "seconds_per_object": round(generate_seconds / args.count, 4)}
    if args.json:
        print_json(result)
    else:
        print(f"wrote {args.count} meshes and {sheet_path} "
              f"({result['seconds_per_object']:.3f} s per object to generate)")
    return 0


def _label(meta: dict) -> str:
    """A short caption: seed and the categorical parameters, e.g. "3 boot left"."""
    words = [str(meta["seed"])] + [str(v) for k, v in meta.items()
                                   if k not in ("class", "seed", "pattern")
                                   and isinstance(v, str)]
    return " ".join(words)


def _list(args: argparse.Namespace) -> int:
    from activehof.cli.common import print_json
    from activehof.objects.procedural import CLASSES, class_params

    table = {name: {p: {"values": spec.describe(), "help": spec.help}
                    for p, spec in class_params(name).items()} for name in CLASSES}
    if args.json:
        print_json({"classes": table})
        return 0
    for name, params in table.items():
        print(name)
        for p, info in params.items():
            print(f"  {p:<12} {info['values']:<46} {info['help']}")
    return 0
