"""What a point set's surface looks like locally: point spacing and unoriented PCA normals."""

from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import cKDTree

from activehof.geometry.visibility.points import checked_points


def point_spacing(points: np.ndarray, k: int = 4, sample: int = 2048, seed: int = 0) -> float:
    """Typical distance between neighbouring points: median distance to the k-th neighbour.

    points: (N, 3). Estimated on at most ``sample`` query points (a cKDTree over all points).
    """
    p = checked_points(points)
    if len(p) <= k:
        return _extent(p)
    rng = np.random.default_rng(seed)
    query = p if len(p) <= sample else p[rng.choice(len(p), sample, replace=False)]
    dist, _ = cKDTree(p).query(query, k=k + 1)
    return float(np.median(dist[:, k]))


def _extent(p: np.ndarray) -> float:
    return float(np.max(np.ptp(p, axis=0))) or 1.0


def estimate_normals(points: np.ndarray, k: int = 10) -> np.ndarray:
    """Unit normals (N, 3) of a point set from the plane through each point's k neighbours.

    The sign of each normal is arbitrary. PCA over a cKDTree neighbourhood (the point itself
    and its k - 1 nearest neighbours, what Open3D's ``estimate_normals`` does): the normal is
    the eigenvector of the smallest eigenvalue of the neighbourhood's 3x3 covariance.
    """
    p = checked_points(points)
    k = max(3, min(k, len(p)))
    _, idx = cKDTree(p).query(p, k=k, workers=-1)
    return _pca_normals(p, idx.astype(np.int64))


def surface_geometry(p: np.ndarray, k_normals: int = 10, k_spacing: int = 4
                     ) -> tuple[float, np.ndarray]:
    """(spacing, normals (N, 3), any sign) of points (N, 3) from one k-nearest-neighbour
    query: the median distance to the ``k_spacing``-th neighbour, PCA normals of
    ``k_normals``."""
    if len(p) <= k_spacing:
        return _extent(p), estimate_normals(p, k_normals)
    k = min(len(p), max(k_normals, k_spacing + 1))
    dist, idx = cKDTree(p).query(p, k=k, workers=-1)
    normals = _pca_normals(p, np.ascontiguousarray(idx[:, :max(3, k_normals)]))
    return float(np.median(dist[:, k_spacing])), normals


@numba.njit(parallel=True, cache=True)
def _pca_normals(p: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Smallest-eigenvalue eigenvectors (N, 3) of the covariances of p[idx] (idx (N, k))."""
    out = np.empty((len(idx), 3))
    k = idx.shape[1]
    for i in numba.prange(len(idx)):
        mean = np.zeros(3)
        for j in range(k):
            mean += p[idx[i, j]]
        mean /= k
        c = np.zeros((3, 3))
        for j in range(k):
            d = p[idx[i, j]] - mean
            for a in range(3):
                for b in range(3):
                    c[a, b] += d[a] * d[b]
        out[i] = _smallest_eigenvector(c)
    return out


@numba.njit(cache=True)
def _smallest_eigenvector(c: np.ndarray) -> np.ndarray:
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix.

    The eigenvalue in closed form (Smith 1961, trigonometric), then the vector orthogonal to
    the rows of c - lambda I as their largest cross product (Kopp 2008). A degenerate
    neighbourhood (all points on a line, or all equal) gets some unit vector orthogonal to
    its main direction.
    """
    q = (c[0, 0] + c[1, 1] + c[2, 2]) / 3.0
    off = c[0, 1] ** 2 + c[0, 2] ** 2 + c[1, 2] ** 2
    scale = np.sqrt(((c[0, 0] - q) ** 2 + (c[1, 1] - q) ** 2 + (c[2, 2] - q) ** 2
                     + 2.0 * off) / 6.0)
    m = c.copy()
    if scale > 0:
        b = (c - q * np.eye(3)) / scale
        half_det = 0.5 * np.linalg.det(b)
        phi = np.arccos(min(max(half_det, -1.0), 1.0)) / 3.0
        lam = q + 2.0 * scale * np.cos(phi + 2.0 * np.pi / 3.0)
        for a in range(3):
            m[a, a] -= lam
    best, best_norm = np.array([0.0, 0.0, 1.0]), 0.0
    for a, b_ in ((0, 1), (0, 2), (1, 2)):
        v = np.cross(m[a], m[b_])
        norm = np.sqrt(v @ v)
        if norm > best_norm:
            best, best_norm = v, norm
    if best_norm > 1e-12 * max(np.sum(m * m), 1e-300):
        return best / best_norm
    # rank <= 1: any vector orthogonal to the largest row (the line's direction)
    row = m[np.argmax(np.sum(m * m, axis=1))]
    if row @ row == 0.0:
        return best
    axis = np.zeros(3)
    axis[np.argmin(np.abs(row))] = 1.0
    v = np.cross(row, axis)
    unit: np.ndarray = v / np.sqrt(v @ v)
    return unit
