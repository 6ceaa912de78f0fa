"""Katz, Tal & Basri 2007, "Direct visibility of point sets": hidden point removal (HPR)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from activehof.geometry.visibility.point_set import PointSet, point_array


def hpr_visibility(points: np.ndarray | PointSet, camera_centers: np.ndarray,
                   gamma: float = 2.0) -> np.ndarray:
    """(V, N) bool: Katz et al. 2007 hidden point removal from each camera centre (V, 3).

    The points are spherically flipped about each centre with radius
    ``R = max ||p - C|| * 10**gamma`` and the visible ones are the vertices of the convex hull
    of the flipped set and C (one Qhull hull per view, through scipy; Open3D's
    ``hidden_point_removal`` computes the same hull with the same library). A larger gamma keeps
    more points (higher recall, lower precision).
    """
    p = point_array(points)
    centers = np.atleast_2d(np.asarray(camera_centers, dtype=np.float64))
    if centers.shape[1] != 3:
        raise ValueError(f"camera_centers must be (V, 3), got {centers.shape}")
    visible = np.zeros((len(centers), len(p)), dtype=bool)
    for v, c in enumerate(centers):
        rel = p - c
        norm = np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), 1e-12)
        radius = float(norm.max()) * 10.0 ** gamma
        flipped = rel + 2.0 * (radius - norm) * rel / norm
        hull = ConvexHull(np.vstack([flipped, np.zeros((1, 3))]))
        idx = hull.vertices[hull.vertices < len(p)]
        visible[v, idx] = True
    return visible
