"""`activehof replay`: one planning episode among the views of an imported real capture."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from activehof.cli.common import (
    fmt_coverage,
    last_coverage,
    print_json,
)

REAL_PHOTO_CARVE_FRACTION = 0.2
"""``replay``'s ``--carve-fraction`` unless given (``plan``'s is 0, for exact simulated masks):
on the temple's real photographs 0.2 kept the roof the shadowed masks miss, reconstruction IoU
0.204 -> 0.280 from 7 frames (docs/captures.md)."""


def register(sub: argparse._SubParsersAction) -> None:
    from activehof.cli.plan_cmd import add_episode_options

    p = sub.add_parser(
        "replay", help="plan among the captured views of a real capture (activehof import)",
        description="Run a planner on an imported capture: the candidates are the captured "
                    "poses and each view taken returns the real photograph. True coverage is "
                    "measured on the visual hull's externally visible surface; info-gain and "
                    "active-hof-depth get depth rendered from the hull (flagged in the "
                    "summary). The carved planners carve a voxel only where more than "
                    f"{REAL_PHOTO_CARVE_FRACTION:g} of the images that see it show it empty "
                    "(real masks miss shadows; --carve-fraction 0: any one). Writes what "
                    "`activehof plan` writes (docs/captures.md).")
    p.add_argument("capture", type=Path, help="folder written by activehof import")
    add_episode_options(p, "fixes the first view")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from activehof.captures.replay import CapturedViews, reconstruction_report, replay_scene
    from activehof.cli.episode_args import planner_from_args, settings_from_args, summary_options
    from activehof.cli.plan_cmd import load_planner_predictor, plot_coverage, write_episode
    from activehof.planning.scene import episode_views, plan
    from activehof.viz.episode_page import PageEpisode, write_episode_page

    # Real photographs' masks miss shadows: a voxel is carved only where more than a fifth of
    # the images that see it show it empty, unless --carve-fraction says otherwise.
    spec = planner_from_args(args, args.planner, carve_fraction=REAL_PHOTO_CARVE_FRACTION)
    # (bad options are refused here, before any work)
    views = CapturedViews.load(args.capture)
    max_views = min(args.max_views, len(views.camera_to_world))
    if max_views < args.max_views:  # more would only take captured views again
        print(f"activehof replay: note: --max-views {args.max_views} is more than the "
              f"{max_views} captured views; capped at {max_views}", file=sys.stderr)
    rendered_depth = spec.reads_depth
    scene = replay_scene(views, rendered_depth, seed=args.seed)
    predictor = load_planner_predictor(args.planner, args.model)
    t0 = time.perf_counter()
    # The captured poses are the candidates: no count, ε or fixed set to choose.
    settings = settings_from_args(args, args.planner, predictor, max_views=max_views,
                                  progress=not args.json, snapshots=True)
    episode = episode_views(scene, spec, settings, views.camera_to_world)
    record, planner = plan(scene, spec, settings, predictor, episode)
    wall = time.perf_counter() - t0
    recon = write_episode(record, planner, args.out, seed=args.seed)
    recon_metrics = None
    if recon is not None:  # planners with a predictor: their reconstruction against the hull
        recon_metrics = reconstruction_report(record, recon.points, scene.mesh, args.out,
                                              seed=args.seed)
    plot_coverage({record.planner: record}, args.coverage, args.out / "coverage.png")
    html = args.html or args.out / "episode.html"
    write_episode_page(html, [PageEpisode(record.planner, record)], scene.mesh,
                       scene.intrinsics, f"{args.capture.name}: {record.planner} (replay)")
    summary = {**record.to_dict(), "wall_seconds": wall, "capture": str(args.capture),
               **summary_options(spec), "candidates": len(views.camera_to_world),
               "ground_truth": "visual hull (externally visible surface)",
               "depth": "rendered from the visual hull" if rendered_depth else None,
               "views_to": {f"{a:.0%}": record.views_to(a) for a in (0.7, 0.8, 0.9)},
               "out": str(args.out), "reconstruction": None if recon is None else recon.path,
               "reconstruction_vs_hull": recon_metrics, "html": str(html)}
    summary.pop("steps")
    if args.json:
        print_json(summary)
    else:
        true = fmt_coverage(last_coverage(record.coverage_true))  # n/a: no ground truth
        print(f"{record.planner}: {record.views} views, true coverage {true} of the hull, "
              f"stopped by {record.stopped_by}; "
              f"views to 70/80/90 %: {list(summary['views_to'].values())} -> {args.out}")
        if recon_metrics is not None:
            fitted = " (fitted to the masks)" if summary["reconstruction_fitted"] else ""
            print(f"reconstruction from {record.views} real frames{fitted} against the hull: IoU "
                  f"{recon_metrics['iou']:.3f}, F-score@1% {recon_metrics['fscore']:.3f}, "
                  f"Chamfer-L1 {1e3 * recon_metrics['chamfer_l1']:.1f} mm")
    return 0
