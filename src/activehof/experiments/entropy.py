"""Experiment 1 (Table I, Fig. 3): is reconstruction uncertainty lower where the views see?

For each test object and start azimuth, k consecutive views about 5 degrees apart (one ring at a
fixed elevation) are rendered with the simulated camera, and each is reconstructed on its own
(single-view Multi-HOF). The k reconstructions vote for the occupancy of each voxel of a 0.4 m
cube at 40^3 (10 mm) and 80^3 (5 mm): p = votes / k, entropy H = binary_entropy(p) in bits.

* **entire**: the voxels occupied by at least one of the k reconstructions;
* **visible**: those of them that some view sees: reconstruction j's points are labelled by
  their visibility from view j (fast point visibility), and a voxel is seen when the majority
  of reconstruction j's points in it are (the paper's rule, as in planning).

Mean and std of H are pooled over the voxels of every object and start.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass

import numpy as np

from activehof.configs import Bounds, option
from activehof.data.sources import ObjectSource
from activehof.experiments.common import (
    COUNT,
    IMAGE_SIZE,
    Context,
    failures_of,
    figure_path,
    model_identity,
    predictor,
    pyplot,
    require_data,
    save_figure,
    test_objects,
    with_dataset_size,
    write_outputs,
)
from activehof.experiments.runner import Unit
from activehof.experiments.tables import PAPER, Table, fmt, fmt_pair, fmt_paper
from activehof.geometry.voxels import VoxelGrid, binary_entropy, voting_probability, voxelize_labels

NAME = "entropy"


@dataclass(frozen=True)
class EntropyConfig:
    views: tuple[int, ...] = option((5, 8, 11), "numbers of consecutive views k",
                                    bounds=COUNT)
    """Numbers k of consecutive views (the paper's 5, 8, 11); the first k of max(views)."""
    step_deg: float = option(5.0, "azimuth between consecutive views, degrees",
                             bounds=Bounds(0.0, low_open=True))
    """Azimuth between consecutive views."""
    elevation_deg: float = option(30.0, "elevation of the views, degrees")
    """Elevation of the ring of views."""
    starts: int = 2
    """Start azimuths per object: 180 deg (behind a shoe, as in the paper's Fig. 3) and then
    evenly around."""
    resolutions: tuple[int, ...] = (40, 80)
    """Voxels per edge of the cube (40: 10 mm, 80: 5 mm voxels)."""
    side_m: float = 0.4
    """Edge of the voxel cube, centred on the object's bounding-box centre."""
    points: int = option(4096, "points per single-view reconstruction", bounds=COUNT)
    """Points per single-view reconstruction."""
    size: int | None = option(None, "image size in pixels (None: the dataset's)",
                              bounds=IMAGE_SIZE)
    """Image size in pixels (None: the dataset's)."""

    def __post_init__(self) -> None:
        if not self.views or min(self.views) < 1:
            raise ValueError(f"entropy: views must be numbers of views >= 1, got {self.views}")
        if not self.resolutions or min(self.resolutions) < 2:
            raise ValueError(f"entropy: resolutions must be >= 2, got {self.resolutions}")


def default_config(quick: bool) -> EntropyConfig:
    """The paper's settings, or CI-size ones (fewer points, one start) for ``--quick``."""
    return EntropyConfig(points=1024, starts=1) if quick else EntropyConfig()


@dataclass(frozen=True)
class EntropyParams:
    """One object and start azimuth."""

    source: ObjectSource
    config: EntropyConfig
    """With its image size resolved."""
    model: str
    model_sha256: str
    device: str
    start_deg: float


@dataclass(frozen=True)
class VoxelSums:
    """Count, sum and sum of squares of voxel entropies (pooled over units afterwards)."""

    n: int
    sum: float
    sumsq: float


@dataclass(frozen=True)
class EntropyStats:
    """The entropy sums of one unit at one resolution and number of views k."""

    resolution: int
    k: int
    grid_mean: float
    """Mean entropy of the whole grid."""
    entire: VoxelSums
    """Over the voxels any of the k reconstructions occupies."""
    visible: VoxelSums
    """Over those of them some view sees."""


@dataclass(frozen=True)
class EntropyResult:
    stats: tuple[EntropyStats, ...]


@functools.lru_cache(maxsize=1)
def reconstruct_views(source: ObjectSource, cfg: EntropyConfig, model: str, device: str,
                      start_deg: float) -> dict:
    """Render k_max consecutive views of one object and reconstruct each on its own.

    Returns {"poses" (K, 4, 4), "images" (K, S, S, 3) masked RGB, "points" [K x (N, 3)],
    "visible" [K x (N,) bool from its own view], "center" (3,)}. The last call is remembered
    per process, so the figure of a unit just computed costs nothing.
    """
    from activehof.capture.camera_sim import SimulatedCamera
    from activehof.geometry.camera import Intrinsics
    from activehof.geometry.visibility import point_visibility
    from activehof.objects.mesh import viewspace_around

    if cfg.size is None:
        raise ValueError("entropy: the image size must be resolved before rendering")
    mesh = source.make_mesh()
    intr = Intrinsics.square(cfg.size)
    space = viewspace_around(mesh, intr)
    k_max = max(cfg.views)
    az = np.radians(start_deg + cfg.step_deg * np.arange(k_max))
    poses = space.poses(space.points_from_angles(az, np.full(k_max, np.radians(
        cfg.elevation_deg))))
    camera = SimulatedCamera(mesh, intr)
    net = predictor(model, device)
    images, points, visible = [], [], []
    for pose in poses:
        obs = camera.capture(pose)
        net.reset()
        net.add(obs)
        p = net.sample(cfg.points, seed=0)
        points.append(p)
        visible.append(point_visibility(p, pose[None], intr)[0])
        images.append(obs.masked_rgb)
    return {"poses": poses, "images": np.stack(images), "points": points, "visible": visible,
            "center": np.asarray(space.center)}


def entropy_maps(recon: dict, k: int, resolution: int, side: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Voting entropy of the first k reconstructions on a cube of ``resolution``^3 voxels.

    Returns (flat ids (M,) of the occupied voxels, their entropy (M,) in bits, visible (M,) bool,
    entropy (D, D, D) of the whole grid).
    """
    grid = VoxelGrid.cube(recon["center"], side, resolution)
    prob = voting_probability(recon["points"][:k], grid)
    h = binary_entropy(prob)
    occupied = np.flatnonzero(prob.ravel() > 0)
    seen = np.zeros(grid.size, dtype=bool)
    for p, vis in zip(recon["points"][:k], recon["visible"][:k], strict=True):
        ids, label = voxelize_labels(p, vis, grid)
        seen[ids[label]] = True
    return occupied, h.ravel()[occupied], seen[occupied], h


def _sums(values: np.ndarray) -> VoxelSums:
    return VoxelSums(int(len(values)), float(values.sum()), float(np.square(values).sum()))


def entropy_unit(params: EntropyParams) -> EntropyResult:
    """One object and start azimuth: pooled-entropy sums for every (resolution, k)."""
    cfg = params.config
    recon = reconstruct_views(params.source, cfg, params.model, params.device,
                              params.start_deg)
    stats = []
    for res in cfg.resolutions:
        for k in cfg.views:
            _, h, vis, whole = entropy_maps(recon, k, res, cfg.side_m)
            stats.append(EntropyStats(res, k, float(whole.mean()), _sums(h), _sums(h[vis])))
    return EntropyResult(tuple(stats))


def _pooled(parts: list[VoxelSums]) -> tuple[float | None, float | None]:
    n = sum(p.n for p in parts)
    if n == 0:
        return None, None
    mean = sum(p.sum for p in parts) / n
    var = max(0.0, sum(p.sumsq for p in parts) / n - mean**2)
    return float(mean), float(np.sqrt(var))


def summarize(results: list, cfg: EntropyConfig) -> dict:
    """Pooled mean/std per (resolution, k) over every unit that succeeded."""
    out = {}
    for res in cfg.resolutions:
        for k in cfg.views:
            rows = [s for r in results if isinstance(r, EntropyResult) for s in r.stats
                    if s.resolution == res and s.k == k]
            entire = _pooled([s.entire for s in rows])
            visible = _pooled([s.visible for s in rows])
            out[f"{res}/{k}"] = {
                "resolution": res, "k": k, "units": len(rows),
                "entire_mean": entire[0], "entire_std": entire[1],
                "visible_mean": visible[0], "visible_std": visible[1],
                "grid_mean": float(np.mean([s.grid_mean for s in rows])) if rows else None}
    return out


def make_table(summary: dict, n_units: int) -> Table:
    rows = []
    for s in summary.values():
        # the paper's (mean, std) of the entire map and of its visible voxels, if it has them
        paper_entire, paper_visible = PAPER["I"].get((s["resolution"], s["k"]), (None, None))
        rows.append([str(s["resolution"]), str(s["k"]),
                     fmt_pair(s["entire_mean"], s["entire_std"], 4, 3),
                     fmt_pair(s["visible_mean"], s["visible_std"], 4, 3),
                     fmt_paper(paper_entire, 4, 2), fmt_paper(paper_visible, 4, 2)])
    return Table("I", "Mean / std of voxel entropy (bits) over the entire reconstruction vs its "
                      "visible voxels",
                 ["Dim.", "# views", "Entire (ours)", "Visible (ours)", "Entire (paper)",
                  "Visible (paper)"], rows,
                 [f"Ours: pooled over the occupied voxels of {n_units} object x start units; "
                  "the paper's small means with large stds suggest it averaged over the whole "
                  "grid (our whole-grid mean of the entire map is in results.json, grid_mean)."])


def findings(summary: dict) -> list[str]:
    pairs = [s for s in summary.values() if s["visible_mean"] is not None]
    lower = sum(s["visible_mean"] < s["entire_mean"] for s in pairs)
    lines = [f"Visible voxels have lower mean entropy than the entire reconstruction in "
             f"{lower} of {len(pairs)} settings (paper: 6 of 6)."]
    for res in sorted({s["resolution"] for s in pairs}):
        means = [s["entire_mean"] for s in pairs if s["resolution"] == res]
        trend = "grows" if means == sorted(means) else "does not grow monotonically"
        lines.append(f"At {res}^3 the entire-object entropy {trend} with k "
                     f"({', '.join(fmt(m, 4) for m in means)}; paper: grows).")
    return lines


def draw_figures(ctx: Context, recon: dict, cfg: EntropyConfig, label: str) -> list[str]:
    """Fig. 3: the input views, and per resolution the entropy maps (entire vs visible)."""
    plt = pyplot()
    names = []
    images = recon["images"]
    fig, axes = plt.subplots(1, len(images), figsize=(1.3 * len(images), 1.6))
    for ax, img, j in zip(np.atleast_1d(axes), images, range(len(images)), strict=True):
        ax.imshow(img)
        ax.set_title(f"{cfg.step_deg * j:.0f}°", fontsize=7)
        ax.axis("off")
    fig.suptitle(f"{label}: consecutive views", fontsize=8)
    save_figure(fig, figure_path(ctx, "entropy_views.png"))
    names.append("entropy_views.png")
    k = max(cfg.views)
    for res in cfg.resolutions:
        ids, h, vis, _ = entropy_maps(recon, k, res, cfg.side_m)
        centers = VoxelGrid.cube(recon["center"], cfg.side_m, res).centers(ids)
        fig = plt.figure(figsize=(9, 4.2))
        for i, (title, sel) in enumerate((("entire reconstruction", np.ones_like(vis)),
                                          ("visible voxels", vis))):
            ax = fig.add_subplot(1, 2, i + 1, projection="3d")
            sc = ax.scatter(*centers[sel].T, c=h[sel], cmap="magma", vmin=0, vmax=1, s=4,
                            depthshade=False)
            ax.set_title(f"{title} ({int(sel.sum())} voxels)", fontsize=9)
            ax.set_box_aspect(np.ptp(centers, axis=0) + 1e-6)
            ax.set_axis_off()
        fig.colorbar(sc, ax=fig.axes, shrink=0.6, label="entropy (bits)")
        fig.suptitle(f"{label}: voting entropy, {res}^3 voxels, k = {k}", fontsize=9)
        name = f"entropy_map_{res}.png"
        save_figure(fig, figure_path(ctx, name))
        names.append(name)
    return names


def run(ctx: Context, cfg: EntropyConfig | None = None) -> dict:
    """Run Experiment 1 into ``ctx.out``; returns the results.json data."""
    cfg = cfg or default_config(ctx.quick)
    dataset = require_data(ctx, "experiment entropy")
    cfg = with_dataset_size(cfg, dataset)
    sources = [s for s, _ in test_objects(ctx, dataset)]
    if not sources:
        raise ValueError(f"{ctx.data} has no test objects for experiment entropy")
    starts = [180.0 + 360.0 * s / ctx.n_seeds(cfg.starts) for s in range(ctx.n_seeds(cfg.starts))]
    sha = model_identity(ctx.model)
    units = [Unit(f"{s.object_id}__a{int(a) % 360:03d}",
                  EntropyParams(s, cfg, ctx.model, sha, ctx.device, a))
             for s in sources for a in starts]
    results = ctx.sweep(entropy_unit, units, "entropy")
    rows = [{"object": u.params.source.object_id, "start_deg": u.params.start_deg,
             "resolution": s.resolution, "k": s.k,
             "entire_mean": s.entire.sum / max(1, s.entire.n), "entire_voxels": s.entire.n,
             "visible_mean": s.visible.sum / max(1, s.visible.n),
             "visible_voxels": s.visible.n, "grid_mean": s.grid_mean}
            for u, r in zip(units, results, strict=True) if isinstance(r, EntropyResult)
            for s in r.stats]
    summary = summarize(results, cfg)
    ok = sum(isinstance(r, EntropyResult) for r in results)
    figures = draw_figures(ctx, reconstruct_views(sources[0], cfg, ctx.model, ctx.device,
                                                  starts[0]),
                           cfg, sources[0].object_id)
    return write_outputs(ctx, NAME, {**asdict(cfg), "starts_deg": starts,
                                     "objects": [s.object_id for s in sources]},
                         rows, summary, [make_table(summary, ok)], findings(summary), figures,
                         failures_of(units, results))
