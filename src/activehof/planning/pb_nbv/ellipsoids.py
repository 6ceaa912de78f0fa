"""PB-NBV's ellipsoids: minimum-volume enclosing ellipsoids and their image through a camera.

An ellipsoid is ``{x : (x - c)^T A (x - c) <= 1}`` with a symmetric positive-definite ``A``
(semi-axes: 1 / sqrt of A's eigenvalues). As a quadric it is the 4x4 matrix
``Q = [[A, -A c], [-(A c)^T, c^T A c - 1]]`` (``X^T Q X <= 0`` inside, X = [x, 1]); its image
through a camera matrix P (3x4) is the conic C with dual ``C* = P Q* P^T``, ``Q* = Q^-1``
(Hartley & Zisserman, section 8.3), which PB-NBV uses to measure how much of the image an
ellipsoid fills without casting rays.

The minimum-volume enclosing ellipsoid (MVEE) is Khachiyan's barycentric coordinate ascent
(Todd & Yildirim 2007), run on the points' convex hull vertices (the MVEE depends on those only);
PB-NBV uses CGAL's Gaertner-Schoenherr solver for the same ellipsoid.

Shapes: N points, d = 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from activehof.geometry.camera import Intrinsics, world_to_camera


@dataclass(frozen=True)
class Ellipsoid:
    """``{x : (x - center)^T shape (x - center) <= 1}``."""

    center: np.ndarray
    """(3,) world centre, metres."""
    shape: np.ndarray
    """(3, 3) symmetric positive-definite matrix A."""

    @property
    def semi_axes(self) -> np.ndarray:
        """(3,) semi-axis lengths, ascending."""
        values: np.ndarray = 1.0 / np.sqrt(np.linalg.eigvalsh(self.shape))[::-1]
        return values

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """(N,) bool: the points (N, 3) lie inside (or within ``tol`` of the boundary)."""
        d = np.asarray(points, float) - self.center
        inside: np.ndarray = np.einsum("ni,ij,nj->n", d, self.shape, d) <= 1.0 + tol
        return inside

    def quadric(self) -> np.ndarray:
        """(4, 4) the point quadric Q (negative inside)."""
        a, c = self.shape, self.center
        q = np.empty((4, 4))
        q[:3, :3] = a
        q[:3, 3] = q[3, :3] = -a @ c
        q[3, 3] = float(c @ a @ c) - 1.0
        return q


def mvee(points: np.ndarray, tol: float = 2e-3, max_iter: int = 1000) -> Ellipsoid:
    """The minimum-volume ellipsoid enclosing the points (N, 3), N >= 4 not all coplanar.

    Khachiyan's algorithm until its step is below ``tol`` (2e-3: within about 0.5 % of the
    optimal volume on voxel clusters, 5x faster than 1e-5); the result is scaled up by the
    largest remaining excess so that every point lies inside (an approximate MVEE stops just
    short).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 4:
        raise ValueError(f"mvee needs (N, 3) points with N >= 4, got shape {p.shape}")
    try:
        p = p[ConvexHull(p).vertices]
    except QhullError as exc:
        raise ValueError("mvee: the points are coplanar (no enclosing ellipsoid has volume); "
                         "pass voxel corners, not centres") from exc
    n, d = p.shape
    q = np.hstack([p, np.ones((n, 1))]).T  # (d + 1, n) lifted points
    u = np.full(n, 1.0 / n)
    for _ in range(max_iter):
        x = (q * u) @ q.T
        m = np.einsum("in,ij,jn->n", q, np.linalg.inv(x), q)
        j = int(np.argmax(m))
        step = (m[j] - d - 1.0) / ((d + 1.0) * (m[j] - 1.0))
        if step <= tol:
            break
        u *= 1.0 - step
        u[j] += step
    center = p.T @ u
    cov = (p.T * u) @ p - np.outer(center, center)
    shape = np.linalg.inv(cov) / d
    shape = (shape + shape.T) / 2
    diff = p - center
    excess = float(np.einsum("ni,ij,nj->n", diff, shape, diff).max())
    return Ellipsoid(center, shape / max(excess, 1.0))


def camera_matrix(camera_to_world: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(3, 4) P = K [R | t] of a camera pose (4, 4); pixels with centres at integer + 0.5."""
    projection: np.ndarray = intrinsics.matrix @ world_to_camera(camera_to_world)[:3]
    return projection


def image_conic(ellipsoid: Ellipsoid, camera_to_world: np.ndarray, intrinsics: Intrinsics
                ) -> np.ndarray | None:
    """(3, 3) conic C of the ellipsoid's outline in the image, signed so that pixels
    ``x = [u, v, 1]`` inside the outline have ``x^T C x <= 0``; None unless the whole ellipsoid
    lies in front of the camera (then the outline is an ellipse)."""
    pose = np.asarray(camera_to_world, dtype=np.float64)
    axis = pose[:3, 2]
    depth = float(axis @ (ellipsoid.center - pose[:3, 3]))
    reach = float(np.sqrt(axis @ np.linalg.inv(ellipsoid.shape) @ axis))
    if depth - reach <= 0:
        return None
    p = camera_matrix(pose, intrinsics)
    dual = p @ np.linalg.inv(ellipsoid.quadric()) @ p.T
    conic = np.linalg.inv((dual + dual.T) / 2)
    centre = p @ np.append(ellipsoid.center, 1.0)  # the centre's image lies inside the outline
    if float(centre @ conic @ centre) > 0:
        conic = -conic
    out: np.ndarray = conic
    return out


def pixel_grid(intrinsics: Intrinsics) -> np.ndarray:
    """(H * W, 3) homogeneous pixel centres [u + 0.5, v + 0.5, 1], row by row."""
    v, u = np.mgrid[0:intrinsics.height, 0:intrinsics.width]
    grid: np.ndarray = np.stack([u.ravel() + 0.5, v.ravel() + 0.5,
                                 np.ones(u.size)], axis=1)
    return grid


def projected_pixels(ellipsoid: Ellipsoid, camera_to_world: np.ndarray,
                     intrinsics: Intrinsics, pixels: np.ndarray | None = None) -> int:
    """Pixels of the image whose centres the ellipsoid's outline holds (PB-NBV's L).

    A camera inside the ellipsoid sees it everywhere (the whole image); an ellipsoid that
    reaches behind the camera without holding it counts only if its centre is in front, then as
    the whole image (it fills the view). pixels: :func:`pixel_grid` of ``intrinsics`` (reused
    over many calls).
    """
    pose = np.asarray(camera_to_world, dtype=np.float64)
    total = intrinsics.width * intrinsics.height
    if bool(ellipsoid.contains(pose[:3, 3][None])[0]):
        return total
    conic = image_conic(ellipsoid, pose, intrinsics)
    if conic is None:
        in_front = float(pose[:3, 2] @ (ellipsoid.center - pose[:3, 3])) > 0
        return total if in_front else 0
    grid = pixel_grid(intrinsics) if pixels is None else pixels
    return int(np.count_nonzero(np.einsum("ni,ij,nj->n", grid, conic, grid) <= 0))
