"""``activehof plan``: run one view planner on a mesh with the simulated camera.

Writes to ``--out``: ``poses.json`` (the chosen camera_to_world poses), ``images/view_KK.png``,
``coverage.csv`` (per step: chosen index, predicted and true coverage, seconds),
``reconstruction.ply`` (planners with a predictor) and ``coverage.png`` (coverage vs views).
"""

from __future__ import annotations

import argparse
import csv
import io
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from activehof.cli.common import (
    at_least,
    coverage_fraction,
    fmt_coverage,
    last_coverage,
    non_negative_int,
    output_file,
    output_folder,
    positive_float,
    positive_int,
)
from activehof.cli.episode_args import (
    add_planner_options,
    planner_from_args,
    settings_from_args,
    summary_options,
)
from activehof.io import atomic_save_png, atomic_write_bytes, atomic_write_json
from activehof.memory import BYTES_PER_RAY, require_memory
from activehof.outdir import claimed_output
from activehof.plotting import pyplot, save_figure

DEFAULT_RECON_POINTS = 20000


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "plan", help="plan views of a mesh with Active-HOF or a baseline",
        description="Run one planner on a mesh (metres, z up, resting on z = 0) with the "
                    "simulated camera until its coverage reaches --coverage or --max-views. "
                    "The view space is a cap around the mesh's bounding-box centre; its default "
                    "radius is 1.25 R / sin(half fov) for the mesh's bounding radius R.")
    p.add_argument("mesh", type=Path, help="mesh file (.obj, .ply, .glb, .stl, .off)")
    add_episode_options(p, "fixes the first view and candidates")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--candidates", type=positive_int, help="candidate views per step")
    group.add_argument("--epsilon", type=positive_float,
                       help="ε-net: smallest visibility region as a fraction of W's area "
                            "(default 0.05 = 60 candidates)")
    p.add_argument("--fixed-candidates", action="store_true",
                   help="one candidate set for the whole episode (always so for set-cover)")
    p.add_argument("--radius", type=positive_float, help="view-space radius in metres")
    p.add_argument("--size", type=at_least(16), default=128, help="square image size in pixels")
    p.add_argument("--units", choices=("m", "cm", "mm"), default="m", help="mesh file units")
    p.add_argument("--recon-points", type=positive_int, default=DEFAULT_RECON_POINTS,
                   help="points of the final reconstruction (PLY)")
    p.add_argument("--rerun", type=output_file, default=None, metavar="FILE.rrd",
                   help="also write the episode as a Rerun recording (view it with "
                        "`rerun FILE.rrd`; needs pip install 'activehof[viz]')")
    p.set_defaults(func=run)


def add_episode_options(p: argparse.ArgumentParser, seed_help: str) -> None:
    """The options of one planning episode that ``plan`` and ``replay`` share: the episode's
    and every registered planner's (:mod:`activehof.cli.episode_args`)."""
    from activehof.planning.registry import REGISTRY

    p.add_argument("--planner", choices=tuple(REGISTRY), default="active-hof",
                   help="; ".join(f"{s.name}: {s.summary}" for s in REGISTRY.values()))
    p.add_argument("--coverage", type=coverage_fraction, default=0.9,
                   help="target coverage alpha in (0, 1]")
    p.add_argument("--max-views", type=positive_int, default=20,
                   help="hard limit on views (default 20)")
    p.add_argument("--seed", type=non_negative_int, default=0, help=seed_help)
    p.add_argument("--stop", choices=("calibrated", "own", "true"), default=None,
                   help="calibrated: the calibrated lower bound on the true coverage "
                        "(activehof calibrate; the default where the model has one for the "
                        "planner); own: the planner's own estimate (the paper's rule, the "
                        "default otherwise); true: the true coverage")
    add_planner_options(p)  # derived from the registered planners' options types
    p.add_argument("--model", default="default",
                   help="shipped model name or weights path (planners with a predictor)")
    p.add_argument("--out", type=output_folder, required=True, help="output folder")
    p.add_argument("--html", type=output_file, default=None,
                   help="the episode page (3D view, step slider, coverage, images; one "
                        "self-contained file). Default: OUT/episode.html")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def load_planner_predictor(planner: str, model: str):
    """The model's Predictor for planners that need one, else None."""
    from activehof.planning.registry import planner_spec

    if not planner_spec(planner).needs_predictor:
        return None
    from activehof.model.predictor import load_predictor

    return load_predictor(model)


# What `plan` writes into --out; a rerun deletes those of an earlier run it did not rewrite.
PLAN_PRODUCTS = ("poses.json", "coverage.csv", "coverage.png", "episode.html",
                 "reconstruction.ply", "belief.ply", "images/view_*.png")
def check_reconstruction_memory(points: int, predictor) -> None:
    """Refuse a reconstruction of more points than f_theta's activations can hold in memory."""
    if predictor is None:  # planners without a predictor write no reconstruction
        return
    width = max(predictor.model.config.f_hidden)
    require_memory(points * (8 * width + 64), f"--recon-points {points}",
                   f"use fewer points (the default is {DEFAULT_RECON_POINTS})")


