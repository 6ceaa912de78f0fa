"""Signing unoriented normals outwards by a vote of views all around the points."""

from __future__ import annotations

import numpy as np

from activehof.geometry.camera import look_at
from activehof.geometry.visibility.points import checked_points
from activehof.geometry.visibility.splat import FastVisibilityConfig, splat

# Views of the orientation vote: a Fibonacci sphere this many bounding radii from the points.
_ORIENT_VIEWS, _ORIENT_DISTANCE = 64, 3.0


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) near-uniform unit vectors (a Fibonacci lattice over the whole sphere)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    az = np.pi * (3.0 - np.sqrt(5.0)) * np.arange(n)
    rho = np.sqrt(1.0 - z * z)
    return np.stack([rho * np.cos(az), rho * np.sin(az), z], axis=1)


def orient_normals(points: np.ndarray, normals: np.ndarray, spacing: float,
                   config: FastVisibilityConfig | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Sign unoriented normals (N, 3) outwards by a vote of views all around the points.

    64 cameras on a Fibonacci sphere 3 bounding radii from the points' centre splat the points
    (as :func:`fast_visibility`, without an image border). Each normal gets the sign of the
    |cos|-weighted vote of the views that keep its point: views that see a point really see it
    head-on, while the views that wrongly keep a back face (just behind a silhouette) graze it.
    Returns (oriented normals (N, 3), sure (N,) bool: the vote is at least
    ``orient_confidence`` one-sided; a thin sheet seen from both sides is not). Points that no
    view keeps are not sure. The result does not depend on which views are scored later, so a
    single view is culled as well as a batch.
    """
    cfg = config or FastVisibilityConfig()
    p, n = checked_points(points), checked_points(normals)
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    radius = max(float(np.linalg.norm(p - centre, axis=1).max()), spacing)
    eyes = centre + _ORIENT_DISTANCE * radius * fibonacci_sphere(_ORIENT_VIEWS)
    poses = look_at(eyes, centre)
    unbounded = np.array([-np.inf, np.inf, -np.inf, np.inf])
    visible, cos = splat(p, n, poses, unbounded, spacing, cfg, np.zeros(len(p), np.bool_))
    w = visible.astype(np.float32)
    vote = (w * cos).sum(0) / np.maximum((w * np.abs(cos)).sum(0), 1e-12)
    sure = np.abs(vote) >= cfg.orient_confidence
    oriented: np.ndarray = np.where((vote < 0)[:, None], -n, n)
    return oriented, sure
