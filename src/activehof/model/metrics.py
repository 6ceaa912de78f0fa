"""Reconstruction metrics on point sets (numpy): Chamfer-L1/L2 and F-score.

Conventions (stated in docs/model.md and every report):

* Chamfer-L1 = (mean_a min_b |a - b| + mean_b min_a |a - b|) / 2, in metres;
* Chamfer-L2 = (mean_a min_b |a - b|^2 + mean_b min_a |a - b|^2) / 2, in square metres;
* F-score@tau = 2 P R / (P + R), P = fraction of predicted points within tau of the true set,
  R = fraction of true points within tau of the prediction; by default tau is 1% of the
  diagonal of the true points' bounding box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def _check(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"{name} must be a non-empty (N, 3) array, got shape {points.shape}")
    return points


def nearest_distances(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance of each pred point to the true set (N,), of each true point to pred (M,))."""
    pred, true = _check(pred, "pred"), _check(true, "true")
    return cKDTree(true).query(pred)[0], cKDTree(pred).query(true)[0]


@dataclass
class PointMetrics:
    chamfer_l1: float
    """Metres."""
    chamfer_l2: float
    """Square metres."""
    fscore: float
    """In [0, 1], at threshold ``tau``."""
    precision: float
    recall: float
    tau: float
    """Distance threshold of the F-score, metres."""


def fscore_threshold(true: np.ndarray, fraction: float = 0.01) -> float:
    """``fraction`` of the diagonal of the bounding box of the true points (N, 3)."""
    true = _check(true, "true")
    return float(fraction * np.linalg.norm(true.max(0) - true.min(0)))


def point_metrics(pred: np.ndarray, true: np.ndarray, tau: float | None = None) -> PointMetrics:
    """Chamfer-L1, Chamfer-L2 and F-score between pred (N, 3) and true (M, 3) point sets.

    tau: F-score threshold in metres; default 1% of the true bounding-box diagonal.
    """
    d_pred, d_true = nearest_distances(pred, true)
    if tau is None:
        tau = fscore_threshold(true)
    precision = float(np.mean(d_pred <= tau))
    recall = float(np.mean(d_true <= tau))
    f = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    return PointMetrics(
        chamfer_l1=float((d_pred.mean() + d_true.mean()) / 2),
        chamfer_l2=float((np.square(d_pred).mean() + np.square(d_true).mean()) / 2),
        fscore=f, precision=precision, recall=recall, tau=float(tau))
