"""Which points of a point set each camera sees: exact, Katz HPR, and fast batched z-buffer.

* :func:`exact_visibility` casts a ray from each camera centre to each point of a mesh's
  surface (the reference: needs the true mesh).
* :func:`hpr_visibility` is Katz, Tal & Basri 2007, "Direct visibility of point sets" (the
  paper's choice): points only, one convex hull per view.
* :func:`fast_visibility` splats all points into a small depth buffer of every candidate view
  at once and keeps the points near the front depth: points only, one vectorised computation.

Every function returns a (V, N) boolean mask: V cameras (4x4 ``camera_to_world`` poses or
centres), N points (N, 3) in the world frame (docs/conventions.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from scipy.spatial import ConvexHull, cKDTree

from activehof.geometry.camera import Intrinsics, world_to_camera
from activehof.geometry.raycast import MeshRaycaster

# Rays per raycaster call: 4M rays are 96 MB of float32 origins and directions.
_RAY_CHUNK = 1 << 22
# Default exact-visibility tolerance, as a fraction of the mesh's bounding-box diagonal.
_EXACT_TOL_FRACTION = 1e-3


def _as_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"points must have shape (N, 3) with N >= 1, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points contain NaN or inf; drop those points first")
    return p


def _as_poses(camera_to_world: np.ndarray) -> np.ndarray:
    t = np.asarray(camera_to_world, dtype=np.float64)
    if t.shape == (4, 4):
        t = t[None]
    if t.ndim != 3 or t.shape[1:] != (4, 4):
        raise ValueError(f"camera_to_world must be (4, 4) or (V, 4, 4) poses, got {t.shape}")
    return t


def project_all(points: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics
                ) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, 3) points into V cameras (V, 4, 4) at once.

    Returns (uv (V, N, 2) pixels, depth (V, N) camera-frame z). Points behind a camera have
    depth <= 0 and meaningless uv.
    """
    p_cam = _camera_points(_as_points(points), _as_poses(camera_to_world))
    z = p_cam[:, 2]
    safe = np.where(np.abs(z) < 1e-12, 1e-12, z)
    uv = np.stack([intrinsics.fx * p_cam[:, 0] / safe + intrinsics.cx,
                   intrinsics.fy * p_cam[:, 1] / safe + intrinsics.cy], axis=-1)
    return uv, z


def in_image_all(points: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics
                 ) -> np.ndarray:
    """(V, N) bool: each point is in front of each camera and projects inside its image."""
    uv, z = project_all(points, camera_to_world, intrinsics)
    return ((z > 0) & (uv[..., 0] >= 0) & (uv[..., 0] < intrinsics.width)
            & (uv[..., 1] >= 0) & (uv[..., 1] < intrinsics.height))


