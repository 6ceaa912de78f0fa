"""Fast batched visibility of a point set: all views in one pass of the splat kernel."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from activehof.geometry.camera import Intrinsics, as_poses
from activehof.geometry.visibility.orientation import orient_normals
from activehof.geometry.visibility.point_set import PointSet
from activehof.geometry.visibility.points import checked_points
from activehof.geometry.visibility.splat import FastVisibilityConfig, splat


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
    n = n if normals is None else checked_points(normals)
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
    return splat(p, n, poses, window, s, cfg, cull)[0]