def run(args: argparse.Namespace) -> int:
    from activehof.objects.mesh import load_mesh
    from activehof.planning.scene import PlanningScene, check_candidate_memory, plan
    from activehof.viz.episode_page import PageEpisode, write_episode_page

    if args.rerun:  # before the episode: a missing SDK must not cost a whole run
        from activehof.viz.rerun_log import require_rerun_sdk

        require_rerun_sdk()
    require_memory(args.size * args.size * BYTES_PER_RAY, f"--size {args.size}",
                   "use a smaller --size (the default is 128 pixels)")
    check_candidate_memory(args.candidates, args.epsilon)
    spec = planner_from_args(args, args.planner)  # bad options refused before any work
    predictor = load_planner_predictor(args.planner, args.model)
    check_reconstruction_memory(args.recon_points, predictor)
    settings = settings_from_args(args, args.planner, predictor, progress=True, snapshots=True)
    scene = PlanningScene.from_mesh(load_mesh(args.mesh, args.units), args.size, args.radius,
                                    seed=args.seed)
    with claimed_output(args.out, "plan", PLAN_PRODUCTS):
        t0 = time.perf_counter()
        record, planner = plan(scene, spec, settings, predictor)
        wall = time.perf_counter() - t0
        recon = write_episode(record, planner, args.out, args.recon_points, args.seed)
        plot_coverage({record.planner: record}, args.coverage, args.out / "coverage.png")
        html = args.html or args.out / "episode.html"
        episodes = [PageEpisode(record.planner, record)]
        write_episode_page(html, episodes, scene.mesh, scene.intrinsics,
                           f"{Path(args.mesh).name}: {record.planner}")
        if args.rerun:
            from activehof.viz.rerun_log import write_rerun

            write_rerun(args.rerun, episodes, scene.mesh, scene.intrinsics)
    summary = {**record.to_dict(), "wall_seconds": wall, "mesh": str(args.mesh),
               **summary_options(spec),
               "radius": scene.viewspace.radius, "center": list(scene.viewspace.center),
               "out": str(args.out), "reconstruction": None if recon is None else recon.path,
               "html": str(html),
               "rerun": None if args.rerun is None else str(args.rerun)}
    summary.pop("steps")
    if args.json:
        from activehof.cli.common import print_json

        print_json(summary)
    else:
        true = fmt_coverage(last_coverage(record.coverage_true))  # n/a: no ground truth
        print(f"{record.planner}: {record.views} views, true coverage {true}, stopped by "
              f"{record.stopped_by}, {record.seconds:.1f} s planning -> {args.out}")
    return 0


class Reconstruction(NamedTuple):
    """The reconstruction :func:`write_episode` wrote."""

    path: str
    """The PLY file."""
    points: np.ndarray
    """(n, 3) its points, world frame."""


def write_episode(record, planner, out: Path, recon_points: int = DEFAULT_RECON_POINTS,
                  seed: int = 0) -> Reconstruction | None:
    """Write poses, images, the coverage CSV and (with a predictor) the reconstruction PLY,
    plus ``belief.ply`` (the carved mesh it planned on) for the hull and depth planners.

    Returns the reconstruction, or None for planners without a predictor.
    """
    out = Path(out)
    atomic_write_json(out / "poses.json", {
        "planner": record.planner, "convention": "camera_to_world, OpenCV camera, world z up",
        "poses": [{"view": k, "index": s.index, "camera_to_world": s.pose}
                  for k, s in enumerate(record.steps)]})
    for k, obs in enumerate(record.observations):
        atomic_save_png(out / "images" / f"view_{k:02d}.png", obs.rgb)
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["view", "index", "coverage_pred", "coverage_true", "seconds",
                     "capture_seconds", "views_left", "coverage_estimate", "coverage_bound"])

    def share(value: float | None) -> str:
        return "" if value is None else f"{value:.6f}"

    for k, s in enumerate(record.steps):
        writer.writerow([k, s.index, share(s.coverage_pred), share(s.coverage_true),
                         f"{s.seconds:.4f}", f"{s.capture_seconds:.4f}",
                         "" if s.views_left is None else s.views_left,
                         share(s.coverage_estimate), share(s.coverage_bound)])
    atomic_write_bytes(out / "coverage.csv", text.getvalue().encode())
    from activehof.planning.belief import HoldsBelief, MeshBelief, Reconstructing

    belief = planner.belief if isinstance(planner, HoldsBelief) else None
    if not isinstance(belief, Reconstructing):
        return None
    import trimesh

    points = belief.reconstruction(recon_points, seed=seed)
    path = out / "reconstruction.ply"
    atomic_write_bytes(path, trimesh.PointCloud(points).export(file_type="ply"))
    mesh = belief.mesh() if isinstance(belief, MeshBelief) else None
    if mesh is not None:  # the hull and depth planners: the carved shape they planned on
        atomic_write_bytes(out / "belief.ply", mesh.export(file_type="ply"))
    return Reconstruction(str(path), np.asarray(points))


def plot_coverage(records: dict, alpha: float, path: Path) -> None:
    """Coverage-vs-views plot (true solid, predicted dashed) of several episodes, as PNG."""
    fig, ax = pyplot().subplots(figsize=(5.5, 3.6), dpi=120)
    for k, (name, record) in enumerate(records.items()):
        color = f"C{k}"
        views = np.arange(1, record.views + 1)
        if record.coverage_true is not None:
            ax.plot(views, record.coverage_true, "-o", color=color, ms=3, label=f"{name} (true)")
        if record.coverage_pred is not None:
            ax.plot(views, record.coverage_pred, "--", color=color, alpha=0.7,
                    label=f"{name} (own estimate)")
    ax.axhline(alpha, color="0.5", lw=0.8, ls=":")
    ax.set(xlabel="views", ylabel="surface coverage", ylim=(0, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