def _camera_points(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(V, 3, N) points in each camera frame."""
    w2c = world_to_camera(poses)
    return np.matmul(w2c[:, :3, :3], points.T) + w2c[:, :3, 3:]


def exact_visibility(raycaster: MeshRaycaster, points: np.ndarray, camera_to_world: np.ndarray,
                     intrinsics: Intrinsics | None = None, tol: float | None = None
                     ) -> np.ndarray:
    """(V, N) bool: the ray from each camera centre to each surface point reaches it unblocked.

    points: (N, 3) on the raycaster's mesh surface (e.g. ``sample_surface``). A point is visible
    when the first hit along its ray lies no nearer than ``tol`` before it (a ray that misses, by
    grazing an edge, counts as unblocked). ``tol`` defaults to 1e-3 of the mesh's bounding-box
    diagonal. With ``intrinsics`` the point must also project inside the image. All V * N rays
    go through the scene in chunks of 4M rays.
    """
    p = _as_points(points)
    poses = _as_poses(camera_to_world)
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
    visible = (t_hit >= dist - tol).reshape(len(poses), len(p))
    if intrinsics is not None:
        visible &= in_image_all(p, poses, intrinsics)
    return visible


def hpr_visibility(points: np.ndarray, camera_centers: np.ndarray, gamma: float = 2.0
                   ) -> np.ndarray:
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
        return float(np.max(np.ptp(p, axis=0))) or 1.0
    rng = np.random.default_rng(seed)
    query = p if len(p) <= sample else p[rng.choice(len(p), sample, replace=False)]
    dist, _ = cKDTree(p).query(query, k=k + 1)
    return float(np.median(dist[:, k]))


def estimate_normals(points: np.ndarray, k: int = 10) -> np.ndarray:
    """Unit normals (N, 3) of a point set from the plane through each point's k neighbours.

    The sign of each normal is arbitrary. PCA over a cKDTree neighbourhood, batched with
    numpy's ``eigh`` (what Open3D's ``estimate_normals`` does, without its system libraries).
    """
    p = _as_points(points)
    k = max(3, min(k, len(p)))
    _, idx = cKDTree(p).query(p, k=k)
    nbrs = p[idx] - p[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nbrs, nbrs)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0]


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
    """Cull back faces: orient each normal by a vote of the views that see the point."""
    orient_confidence: float = 0.5
    """Cull only points whose vote is at least this one-sided (|mean sign| in [0, 1])."""
    max_resolution: int = 256
    """Largest buffer side in pixels (caps memory: V * side^2 float32)."""


def fast_visibility(points: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
                    config: FastVisibilityConfig | None = None, spacing: float | None = None,
                    normals: np.ndarray | None = None, **overrides) -> np.ndarray:
    """(V, N) bool visibility of a point set from all V cameras in one batched z-buffer pass.

    points: (N, 3) world; camera_to_world: (V, 4, 4). Every point is projected into every
    camera at once (torch, float32, in blocks of views that fit the CPU cache). Per view, a
    square depth buffer over the points' projected extent, with pixels ``pixel * spacing`` wide
    at the view's mean depth, takes the nearest depth per pixel (scatter-min) and is eroded by
    a (2 radius + 1)^2 min filter, which is the same as splatting every point as a square of
    that size. A point is visible when it projects inside the image and its depth is within the
    tolerance of the buffer at its pixel; the tolerance grows at grazing angles (``slope``).
    With ``orient`` the unoriented normals are signed by a vote of the views that see each
    point and back-facing points are culled.

    spacing: the point spacing s in metres (default :func:`point_spacing`); normals: (N, 3),
    any sign (default :func:`estimate_normals`). ``overrides`` replace fields of ``config``.
    """
    cfg = dataclasses.replace(config or FastVisibilityConfig(), **overrides)
    if cfg.pixel <= 0 or cfg.radius < 0 or cfg.max_resolution < 2:
        raise ValueError(f"fast_visibility needs pixel > 0, radius >= 0 and max_resolution >= 2, "
                         f"got {cfg.pixel}, {cfg.radius}, {cfg.max_resolution}")
    p = _as_points(points)
    poses = _as_poses(camera_to_world)
    s = point_spacing(p) if spacing is None else float(spacing)
    n = estimate_normals(p) if normals is None else _as_points(normals)
    if n.shape != p.shape:
        raise ValueError(f"normals must match points {p.shape}, got {n.shape}")
    w2c = torch.from_numpy(world_to_camera(poses)).float()
    p_t, n_t = torch.from_numpy(p).float().T, torch.from_numpy(n).float().T
    visible = torch.empty((len(poses), len(p)), dtype=torch.bool)
    cos = torch.empty((len(poses), len(p)))
    block = max(1, _BLOCK_ELEMENTS // len(p))
    for i in range(0, len(poses), block):
        visible[i:i + block], cos[i:i + block] = _splat_views(
            p_t, n_t, w2c[i:i + block], intrinsics, s, cfg)
    if cfg.orient:
        visible &= ~_back_facing(visible, cos, cfg.orient_confidence)
    return visible.numpy()


_FAR = float(torch.finfo(torch.float32).max)
# Views per block in fast_visibility: about 2^18 point-views keep each (V, N) array in cache.
_BLOCK_ELEMENTS = 1 << 18


def _splat_views(p_t: torch.Tensor, n_t: torch.Tensor, w2c: torch.Tensor,
                 intrinsics: Intrinsics, spacing: float, cfg: FastVisibilityConfig
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """Visibility (V, N) bool before back-face culling, and cos(normal, ray) (V, N)."""
    rot = w2c[:, :3, :3]
    cam = rot @ p_t + w2c[:, :3, 3:]                                  # (V, 3, N)
    x, y, z = cam[:, 0], cam[:, 1], cam[:, 2]
    front = z > 1e-9
    # Points behind a camera get the depth 1 in the division and are masked out after.
    zs = torch.where(front, z, torch.ones_like(z))
    xn, yn = x / zs, y / zs
    depth = torch.where(front, z, torch.full_like(z, _FAR))
    depth_buffer, pix = _depth_buffer(xn, yn, depth, front, spacing, cfg)
    nc = rot @ n_t
    cos = -(nc[:, 0] * x + nc[:, 1] * y + nc[:, 2] * z) / torch.sqrt(x * x + y * y + z * z)
    c = cos.abs().clamp_(1e-3, 1.0)
    tan = torch.sqrt(1.0 - c * c).div_(c)
    # A surface at angle theta recedes by half_width * tan(theta) across one splat.
    half_width = (cfg.radius + 0.5) * cfg.pixel
    tol = tan.mul_(cfg.slope * half_width).add_(cfg.depth_tol).clamp_(max=cfg.max_tol)
    visible = depth <= depth_buffer[pix] + tol.mul_(spacing)
    return visible & _in_image(xn, yn, front, intrinsics), cos


def _in_image(xn: torch.Tensor, yn: torch.Tensor, front: torch.Tensor,
              intrinsics: Intrinsics) -> torch.Tensor:
    """(V, N) bool from normalised image coordinates (x/z, y/z)."""
    k = intrinsics
    return (front & (xn >= -k.cx / k.fx) & (xn < (k.width - k.cx) / k.fx)
            & (yn >= -k.cy / k.fy) & (yn < (k.height - k.cy) / k.fy))


def _depth_buffer(xn: torch.Tensor, yn: torch.Tensor, depth: torch.Tensor, front: torch.Tensor,
                  spacing: float, cfg: FastVisibilityConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """The eroded depth buffers, flat (V * side^2,), and each point's flat pixel (V, N)."""
    n_views = depth.shape[0]
    # Window bounds over the points in front of each camera (the others sit at xn = yn = 0).
    xmin, xmax = torch.aminmax(torch.where(front, xn, 0.0), dim=1, keepdim=True)
    ymin, ymax = torch.aminmax(torch.where(front, yn, 0.0), dim=1, keepdim=True)
    extent = torch.maximum(xmax - xmin, ymax - ymin).clamp_min(1e-9)
    # Pixels per unit of normalised image coordinate: `pixel` spacings wide at the mean depth.
    count = front.sum(1, keepdim=True).clamp_min(1)
    mean_depth = torch.where(front, depth, 0.0).sum(1, keepdim=True) / count
    scale = mean_depth.clamp_min(1e-9) / (cfg.pixel * spacing)
    side = int(min(float((extent * scale).max()) + 1, cfg.max_resolution))
    scale = torch.minimum(scale, (side - 1e-3) / extent)
    # A border of `radius` pixels lets the min filter run on plain slices.
    r, padded = cfg.radius, side + 2 * cfg.radius
    u = (xn - xmin).mul_(scale).long().clamp_(0, side - 1)
    v = (yn - ymin).mul_(scale).long().clamp_(0, side - 1)
    pix = (v + r).mul_(padded).add_(u + r).add_(torch.arange(n_views)[:, None] * padded**2)
    buffer = torch.full((n_views * padded * padded,), _FAR)
    buffer.scatter_reduce_(0, pix.reshape(-1), depth.reshape(-1), reduce="amin")
    if r > 0:  # separable min filter over a (2r + 1)^2 window
        grid = buffer.view(n_views, padded, padded)
        rows = grid.clone()
        for d in range(1, r + 1):
            torch.minimum(rows[:, :, d:], grid[:, :, :-d], out=rows[:, :, d:])
            torch.minimum(rows[:, :, :-d], grid[:, :, d:], out=rows[:, :, :-d])
        out = rows.clone()
        for d in range(1, r + 1):
            torch.minimum(out[:, d:], rows[:, :-d], out=out[:, d:])
            torch.minimum(out[:, :-d], rows[:, d:], out=out[:, :-d])
        buffer = out.reshape(-1)
    return buffer, pix


