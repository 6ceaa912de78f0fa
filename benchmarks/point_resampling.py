"""Does resampling the predicted points raise the F-score? (Measured, not adopted.)

F-score@1 % at k = 4 is 0.525 on the procedural test split, both precision and recall about
0.5. This asks whether a post-process of the network's points, with no retraining, moves it:
oversample the prediction 2-4x and keep n points by

* ``knn``: the n with the smallest mean distance to their 8 nearest neighbours (statistical
  outlier removal: drops the stray points between surfaces);
* ``even``: n drawn with weights 1 / (points in their cell of a 64-per-diagonal grid), so that
  dense clusters of f_theta's images thin out and sparse parts keep their points;
* ``knn+even``: ``knn`` to 2n, then ``even`` to n;

against ``plain`` (n points of the prediction, what ``eval recon`` scores), on the first k
views of every ``--every``-th test object, n = the true points' count.

    python benchmarks/point_resampling.py --data data/real-dev
    python benchmarks/point_resampling.py --data data/procedural --every 4

Prints a table and, last, one JSON line.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from determinism import cpu_model  # benchmarks/determinism.py, beside this one
from scipy.spatial import cKDTree

from activehof.data.store import Dataset
from activehof.model.evaluate import reconstruct_object, reconstruction_metrics
from activehof.model.predictor import Predictor, load_predictor

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("iou", "fscore", "precision", "recall", "chamfer_l1")


def nearest_kept(points: np.ndarray, n: int, neighbours: int = 8) -> np.ndarray:
    """The n points with the smallest mean distance to their nearest neighbours."""
    distances = cKDTree(points).query(points, neighbours + 1)[0][:, 1:].mean(1)
    return points[np.argsort(distances)[:n]]


def evened(points: np.ndarray, n: int, rng: np.random.Generator, cells: int = 64) -> np.ndarray:
    """n points drawn without replacement, each weighted by 1 / the points in its grid cell."""
    size = np.linalg.norm(np.ptp(points, axis=0)) / cells
    keys = np.floor((points - points.min(0)) / size).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    weights = 1.0 / counts[inverse.ravel()]
    return points[rng.choice(len(points), n, replace=False, p=weights / weights.sum())]


def variants(predictor: Predictor, n: int, plain: np.ndarray
             ) -> dict[str, Callable[[], np.ndarray]]:
    """Each resampling of the current prediction to n points (seeded)."""
    rng = np.random.default_rng(0)
    return {
        "plain": lambda: plain,
        "knn (2x)": lambda: nearest_kept(predictor.sample(2 * n, seed=1), n),
        "knn (4x)": lambda: nearest_kept(predictor.sample(4 * n, seed=1), n),
        "even (4x)": lambda: evened(predictor.sample(4 * n, seed=1), n, rng),
        "knn+even (4x)": lambda: evened(nearest_kept(predictor.sample(4 * n, seed=1), 2 * n),
                                        n, rng),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=ROOT / "data" / "real-dev")
    parser.add_argument("--model", default="default")
    parser.add_argument("--k", type=int, default=4, help="views fed (4)")
    parser.add_argument("--every", type=int, default=1, help="every N-th test object (1)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (2)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dataset = Dataset(args.data)
    predictor = load_predictor(args.model, device="cpu")
    scores: dict[str, list[list[float]]] = {}
    for object_id in dataset.object_ids("test")[::args.every]:
        preds, true, _ = reconstruct_object(predictor, dataset, object_id, [args.k])
        for name, make in variants(predictor, len(true), preds[args.k]).items():
            metrics = reconstruction_metrics(make(), true)
            scores.setdefault(name, []).append([metrics[m] for m in METRICS])
    means = {name: dict(zip(METRICS, np.mean(rows, axis=0).round(4).tolist(), strict=True))
             for name, rows in scores.items()}
    print(f"CPU: {cpu_model()}; {args.data}, {len(scores['plain'])} test objects, k = {args.k}")
    print("| points | IoU | F-score@1 % | precision | recall | Chamfer-L1 (mm) |")
    print("|---|---|---|---|---|---|")
    for name, m in means.items():
        print(f"| {name} | {m['iou']:.3f} | {m['fscore']:.3f} | {m['precision']:.3f} | "
              f"{m['recall']:.3f} | {1e3 * m['chamfer_l1']:.2f} |")
    print(json.dumps({"data": str(args.data), "k": args.k, "objects": len(scores["plain"]),
                      "cpu": cpu_model(), "means": means}))


if __name__ == "__main__":
    main()
