"""Reconstruction quality of a Multi-HOF model on a dataset split, for every number of views k.

Per test object the views are shuffled once, deterministically from (seed, object id), and the
first k are used for each k, so the view sets are nested. Each view goes through
:meth:`Predictor.add` exactly like a planner's observation. Metrics per object and k: voxel IoU
(``activehof.geometry.voxels.occupancy_iou``, 32^3 over the true points' bounding cube),
Chamfer-L1/L2 and F-score@1% of the true bounding-box diagonal (:mod:`activehof.model.metrics`).

Finite point sets keep these metrics below their ideal values even for a perfect
reconstruction, so every evaluation also scores a second, independent sample of each true
surface (``ceiling``): the best any reconstruction can score with this many points.
"""

from __future__ import annotations

import csv
import io
import zlib
from pathlib import Path

import numpy as np
from tqdm import tqdm

from activehof.capture.sensor import Observation
from activehof.data.store import Dataset
from activehof.geometry.voxels import occupancy_iou
from activehof.io import atomic_write_bytes, atomic_write_json
from activehof.model.metrics import point_metrics
from activehof.model.network import MultiHOF
from activehof.model.predictor import Predictor
from activehof.objects.mesh import load_mesh, sample_surface
from activehof.reconstruction.depth_fusion import (
    SILHOUETTES,
    DepthFusionConfig,
    fuse_points,
    predicted_draws,
)

METRICS = ("iou", "chamfer_l1", "chamfer_l2", "fscore")


def parse_views(spec: str) -> list[int]:
    """``"1..11"``, ``"1,2,4"`` or ``"3"`` -> sorted list of k >= 1."""
    ranges: list[tuple[int, int]] = []
    try:
        for part in spec.split(","):
            lo, dots, hi = part.partition("..")
            ranges.append((int(lo), int(hi) if dots else int(lo)))
    except ValueError as exc:
        raise ValueError(f"cannot read --views {spec!r}: use e.g. 1..11 or 1,2,4") from exc
    for first, last in ranges:
        if last < first:
            raise ValueError(f"--views {spec!r}: the range {first}..{last} is empty; write the "
                             f"smaller number first ({last}..{first})")
    ks = {k for first, last in ranges for k in range(first, last + 1)}
    if not ks or min(ks) < 1:
        raise ValueError(f"--views {spec!r} must name numbers of views >= 1")
    return sorted(ks)


def view_order(object_id: str, n_views: int, seed: int) -> np.ndarray:
    """The deterministic order in which an object's views are fed (first k for each k)."""
    return np.random.default_rng([seed, zlib.crc32(object_id.encode())]).permutation(n_views)


CORRECTIONS: dict[str, DepthFusionConfig | None] = {
    "none": None, "hull": SILHOUETTES, "depth": DepthFusionConfig()}
"""How a prediction may be corrected by the views it came from: not at all; by the masks
(the predicted points inside every silhouette, what ``active-hof-hull`` plans on); by the depth
(the measured points plus the predicted points no image shows to be empty). Both drop the
points below the table."""

CORRECTION_LABELS = {"none": "RGB", "hull": "RGB + hull", "depth": "RGB-D"}
"""How figures name the source of a reconstruction with each correction."""


def _correction(name: str) -> DepthFusionConfig | None:
    if name not in CORRECTIONS:
        raise ValueError(f"unknown correction {name!r}; choose one of {', '.join(CORRECTIONS)}")
    return CORRECTIONS[name]


def reconstruct_object(predictor: Predictor, dataset: Dataset, object_id: str, ks: list[int],
                       n_points: int | None = None, seed: int = 0, correction: str = "none"
                       ) -> tuple[dict[int, np.ndarray], np.ndarray, list[int]]:
    """Reconstruct one object from its first k views (in :func:`view_order`) for every k.

    Returns ({k: predicted points (N, 3)}, true points (M, 3), the view indices fed in order).
    N defaults to M. ``correction`` (one of :data:`CORRECTIONS`) corrects each prediction with
    the views fed so far (:func:`activehof.reconstruction.depth_fusion.fuse_points`). Raises
    ValueError if the object has fewer views than max(ks).
    """
    fusion = _correction(correction)
    views = dataset.views(object_id)
    if max(ks) > len(views):
        raise ValueError(f"object {object_id} has {len(views)} views, fewer than k = {max(ks)}")
    true, _ = dataset.points(object_id)
    order = [int(v) for v in view_order(object_id, len(views), seed)[:max(ks)]]
    predictor.reset()
    preds, seen = {}, []
    for i, v in enumerate(order):
        seen.append(Observation(views.rgb[v], views.mask[v], views.depth[v],
                                dataset.intrinsics, views.camera_to_world[v]))
        predictor.add(seen[-1])
        if i + 1 in ks:
            n = n_points or len(true)
            if fusion is not None:
                predicted = predictor.sample(predicted_draws(n, fusion), seed=seed)
                preds[i + 1] = fuse_points(predicted, seen, n, seed, fusion)
            else:
                preds[i + 1] = predictor.sample(n, seed=seed)
    return preds, true, order


