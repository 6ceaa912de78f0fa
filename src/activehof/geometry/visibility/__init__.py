"""Which points of a point set each camera sees: exact, Katz HPR, and fast batched z-buffer.

* :func:`exact_visibility` casts a ray from each camera centre to each point of a mesh's
  surface (the reference: needs the true mesh; :mod:`.exact`).
* :func:`hpr_visibility` is Katz, Tal & Basri 2007, "Direct visibility of point sets" (the
  paper's choice): points only, one convex hull per view (:mod:`.hpr`).
* :func:`fast_visibility` splats all points into a small depth buffer of every candidate view
  at once and keeps the points near the front depth: points only, one compiled (numba) kernel
  parallel over the views (:mod:`.fast`; the kernel in :mod:`.splat`, the point spacing and
  PCA normals in :mod:`.normals`, their orientation vote in :mod:`.orientation`, and the
  :class:`PointSet` that computes them once in :mod:`.point_set`).
* :func:`make_visibility` and :func:`point_visibility` choose one of them by name
  (:mod:`.methods`, the one place that does).

Every function returns a (V, N) boolean mask: V cameras (4x4 ``camera_to_world`` poses or
centres), N points (N, 3) in the world frame (docs/conventions.md).
"""

from activehof.geometry.visibility.exact import exact_visibility
from activehof.geometry.visibility.fast import fast_visibility
from activehof.geometry.visibility.hpr import hpr_visibility
from activehof.geometry.visibility.methods import (
    MethodVisibility,
    PointVisibility,
    Visibility,
    VisibilityMethod,
    check_point_method,
    judges_each_point,
    make_visibility,
    point_visibility,
    visibility_of_wanted,
)
from activehof.geometry.visibility.normals import estimate_normals, point_spacing, surface_geometry
from activehof.geometry.visibility.orientation import fibonacci_sphere, orient_normals
from activehof.geometry.visibility.point_set import PointSet
from activehof.geometry.visibility.splat import FastVisibilityConfig

__all__ = [
    "FastVisibilityConfig",
    "MethodVisibility",
    "PointSet",
    "PointVisibility",
    "Visibility",
    "VisibilityMethod",
    "check_point_method",
    "estimate_normals",
    "exact_visibility",
    "fast_visibility",
    "fibonacci_sphere",
    "hpr_visibility",
    "judges_each_point",
    "make_visibility",
    "orient_normals",
    "point_spacing",
    "point_visibility",
    "surface_geometry",
    "visibility_of_wanted",
]
