"""Exact visibility: a ray from each camera centre to each point of a mesh's surface."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from activehof.geometry.camera import Cameras, Intrinsics, as_poses
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.visibility.point_set import PointSet, point_array

# Rays per raycaster call: 4M rays are 96 MB of float32 origins and directions.
_RAY_CHUNK = 1 << 22
# Default exact-visibility tolerance, as a fraction of the mesh's bounding-box diagonal.
_EXACT_TOL_FRACTION = 1e-3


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
    p = point_array(points)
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