def evaluate_object(predictor: Predictor, dataset: Dataset, object_id: str, ks: list[int],
                    n_points: int | None = None, seed: int = 0, iou_resolution: int = 32,
                    correction: str = "none") -> list[dict]:
    """Metric rows (object, k, IoU, Chamfer-L1/L2, F-score, precision, recall, tau) per k."""
    preds, true, _ = reconstruct_object(predictor, dataset, object_id, ks, n_points, seed,
                                        correction)
    return [{"object": object_id, "k": k, **reconstruction_metrics(pred, true, iou_resolution)}
            for k, pred in preds.items()]


def ceiling_metrics(dataset: Dataset, object_id: str, n_points: int | None = None,
                    seed: int = 0, iou_resolution: int = 32) -> dict[str, float]:
    """The metrics of a perfect reconstruction of one object: a fresh sample of its true
    surface (the dataset's mesh; as many points as the prediction) against its true points."""
    true, _ = dataset.points(object_id)
    mesh = load_mesh(dataset.mesh_path(object_id))
    again, _ = sample_surface(mesh, n_points or len(true),
                              seed=zlib.crc32(f"ceiling/{seed}/{object_id}".encode()))
    return reconstruction_metrics(again, true, iou_resolution)


def reconstruction_metrics(pred: np.ndarray, true: np.ndarray, iou_resolution: int = 32
                           ) -> dict[str, float]:
    """IoU (voxels over the true points' bounding cube), Chamfer-L1/L2, F-score@1 % (with its
    precision, recall and threshold tau) of predicted points (N, 3) against true ones (M, 3)."""
    m = point_metrics(pred, true)
    return {"iou": occupancy_iou(pred, true, iou_resolution), "chamfer_l1": m.chamfer_l1,
            "chamfer_l2": m.chamfer_l2, "fscore": m.fscore, "precision": m.precision,
            "recall": m.recall, "tau": m.tau}


def evaluate_recon(model: MultiHOF, dataset: Dataset, ks: list[int], split: str = "test",
                   n_points: int | None = None, seed: int = 0, iou_resolution: int = 32,
                   progress: bool = True, correction: str = "none") -> dict:
    """Evaluate on every object of ``split``; returns {"rows": [...], "per_k": {k: summary}}.

    n_points: predicted points per reconstruction (default: as many as the true points).
    correction: how each prediction is corrected by its views (:data:`CORRECTIONS`).
    Each row: object id, k, and the metrics of :data:`METRICS` (+ precision, recall, tau).
    per_k[k]: mean of each metric, its std (``<metric>_std``) and the object count ``n``;
    ``ceiling``: the same summary for a perfect reconstruction (:func:`ceiling_metrics`).
    """
    _correction(correction)
    ids = dataset.object_ids(split)
    if not ids:
        raise ValueError(f"{dataset.root} has no objects in split {split!r}")
    predictor = Predictor(model)
    rows, perfect = [], []
    for oid in tqdm(ids, desc=f"eval {split}", disable=not progress, leave=False):
        rows += evaluate_object(predictor, dataset, oid, ks, n_points, seed, iou_resolution,
                                correction)
        perfect.append(ceiling_metrics(dataset, oid, n_points, seed, iou_resolution))
    per_k = {k: _summary([r for r in rows if r["k"] == k]) for k in ks}
    return {"split": split, "views": ks, "seed": seed, "correction": correction,
            "objects": len(ids),
            "rows": rows, "per_k": per_k, "ceiling": _summary(perfect)}


def _summary(rows: list[dict]) -> dict:
    """Mean and std of each metric of :data:`METRICS` over rows, and their count ``n``."""
    summary: dict = {"n": len(rows)}
    for name in METRICS:
        vals = np.array([r[name] for r in rows])
        summary[name], summary[f"{name}_std"] = float(vals.mean()), float(vals.std())
    return summary


def markdown_table(result: dict) -> str:
    """The per-k summary as a Markdown table (mean / std), the ceiling as its last row."""
    lines = ["| k | IoU | Chamfer-L1 (mm) | Chamfer-L2 (mm²) | F-score@1% |",
             "|---|---|---|---|---|"]
    rows = list(result["per_k"].items())
    if "ceiling" in result:
        rows.append(("ceiling (true surface resampled)", result["ceiling"]))
    for k, s in rows:
        lines.append(f"| {k} | {s['iou']:.3f} / {s['iou_std']:.3f} "
                     f"| {1e3 * s['chamfer_l1']:.2f} / {1e3 * s['chamfer_l1_std']:.2f} "
                     f"| {1e6 * s['chamfer_l2']:.2f} / {1e6 * s['chamfer_l2_std']:.2f} "
                     f"| {s['fscore']:.3f} / {s['fscore_std']:.3f} |")
    return "\n".join(lines) + "\n"


def write_report(result: dict, out: str | Path) -> None:
    """OUT/per_object.csv, OUT/summary.json (per_k and settings) and OUT/summary.md."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fields = ["object", "k", *METRICS, "precision", "recall", "tau"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(result["rows"])
    atomic_write_bytes(out / "per_object.csv", buf.getvalue().encode())
    atomic_write_json(out / "summary.json", {k: v for k, v in result.items() if k != "rows"})
    atomic_write_bytes(out / "summary.md", markdown_table(result).encode())

