"""Which points of a point set each camera sees: exact, Katz HPR, and fast batched z-buffer.

* :func:`exact_visibility` casts a ray from each camera centre to each point of a mesh's
  surface (the reference: needs the true mesh).
* :func:`hpr_visibility` is Katz, Tal & Basri 2007, "Direct visibility of point sets" (the
  paper's choice): points only, one convex hull per view.
* :func:`fast_visibility` splats all points into a small depth buffer of every candidate view
  at once and keeps the points near the front depth: points only, one compiled (numba) kernel
  parallel over the views.

Every function returns a (V, N) boolean mask: V cameras (4x4 ``camera_to_world`` poses or
centres), N points (N, 3) in the world frame (docs/conventions.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, cKDTree

from activehof.geometry.camera import Cameras, Intrinsics, as_poses, look_at, world_to_camera
from activehof.geometry.raycast import MeshRaycaster

# Rays per raycaster call: 4M rays are 96 MB of float32 origins and directions.
_RAY_CHUNK = 1 << 22
# Default exact-visibility tolerance, as a fraction of the mesh's bounding-box diagonal.
_EXACT_TOL_FRACTION = 1e-3


def _as_points(points: np.ndarray | PointSet) -> np.ndarray:
    if isinstance(points, PointSet):
        return points.points
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"points must have shape (N, 3) with N >= 1, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points contain NaN or inf; drop those points first")
    return p


def exact_visibility(raycaster: MeshRaycaster, points: np.ndarray | PointSet,
                     camera_to_world: np.ndarray, intrinsics: Intrinsics | None = None,
                     tol: float | None = None) -> np.ndarray:
    """(V, N) bool: the ray from each camera centre to each surface point reaches it unblocked.

    points: (N, 3) on the raycaster's mesh surface (e.g. ``sample_surface``). A point is visible
    when the first hit along its ray lies no nearer than ``tol`` before it (a ray that misses, by
    grazing an edge, counts as unblocked). ``tol`` defaults to 1e-3 of the mesh's bounding-box
    diagonal. With ``intrinsics`` the point must also project inside the image. All V * N rays
    go through the scene in chunks of 4M rays.
    """
    p = _as_points(points)
    poses = as_poses(camera_to_world)
    if tol is None:
        tol = _EXACT_TOL_FRACTION * float(np.linalg.norm(np.ptp(raycaster.mesh.vertices, axis=0)))
    centers = poses[:, :3, 3]
    origins = np.repeat(centers, len(p), axis=0)
    offsets = np.tile(p, (len(poses), 1)) - origins
    dist = np.linalg.norm(offsets, axis=1)
    if np.any(dist <= tol):
        raise ValueError("a camera centre lies on a point (within tol); move the camera away")
    dirs = offsets / dist[:, None]
    t_hit = np.concatenate([raycaster.first_hit_distance(origins[i:i + _RAY_CHUNK],
                                                         dirs[i:i + _RAY_CHUNK])
                            for i in range(0, len(dirs), _RAY_CHUNK)])
    visible: NDArray[np.bool_] = (t_hit >= dist - tol).reshape(len(poses), len(p))
    if intrinsics is not None:
        visible &= Cameras(intrinsics, poses).sees(p)
    return visible


def hpr_visibility(points: np.ndarray | PointSet, camera_centers: np.ndarray,
                   gamma: float = 2.0) -> np.ndarray:
    """(V, N) bool: Katz et al. 2007 hidden point removal from each camera centre (V, 3).

    The points are spherically flipped about each centre with radius
    ``R = max ||p - C|| * 10**gamma`` and the visible ones are the vertices of the convex hull
    of the flipped set and C (one Qhull hull per view, through scipy; Open3D's
    ``hidden_point_removal`` computes the same hull with the same library). A larger gamma keeps
    more points (higher recall, lower precision).
    """
    p = _as_points(points)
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


def point_spacing(points: np.ndarray, k: int = 4, sample: int = 2048, seed: int = 0) -> float:
    """Typical distance between neighbouring points: median distance to the k-th neighbour.

    points: (N, 3). Estimated on at most ``sample`` query points (a cKDTree over all points).
    """
    p = _as_points(points)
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
    p = _as_points(points)
    k = max(3, min(k, len(p)))
    _, idx = cKDTree(p).query(p, k=k, workers=-1)
    return _pca_normals(p, idx.astype(np.int64))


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


@dataclass(frozen=True)
class FastVisibilityConfig:
    """Settings of :func:`fast_visibility`; lengths are in units of the point spacing s."""

    pixel: float = 0.6
    """Depth-buffer pixel size at the view's mean depth, in units of s (sets the resolution)."""
    radius: int = 1
    """Splat radius in pixels: each point covers a (2 radius + 1)^2 square of the buffer."""
    depth_tol: float = 1.0
    """Depth tolerance behind the front surface, in units of s."""
    slope: float = 1.0
    """Extra tolerance per unit tan(angle between normal and ray) times the splat half-width:
    a surface seen at a grazing angle recedes across one splat, so its own points lie deeper
    than the splat's minimum depth."""
    max_tol: float = 8.0
    """Upper bound on the total depth tolerance, in units of s."""
    orient: bool = True
    """Cull back faces, with normals oriented by :func:`orient_normals`."""
    orient_confidence: float = 0.5
    """Cull only points whose vote is at least this one-sided (|mean sign| in [0, 1])."""
    max_resolution: int = 256
    """Largest buffer side in pixels (caps memory: side^2 float32 per view and thread)."""


