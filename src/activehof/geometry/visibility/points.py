"""The point arrays every visibility function takes: (N, 3), finite, float64."""

from __future__ import annotations

import numpy as np


def checked_points(points: np.ndarray) -> np.ndarray:
    """``points`` as a float64 (N, 3) array with N >= 1 and no NaN or inf (ValueError else)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"points must have shape (N, 3) with N >= 1, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points contain NaN or inf; drop those points first")
    return p
