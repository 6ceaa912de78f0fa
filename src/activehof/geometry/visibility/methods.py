"""The visibility methods by name: the one table from a method's name to its implementation.

Planners, beliefs and experiments name a method ("fast", "hpr" or "exact", the
:data:`VisibilityMethod` values) and get a :data:`Visibility` function from
:func:`make_visibility`; nothing else compares method names (``tests/test_architecture.py``
checks). A new method is one function here and one entry of ``_METHODS``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal, cast, get_args

import numpy as np

from activehof.geometry.camera import Cameras, Intrinsics, as_poses
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.visibility.exact import exact_visibility
from activehof.geometry.visibility.fast import fast_visibility
from activehof.geometry.visibility.hpr import hpr_visibility
from activehof.geometry.visibility.point_set import PointSet, point_array

Visibility = Callable[[np.ndarray | PointSet, np.ndarray], np.ndarray]
"""(points (N, 3) or a PointSet, camera_to_world (V, 4, 4)) -> (V, N) bool visibility."""

VisibilityMethod = Literal["fast", "hpr", "exact"]
"""Every visibility method: "fast" (batched z-buffer), "hpr" (Katz et al. 2007, the paper's
choice), "exact" (ray casting against a mesh)."""

PointVisibility = Literal["fast", "hpr"]
"""The methods that need no mesh, only the points (what a prediction is planned with)."""


@dataclass(frozen=True)
class _Method:
    compute: Callable[..., np.ndarray]
    """(raycaster or None, points, camera_to_world, intrinsics, **options) -> (V, N) bool."""
    needs_mesh: bool
    """The method casts rays against a mesh (a MeshRaycaster must be given)."""
    per_point: bool
    """Each point's answer depends on the scene alone, not on the other points."""


def _fast(raycaster: MeshRaycaster | None, points: np.ndarray | PointSet,
          camera_to_world: np.ndarray, intrinsics: Intrinsics, **opts: Any) -> np.ndarray:
    return fast_visibility(points, camera_to_world, intrinsics, **opts)


def _hpr(raycaster: MeshRaycaster | None, points: np.ndarray | PointSet,
         camera_to_world: np.ndarray, intrinsics: Intrinsics, **opts: Any) -> np.ndarray:
    # HPR knows no image: limit it to the points inside each camera's image afterwards
    poses = as_poses(camera_to_world)
    visible: np.ndarray = (hpr_visibility(points, poses[:, :3, 3], **opts)
                           & Cameras(intrinsics, poses).sees(point_array(points)))
    return visible


def _exact(raycaster: MeshRaycaster | None, points: np.ndarray | PointSet,
           camera_to_world: np.ndarray, intrinsics: Intrinsics, **opts: Any) -> np.ndarray:
    assert raycaster is not None  # make_visibility refuses a mesh method without one
    return exact_visibility(raycaster, points, camera_to_world, intrinsics, **opts)


_METHODS: Mapping[str, _Method] = MappingProxyType({
    "fast": _Method(_fast, needs_mesh=False, per_point=False),
    "hpr": _Method(_hpr, needs_mesh=False, per_point=False),
    "exact": _Method(_exact, needs_mesh=True, per_point=True),
})


def _choices(names: tuple[str, ...]) -> str:
    return ", ".join(repr(n) for n in names)


def _method(name: str, mesh: bool) -> _Method:
    """The method called ``name``; a ValueError naming the allowed ones (those that need no
    mesh, when there is none) otherwise. The one place a method's name is looked up."""
    method = _METHODS.get(name)
    if method is not None and method.needs_mesh and not mesh:
        raise ValueError(f"{name} visibility needs a mesh to cast rays against (a "
                         f"MeshRaycaster); for predicted points use one of "
                         f"{_choices(get_args(PointVisibility))}")
    if method is None:
        allowed = get_args(VisibilityMethod) if mesh else get_args(PointVisibility)
        raise ValueError(f"unknown visibility method {name!r}; choose one of "
                         f"{_choices(allowed)}")
    return method