# Views of the orientation vote: a Fibonacci sphere this many bounding radii from the points.
_ORIENT_VIEWS, _ORIENT_DISTANCE = 64, 3.0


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


class PointSet:
    """Points (N, 3) carrying what the fast visibility derives from them, computed once: the
    point spacing and normals (:func:`surface_geometry`) and their orientation by a vote of
    views (:func:`orient_normals`, per spacing and settings). A planner scores its past,
    reference and candidate views of one prediction in separate calls: wrapping the prediction
    once makes those calls share the work. Plain arrays work everywhere too (without sharing).
    """

    def __init__(self, points: np.ndarray):
        self.points = _as_points(points)
        self._geometry: tuple[float, np.ndarray] | None = None
        self._oriented: dict[tuple[float, ...], tuple[np.ndarray, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.points)

    def geometry(self) -> tuple[float, np.ndarray]:
        """(spacing, normals (N, 3), any sign)."""
        if self._geometry is None:
            self._geometry = surface_geometry(self.points)
        return self._geometry

    def oriented(self, spacing: float, config: FastVisibilityConfig
                 ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`orient_normals` of the own normals for ``spacing`` and ``config``."""
        key = (spacing, config.pixel, config.radius, config.depth_tol, config.slope,
               config.max_tol, config.max_resolution, config.orient_confidence)
        if key not in self._oriented:
            self._oriented[key] = orient_normals(self.points, self.geometry()[1], spacing,
                                                 config)
        return self._oriented[key]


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
    p, n = _as_points(points), _as_points(normals)
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    radius = max(float(np.linalg.norm(p - centre, axis=1).max()), spacing)
    eyes = centre + _ORIENT_DISTANCE * radius * fibonacci_sphere(_ORIENT_VIEWS)
    poses = look_at(eyes, centre)
    unbounded = np.array([-np.inf, np.inf, -np.inf, np.inf])
    visible, cos = _splat(p, n, poses, unbounded, spacing, cfg, np.zeros(len(p), np.bool_))
    w = visible.astype(np.float32)
    vote = (w * cos).sum(0) / np.maximum((w * np.abs(cos)).sum(0), 1e-12)
    sure = np.abs(vote) >= cfg.orient_confidence
    oriented: np.ndarray = np.where((vote < 0)[:, None], -n, n)
    return oriented, sure


def fast_visibility(points: np.ndarray | PointSet, camera_to_world: np.ndarray,
                    intrinsics: Intrinsics,
                    config: FastVisibilityConfig | None = None, spacing: float | None = None,
                    normals: np.ndarray | None = None, **overrides: Any) -> np.ndarray:
    """(V, N) bool visibility of a point set from all V cameras in one batched z-buffer pass.

    points: (N, 3) world; camera_to_world: (V, 4, 4). A compiled kernel (numba, parallel over
    the views) projects every point into every camera. Per view, a square depth buffer over the
    points' projected extent inside the image, with pixels ``pixel * spacing`` wide at the
    view's mean depth, takes the nearest depth per pixel (scatter-min) and is eroded by a
    (2 radius + 1)^2 min filter, which is the same as splatting every point as a square of that
    size. A point is visible when it projects inside the image and its depth is within the
    tolerance of the buffer at its pixel; the tolerance grows at grazing angles (``slope``).
    With ``orient`` the normals are signed by :func:`orient_normals` (a vote of 64 views all
    around the points, so the answer for one view does not depend on the other views of the
    call) and the points whose normal faces away from the camera are hidden.

    spacing: the point spacing s in metres; normals: (N, 3), any sign. By default both come
    from one 10-nearest-neighbour query (median 4th-neighbour distance; PCA normals). Pass a
    :class:`PointSet` to compute the geometry and the orientation once for several calls on
    the same points. ``overrides`` replace fields of ``config``.
    """
    cfg = dataclasses.replace(config or FastVisibilityConfig(), **overrides)
    if cfg.pixel <= 0 or cfg.radius < 0 or cfg.max_resolution < 2:
        raise ValueError(f"fast_visibility needs pixel > 0, radius >= 0 and max_resolution >= 2, "
                         f"got {cfg.pixel}, {cfg.radius}, {cfg.max_resolution}")
    pset = points if isinstance(points, PointSet) else PointSet(points)
    p = pset.points
    poses = as_poses(camera_to_world)
    own = normals is None
    if spacing is None or normals is None:
        s, n = pset.geometry()
    s = s if spacing is None else float(spacing)
    n = n if normals is None else _as_points(normals)
    if n.shape != p.shape:
        raise ValueError(f"normals must match points {p.shape}, got {n.shape}")
    if not s > 0:
        raise ValueError(f"the point spacing must be positive, got {s}")
    k = intrinsics
    window = np.array([-k.cx / k.fx, (k.width - k.cx) / k.fx,
                       -k.cy / k.fy, (k.height - k.cy) / k.fy])
    if cfg.orient:  # the point set's own normals are oriented once per spacing and settings
        n, cull = pset.oriented(s, cfg) if own else orient_normals(p, n, s, cfg)
    else:
        cull = np.zeros(len(p), np.bool_)
    return _splat(p, n, poses, window, s, cfg, cull)[0]


def _splat(p: np.ndarray, n: np.ndarray, poses: np.ndarray, window: np.ndarray, spacing: float,
           cfg: FastVisibilityConfig, cull: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's (visible (V, N) bool, cos(normal, ray) (V, N) float32, 0 where hidden)."""
    visible = np.empty((len(poses), len(p)), dtype=np.bool_)
    cos = np.empty((len(poses), len(p)), dtype=np.float32)
    f32 = np.float32
    # The kernel is float32: move points and cameras to a frame centred on the points first,
    # so that a scene far from the world origin is seen as exactly as one at the origin.
    origin = p.mean(axis=0)
    p = p - origin
    poses = poses.copy()
    poses[:, :3, 3] -= origin
    _splat_kernel(np.ascontiguousarray(p.T, f32), np.ascontiguousarray(n.T, f32), cull,
                  np.ascontiguousarray(world_to_camera(poses)[:, :3], f32),
                  np.ascontiguousarray(poses[:, :3, 3], f32), window, spacing, cfg.pixel,
                  cfg.radius, cfg.depth_tol, cfg.slope, cfg.max_tol, cfg.max_resolution,
                  visible, cos)
    return visible, cos


_FAR = np.float32(np.finfo(np.float32).max)


# No fast-math: with reassociation a sum (the mean depth) depends on the CPU's vector width and
# approximate reciprocals on its instruction set, so a point's pixel, and a choice, could follow
# the machine (issue 31). Strict IEEE float32 ran as fast here (benchmarks/visibility.py --quick:
# 56-65 ms against 60-70 ms with fast-math, 8192 points x 256 views).
@numba.njit(parallel=True, cache=True)
def _splat_kernel(p: np.ndarray, n: np.ndarray, cull: np.ndarray, w2c: np.ndarray,
                  centres: np.ndarray, window: np.ndarray, spacing: float, pixel: float,
                  radius: int, depth_tol: float, slope: float, max_tol: float,
                  max_resolution: int, visible: np.ndarray, cos: np.ndarray) -> None:
    """Fill visible (V, N) and cos(normal, ray) (V, N; 0 where not visible), one view per task.

    p, n: (3, N) float32; cull: (N,) bool, hide the point when its normal faces away from the
    camera; w2c: (V, 3, 4) float32; centres: (V, 3) float32; window: normalised image bounds
    (x0, x1, y0, y1).

    The loops are kept simple and branch-free where they can be, so that LLVM vectorises them;
    only the scatter-min and the gather are scalar.
    """
    f32 = np.float32
    n_points = p.shape[1]
    px, py, pz, nx, ny, nz = p[0], p[1], p[2], n[0], n[1], n[2]
    slope_width = f32(slope * (radius + 0.5) * pixel)
    d_tol, m_tol, s = f32(depth_tol), f32(max_tol), f32(spacing)
    x0, x1, y0, y1 = f32(window[0]), f32(window[1]), f32(window[2]), f32(window[3])
    eps, inf, one = f32(1e-9), f32(np.inf), f32(1.0)
    for v in numba.prange(len(w2c)):
        r00, r01, r02, r03 = w2c[v, 0, 0], w2c[v, 0, 1], w2c[v, 0, 2], w2c[v, 0, 3]
        r10, r11, r12, r13 = w2c[v, 1, 0], w2c[v, 1, 1], w2c[v, 1, 2], w2c[v, 1, 3]
        r20, r21, r22, r23 = w2c[v, 2, 0], w2c[v, 2, 1], w2c[v, 2, 2], w2c[v, 2, 3]
        xs = np.empty(n_points, np.float32)
        ys = np.empty(n_points, np.float32)
        depth = np.empty(n_points, np.float32)
        # 1. project
        for i in range(n_points):
            z = r20 * px[i] + r21 * py[i] + r22 * pz[i] + r23
            inv = one / max(z, eps)
            xs[i] = (r00 * px[i] + r01 * py[i] + r02 * pz[i] + r03) * inv
            ys[i] = (r10 * px[i] + r11 * py[i] + r12 * pz[i] + r13) * inv
            depth[i] = z
        # 2. points behind the camera or outside the image get depth inf: they neither see
        # nor occlude, and the buffer covers only the points' extent inside the image
        x_lo, x_hi, y_lo, y_hi = inf, -inf, inf, -inf
        depth_sum, count = f32(0.0), f32(0.0)
        for i in range(n_points):
            xn, yn, z = xs[i], ys[i], depth[i]
            ok = (z > eps) & (xn >= x0) & (xn < x1) & (yn >= y0) & (yn < y1)
            depth[i] = z if ok else inf
            x_lo = xn if ok & (xn < x_lo) else x_lo
            x_hi = xn if ok & (xn > x_hi) else x_hi
            y_lo = yn if ok & (yn < y_lo) else y_lo
            y_hi = yn if ok & (yn > y_hi) else y_hi
            depth_sum += z if ok else f32(0.0)
            count += one if ok else f32(0.0)
        if count == 0:
            visible[v] = False
            cos[v] = 0.0
            continue
        # 3. `pixel` spacings per pixel at the mean depth, at most max_resolution pixels
        # across, and a border of `radius` pixels for the min filter; scatter-min the depths
        # (float() and int() below are the promotions numba makes anyway, written out)
        extent = max(float(x_hi - x_lo), float(y_hi - y_lo), 1e-9)
        scale = max(float(depth_sum / count), 1e-9) / (pixel * spacing)
        side = int(min(extent * scale + 1.0, max_resolution))
        scale32 = f32(min(scale, (side - 1e-3) / extent))
        padded = side + 2 * radius
        buffer = np.full(padded * padded, _FAR, np.float32)
        pix = np.empty(n_points, np.int32)
        for i in range(n_points):
            u = min(max(int(np.int32((xs[i] - x_lo) * scale32)), 0), side - 1)
            w = min(max(int(np.int32((ys[i] - y_lo) * scale32)), 0), side - 1)
            pix[i] = (w + radius) * padded + u + radius
        for i in range(n_points):
            buffer[pix[i]] = min(buffer[pix[i]], depth[i])
        # 4. a 3x3 min filter `radius` times = splatting each point as a (2 radius + 1)^2
        # square; whole-row array expressions, which numba vectorises
        grid = buffer.reshape(padded, padded)
        for _ in range(radius):
            rows = grid.copy()
            rows[:, 1:-1] = np.minimum(np.minimum(grid[:, :-2], grid[:, 1:-1]), grid[:, 2:])
            grid[1:-1] = np.minimum(np.minimum(rows[:-2], rows[1:-1]), rows[2:])
        front = xs
        for i in range(n_points):
            front[i] = buffer[pix[i]]
        # 5. depth test with a tolerance that grows with tan(angle between normal and ray):
        # a surface seen at a grazing angle recedes by half the splat * tan across one splat
        c0, c1, c2 = centres[v, 0], centres[v, 1], centres[v, 2]
        vis_v, cos_v = visible[v], cos[v]
        for i in range(n_points):
            dx, dy, dz = px[i] - c0, py[i] - c1, pz[i] - c2
            c = -(nx[i] * dx + ny[i] * dy + nz[i] * dz) / np.sqrt(dx * dx + dy * dy + dz * dz)
            a = min(max(abs(c), f32(1e-3)), one)
            tol = min(d_tol + slope_width * np.sqrt(one - a * a) / a, m_tol)
            seen = (depth[i] <= front[i] + tol * s) & ~(cull[i] & (c < 0))
            vis_v[i] = seen
            cos_v[i] = c if seen else f32(0.0)


def point_visibility(points: np.ndarray | PointSet, camera_to_world: np.ndarray,
                     intrinsics: Intrinsics,
                     method: Literal["fast", "hpr"] = "fast", **opts: Any) -> np.ndarray:
    """(V, N) bool visibility of points (N, 3) from poses (V, 4, 4) without a mesh.

    method "fast": :func:`fast_visibility` (options passed on); "hpr": :func:`hpr_visibility`
    from the camera centres (option ``gamma``), then limited to points inside each image.
    """
    if method == "fast":
        return fast_visibility(points, camera_to_world, intrinsics, **opts)
    if method == "hpr":
        poses = as_poses(camera_to_world)
        visible: np.ndarray = (hpr_visibility(points, poses[:, :3, 3], **opts)
                               & Cameras(intrinsics, poses).sees(_as_points(points)))
        return visible
    raise ValueError(f"unknown visibility method {method!r}; use 'fast' or 'hpr'")
