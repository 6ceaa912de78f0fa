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

from typing import Literal

import numpy as np
import torch
from scipy.spatial import cKDTree

from activehof.geometry.camera import Intrinsics, world_to_camera
from activehof.geometry.raycast import MeshRaycaster

# Rays per RaycastingScene call: 4M rays are 96 MB of float32 rays, plus results.
_RAY_CHUNK = 1 << 22
# Default exact-visibility tolerance, as a fraction of the mesh's bounding-box diagonal.
_EXACT_TOL_FRACTION = 1e-3


def _open3d():
    try:
        import open3d as o3d
    except ImportError as exc:  # Open3D's wheel needs a few system libraries (libusb, libgomp)
        raise ImportError(f"hidden point removal needs Open3D, which could not be loaded ({exc}); "
                          "install it with `pip install open3d`") from exc
    return o3d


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
    z = p_cam[..., 2]
    safe = np.where(np.abs(z) < 1e-12, 1e-12, z)
    uv = np.stack([intrinsics.fx * p_cam[..., 0] / safe + intrinsics.cx,
                   intrinsics.fy * p_cam[..., 1] / safe + intrinsics.cy], axis=-1)
    return uv, z


def in_image_all(points: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics
                 ) -> np.ndarray:
    """(V, N) bool: each point is in front of each camera and projects inside its image."""
    uv, z = project_all(points, camera_to_world, intrinsics)
    return ((z > 0) & (uv[..., 0] >= 0) & (uv[..., 0] < intrinsics.width)
            & (uv[..., 1] >= 0) & (uv[..., 1] < intrinsics.height))


def _camera_points(points: np.ndarray, poses: np.ndarray, dtype=np.float64) -> np.ndarray:
    """(V, N, 3) points in each camera frame."""
    w2c = world_to_camera(poses).astype(dtype)
    return np.einsum("vij,nj->vni", w2c[:, :3, :3], points.astype(dtype)) + w2c[:, None, :3, 3]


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
    of the flipped set and C (Open3D's ``hidden_point_removal``, one hull per view). Larger
    gamma keeps fewer points (higher precision, lower recall).
    """
    o3d = _open3d()
    p = _as_points(points)
    centers = np.atleast_2d(np.asarray(camera_centers, dtype=np.float64))
    if centers.shape[1] != 3:
        raise ValueError(f"camera_centers must be (V, 3), got {centers.shape}")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    visible = np.zeros((len(centers), len(p)), dtype=bool)
    for v, c in enumerate(centers):
        radius = float(np.max(np.linalg.norm(p - c, axis=1))) * 10.0 ** gamma
        _, idx = cloud.hidden_point_removal(c, radius)
        visible[v, np.asarray(idx, dtype=np.int64)] = True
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


def fast_visibility(points: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
                    resolution: int = 64, splat: int = 1, depth_tol: float = 4.0,
                    spacing: float | None = None) -> np.ndarray:
    """(V, N) bool visibility of a point set from all V cameras in one batched z-buffer pass.

    Every point is projected into every camera; a square depth buffer of ``resolution`` pixels
    per view covers the points' projected extent. Each point writes its depth to the pixels
    within ``splat`` pixels of its own (a torch scatter-min), and a point is visible when its
    depth is within ``depth_tol * spacing`` of the front depth at its pixel and it projects
    inside the camera's image. ``spacing`` (metres) defaults to :func:`point_spacing`.
    """
    p = _as_points(points)
    poses = _as_poses(camera_to_world)
    if resolution < 2 or splat < 0:
        raise ValueError(f"need resolution >= 2 and splat >= 0, got {resolution}, {splat}")
    if spacing is None:
        spacing = point_spacing(p)
    cam = torch.from_numpy(_camera_points(p, poses, np.float32))
    z = cam[..., 2]
    front = z > 1e-6
    zs = torch.where(front, z, torch.ones_like(z))
    x, y = cam[..., 0] / zs, cam[..., 1] / zs
    in_img = (front & (x * intrinsics.fx + intrinsics.cx >= 0)
              & (x * intrinsics.fx + intrinsics.cx < intrinsics.width)
              & (y * intrinsics.fy + intrinsics.cy >= 0)
              & (y * intrinsics.fy + intrinsics.cy < intrinsics.height))
    # Per-view square window over the projected points in front of the camera.
    big = torch.tensor(torch.finfo(torch.float32).max)
    xmin = torch.where(front, x, big).amin(1, keepdim=True)
    ymin = torch.where(front, y, big).amin(1, keepdim=True)
    xmax = torch.where(front, x, -big).amax(1, keepdim=True)
    ymax = torch.where(front, y, -big).amax(1, keepdim=True)
    extent = torch.maximum(xmax - xmin, ymax - ymin).clamp_min(1e-9) * (1 + 1e-4)
    scale = resolution / extent
    u = ((x - xmin) * scale).long().clamp_(0, resolution - 1)
    v = ((y - ymin) * scale).long().clamp_(0, resolution - 1)
    n_views = len(poses)
    pad = resolution + 2 * splat
    pix = (v + splat) * pad + (u + splat)
    pix = pix + torch.arange(n_views)[:, None] * (pad * pad)
    depth = torch.where(front, z, big)
    buffer = torch.full((n_views * pad * pad,), float(big))
    for dv in range(-splat, splat + 1):
        for du in range(-splat, splat + 1):
            buffer.scatter_reduce_(0, (pix + dv * pad + du).reshape(-1), depth.reshape(-1),
                                   reduce="amin")
    front_depth = buffer[pix]
    visible = in_img & (depth <= front_depth + depth_tol * spacing)
    return visible.numpy()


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