def _back_facing(visible: torch.Tensor, cos: torch.Tensor, confidence: float) -> torch.Tensor:
    """(V, N) bool: the point faces away from the view, by its normal signed by a vote.

    Each point's normal sign is the |cos|-weighted vote of the views that see it: front faces
    see it head-on, while the views that wrongly keep a back face graze it. Points whose vote is
    split (a thin sheet seen from both sides) are never culled.
    """
    w = visible.float()
    vote = (w * cos).sum(0) / (w * cos.abs()).sum(0).clamp_min(1e-12)
    return (vote.abs() >= confidence) & (vote * cos < 0)


def point_visibility(points: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
                     method: Literal["fast", "hpr"] = "fast", **opts) -> np.ndarray:
    """(V, N) bool visibility of points (N, 3) from poses (V, 4, 4) without a mesh.

    method "fast": :func:`fast_visibility` (options passed on); "hpr": :func:`hpr_visibility`
    from the camera centres (option ``gamma``), then limited to points inside each image.
    """
    if method == "fast":
        return fast_visibility(points, camera_to_world, intrinsics, **opts)
    if method == "hpr":
        poses = _as_poses(camera_to_world)
        return hpr_visibility(points, poses[:, :3, 3], **opts) & in_image_all(points, poses,
                                                                              intrinsics)
    raise ValueError(f"unknown visibility method {method!r}; use 'fast' or 'hpr'")
