"""`activehof import`: bring a posed capture (photographs + cameras) into the project's frame."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from activehof.cli.common import (
    at_least,
    finite_float,
    fraction_below_one,
    output_folder,
    print_json,
)


def register(sub: argparse._SubParsersAction) -> None:
    from activehof.captures.formats import FORMATS
    from activehof.captures.frame import AXES
    from activehof.captures.hull import CARVE_FRACTION

    p = sub.add_parser(
        "import", help=f"import a posed capture ({', '.join(FORMATS)})",
        description="Read photographs and their cameras, move them into the project's "
                    "conventions (z up, metres, the object on z = 0 at x = y = 0, OpenCV "
                    "camera axes; every view rolled upright), segment the object and "
                    "carve its visual hull. OUT gets views.npz, rgb/mask PNGs, hull.ply, "
                    "capture.json, contact-sheet.png and poses.png (docs/captures.md).")
    p.add_argument("source", type=Path, help="the capture: a file or folder of the format")
    p.add_argument("--format", required=True, choices=list(FORMATS),
                   help="the capture's format (docs/captures.md)")
    p.add_argument("--out", type=output_folder, required=True, help="observation folder")
    p.add_argument("--up", choices=sorted(AXES), default=None,
                   help="the source's up axis (default: estimated from a hemisphere of cameras)")
    p.add_argument("--masks", type=Path, default=None,
                   help="folder of mask images named like the images (default: segment a dark "
                        "background)")
    p.add_argument("--threshold", type=finite_float, default=None,
                   help="brightness threshold 0-255 of the dark-background masks (default: "
                        "Otsu's per image)")
    p.add_argument("--hull-resolution", type=at_least(8), default=64,
                   help="visual-hull voxels per edge (default 64)")
    p.add_argument("--carve-fraction", type=fraction_below_one, default=CARVE_FRACTION,
                   help="carve a hull voxel when more than this share of the views that see "
                        f"it show background (default {CARVE_FRACTION}; 0: any one view)")
    bag = p.add_argument_group("ROS 1 / ROS 2 bags (--format "
                               f"{', '.join(n for n, s in FORMATS.items() if s.topics)}; "
                               "docs/captures.md)")
    bag.add_argument("--image-topic", help="sensor_msgs/Image or CompressedImage topic "
                     "(default: the bag's only one)")
    bag.add_argument("--camera-info-topic", help="sensor_msgs/CameraInfo topic (default: the "
                     "one beside the image topic)")
    bag.add_argument("--depth-topic", help="depth registered to the colour images (optional)")
    bag.add_argument("--mask-topic", help="object masks, non-zero on the object (optional; "
                     "default: segment a dark background)")
    bag.add_argument("--base-frame", help="tf frame of the poses (default: the root of the "
                     "camera's tf tree); its +z is the default --up")
    bag.add_argument("--camera-frame", help="the camera's optical frame (default: the "
                     "images' frame_id)")
    p.add_argument("--accept-implausible", action="store_true",
                   help="import a capture whose checks fail (too few views, masks of the whole "
                        "image, a poor mask/hull match, an absurd size) with a warning, instead "
                        "of refusing it (docs/captures.md)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=run)


IMPORT_PRODUCTS = ("rgb_*.png", "mask_*.png", "views.npz", "hull.ply", "capture.json",
                   "contact-sheet.png", "poses.png")


def run(args: argparse.Namespace) -> int:
    from activehof.captures.formats import format_spec
    from activehof.captures.importer import import_capture
    from activehof.captures.masks import BackgroundMaskConfig
    from activehof.cli import CLIError
    from activehof.outdir import claimed_output

    # Locked, and the views of an earlier import that this one did not rewrite are removed.
    with claimed_output(args.out, "import", IMPORT_PRODUCTS):
        if format_spec(args.format).topics:
            from activehof.captures.rosbag import BagTopics, import_rosbag

            if args.masks is not None:
                raise CLIError("--masks: a bag's masks come from --mask-topic")
            topics = BagTopics(args.image_topic, args.camera_info_topic, args.depth_topic,
                               args.mask_topic, args.base_frame, args.camera_frame)
            summary = import_rosbag(args.source, args.out, topics, args.up or "+z",
                                    mask_config=BackgroundMaskConfig(threshold=args.threshold),
                                    hull_resolution=args.hull_resolution,
                                    progress=not args.json, carve_fraction=args.carve_fraction,
                                    accept_implausible=args.accept_implausible)
        else:
            summary = import_capture(args.source, args.format, args.out, args.up, args.masks,
                                     BackgroundMaskConfig(threshold=args.threshold),
                                     args.hull_resolution, progress=not args.json,
                                     carve_fraction=args.carve_fraction,
                                     accept_implausible=args.accept_implausible)
    for warning in summary.get("warnings", []):
        print(f"activehof import: warning: {warning}", file=sys.stderr)
    if args.json:
        print_json({k: v for k, v in summary.items() if k != "camera_to_world"})
    else:
        iou = summary["mask_hull_iou"]
        rolled = sum(abs(r) > 0.5 for r in summary["roll_to_upright_deg"])
        size = " x ".join(f"{e:.3f}" for e in summary["hull"]["extent_m"])
        print(f"{summary['views']} views -> {args.out} ({rolled} rolled upright); object "
              f"{size} m; mask vs hull IoU {iou['mean']:.3f} (min {iou['min']:.3f})")
    return 0