def check_point_method(name: str) -> PointVisibility:
    """``name`` if it is a method that needs no mesh (:data:`PointVisibility`); a ValueError
    naming the allowed ones else. For settings checked before any observation exists."""
    _method(name, mesh=False)
    return cast(PointVisibility, name)


@dataclass(frozen=True)
class MethodVisibility:
    """A visibility method bound to its camera intrinsics (and mesh): a :data:`Visibility`."""

    compute: Callable[..., np.ndarray]
    """(raycaster or None, points, camera_to_world, intrinsics, **options) -> (V, N) bool."""
    intrinsics: Intrinsics
    raycaster: MeshRaycaster | None
    options: tuple[tuple[str, Any], ...]
    """The method's options as (name, value) pairs."""
    per_point: bool
    """Each point's visibility depends on the scene alone, not on the other points (ray
    casting), so any subset of the points may be asked alone with the same answers."""

    def __call__(self, points: np.ndarray | PointSet, camera_to_world: np.ndarray
                 ) -> np.ndarray:
        return self.compute(self.raycaster, points, camera_to_world, self.intrinsics,
                            **dict(self.options))


def make_visibility(method: str, intrinsics: Intrinsics,
                    raycaster: MeshRaycaster | None = None, **opts: Any) -> MethodVisibility:
    """A visibility function for ``method``: "fast" (batched z-buffer, the default), "hpr"
    (Katz et al. 2007, the paper's choice) or "exact" (ray casting against a mesh's
    ``raycaster``: the true mesh for ground-truth points, or the depth-corrected mesh of
    Active-HOF with depth). Points outside the image count as unseen. ``opts`` go to the
    method's function (:func:`fast_visibility`, :func:`hpr_visibility`'s ``gamma``,
    :func:`exact_visibility`'s ``tol``).
    """
    chosen = _method(method, mesh=raycaster is not None)
    return MethodVisibility(chosen.compute, intrinsics, raycaster, tuple(sorted(opts.items())),
                            chosen.per_point)


def judges_each_point(visibility: Visibility) -> bool:
    """Whether ``visibility`` judges each point alone (:attr:`MethodVisibility.per_point`), so
    that asking a subset of the points gives the same answers for them."""
    return isinstance(visibility, MethodVisibility) and visibility.per_point


def visibility_of_wanted(visibility: Visibility, points: np.ndarray | PointSet,
                         camera_to_world: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """(V, N) bool: the visibility of the ``wanted`` (N,) points, False for the others.

    A method that judges each point alone (:attr:`MethodVisibility.per_point`, ray casting) is
    asked only the wanted points: the same answers for them, at the cost of the wanted rays
    only. The point-set methods judge every point against the others, so they are asked all
    of them and the answers are masked.
    """
    wanted = np.asarray(wanted, dtype=bool)
    if not judges_each_point(visibility):
        masked: np.ndarray = np.asarray(visibility(points, camera_to_world)) & wanted
        return masked
    poses = as_poses(camera_to_world)
    visible = np.zeros((len(poses), len(wanted)), dtype=bool)
    if wanted.any():
        visible[:, wanted] = visibility(point_array(points)[wanted], poses)
    return visible


def point_visibility(points: np.ndarray | PointSet, camera_to_world: np.ndarray,
                     intrinsics: Intrinsics,
                     method: PointVisibility = "fast", **opts: Any) -> np.ndarray:
    """(V, N) bool visibility of points (N, 3) from poses (V, 4, 4) without a mesh.

    method "fast": :func:`fast_visibility` (options passed on); "hpr": :func:`hpr_visibility`
    from the camera centres (option ``gamma``), then limited to points inside each image.
    """
    return make_visibility(method, intrinsics, **opts)(points, camera_to_world)
