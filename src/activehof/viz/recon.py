"""Figures of reconstructions: input images beside predicted and true point sets."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class ReconstructionRow:
    """One object of the figure."""

    title: str
    images: list[np.ndarray]
    """The K input images, (S, S, 3) uint8 each (masked RGB)."""
    predicted: np.ndarray
    """(N, 3) predicted points, world frame."""
    true: np.ndarray
    """(M, 3) ground-truth surface points, world frame."""
    note: str = ""
    """A line under the title (e.g. the IoU)."""
    reference: str = "true"
    """The label of the reference points (the true surface, or e.g. a visual hull)."""


def _scatter(ax, points: np.ndarray, limits: tuple[np.ndarray, float], color: str,
             max_points: int = 2500) -> None:
    if len(points) > max_points:
        points = points[np.random.default_rng(0).choice(len(points), max_points, replace=False)]
    center, half = limits
    ax.scatter(points[:, 0], points[:, 1], points[:, 2], s=1.0, c=points[:, 2], cmap=color,
               depthshade=False, linewidths=0)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), center, strict=True):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=25, azim=-60)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_zticks([])


def reconstruction_figure(rows: list[ReconstructionRow], path: str | Path) -> None:
    """Write a PNG: one row per object — inputs, prediction, truth (shared axes per row)."""
    from activehof.plotting import pyplot, save_figure

    plt = pyplot()
    n_images = max(len(r.images) for r in rows)
    cols = n_images + 2
    fig = plt.figure(figsize=(1.9 * cols, 2.1 * len(rows)))
    for i, row in enumerate(rows):
        both = np.concatenate([row.true, row.predicted])
        lo, hi = np.percentile(both, 1, axis=0), np.percentile(both, 99, axis=0)
        limits = ((lo + hi) / 2, float(np.max(hi - lo)) / 2 * 1.1)
        for j, image in enumerate(row.images):
            ax = fig.add_subplot(len(rows), cols, i * cols + j + 1)
            ax.imshow(image)
            ax.axis("off")
            if j == 0:
                ax.set_title(f"{row.title}\n{row.note}", fontsize=7, loc="left")
        for j, (points, cmap, label) in enumerate(((row.predicted, "viridis", "predicted"),
                                                   (row.true, "copper", row.reference))):
            ax = fig.add_subplot(len(rows), cols, i * cols + n_images + j + 1, projection="3d")
            _scatter(ax, points, limits, cmap)
            ax.set_title(label, fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)
