"""`activehof capture MESH`: render one object over the hemisphere into a folder."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from activehof.cli.common import (
    at_least,
    non_negative_int,
    output_folder,
    positive_float,
    positive_int,
    print_json,
)
from activehof.data.render import SAMPLERS, RenderConfig, render_object
from activehof.geometry.camera import Intrinsics
from activehof.io import atomic_save_png, atomic_savez, atomic_write_json
from activehof.objects.mesh import UNIT_SCALE, load_mesh, normalize_mesh


def add_render_options(parser: argparse.ArgumentParser, views: int = 48) -> None:
    """Options shared by `capture` and `data build`."""
    parser.add_argument("--views", type=positive_int, default=views, help="views per object")
    parser.add_argument("--size", type=at_least(16), default=128,
                        help="square image side in pixels")
    parser.add_argument("--sampler", choices=SAMPLERS, default="grid",
                        help="grid: 4 rings at 15/35/55/75 deg (the dataset grid); fibonacci; "
                             "uniform (random, seeded)")
    parser.add_argument("--radius", type=positive_float, default=None,
                        help="camera distance in metres (default: fit the object, 1.25 margin)")
    parser.add_argument("--supersample", type=positive_int, default=2,
                        help="rays per pixel per axis")
    parser.add_argument("--table", action="store_true", help="render the table plane z = 0")
    parser.add_argument("--noise", action="store_true", help="RealSense-like depth noise")
    parser.add_argument("--fixed-light", action="store_true",
                        help="one light for every view (default: a random light per view)")
    parser.add_argument("--seed", type=non_negative_int, default=0)


def render_config(args: argparse.Namespace) -> RenderConfig:
    if args.views < 1 or args.size < 8:
        raise ValueError("--views must be >= 1 and --size >= 8")
    from activehof.memory import BYTES_PER_RAY, require_memory

    rays = (args.size * args.supersample) ** 2
    require_memory(rays * BYTES_PER_RAY, f"--size {args.size} with --supersample "
                   f"{args.supersample}", "use a smaller --size or --supersample")
    return RenderConfig(views=args.views, size=args.size, sampler=args.sampler,
                        radius=args.radius, supersample=args.supersample, table=args.table,
                        depth_noise=args.noise, random_lighting=not args.fixed_light,
                        seed=args.seed)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("capture", help="render one mesh over the hemisphere of views",
                       description="Render RGB, mask and depth of MESH from views on the "
                                   "hemisphere and write them with poses and intrinsics.")
    p.add_argument("mesh", nargs="?", default=None,
                   help="OBJ/PLY/GLB/STL file (default: the built-in shoe)")
    p.add_argument("--out", type=output_folder, required=True, help="output folder")
    p.add_argument("--units", choices=sorted(UNIT_SCALE), default="m", help="the mesh's unit")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    add_render_options(p)
    p.set_defaults(func=run)


def default_object():
    """The built-in default object: a procedural shoe (seed 7)."""
    from activehof.objects.procedural import generate

    return generate("shoe", 7)


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    mesh = normalize_mesh(load_mesh(args.mesh, args.units) if args.mesh else default_object())
    config = render_config(args)
    with tqdm(total=config.views, desc="views", unit="img", disable=args.json) as bar:
        views, space = render_object(mesh, config, progress=bar.update)
    out: Path = args.out
    for i in range(len(views)):
        atomic_save_png(out / f"rgb_{i:03d}.png", views.rgb[i])
        atomic_save_png(out / f"mask_{i:03d}.png", views.mask[i].astype(np.uint8) * 255)
        # 16-bit PNG in millimetres, the RealSense convention (0 = no reading).
        atomic_save_png(out / f"depth_{i:03d}.png",
                  np.clip(np.round(views.depth[i] * 1000), 0, 65535).astype(np.uint16))
    atomic_savez(out / "views.npz", rgb=views.rgb, mask=views.mask, depth=views.depth,
                 camera_to_world=views.camera_to_world)
    mask_fraction = [float(m.mean()) for m in views.mask]
    summary = {
        "mesh": args.mesh or "builtin:shoe", "views": len(views), "size": config.size,
        "intrinsics": Intrinsics.square(config.size).to_dict(),
        "viewspace": {"center": list(space.center), "radius": space.radius},
        "camera_to_world": views.camera_to_world, "mask_fraction": mask_fraction,
        "empty_views": [i for i, f in enumerate(mask_fraction) if f == 0.0],
        "config": config.to_dict(), "out": str(out),
        "seconds": round(time.perf_counter() - t0, 3),
    }
    atomic_write_json(out / "capture.json", summary)
    from activehof.viz.sheets import contact_sheet

    sheet = contact_sheet(list(views.rgb), [f"{i}" for i in range(len(views))], columns=12)
    atomic_save_png(out / "contact-sheet.png", sheet)
    if args.json:
        print_json({k: v for k, v in summary.items() if k != "camera_to_world"})
    else:
        print(f"wrote {len(views)} views of {summary['mesh']} to {out} "
              f"({summary['seconds']:.1f} s); contact sheet: {out / 'contact-sheet.png'}")
    return 0
