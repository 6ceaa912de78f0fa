"""Voxel coverage bookkeeping of Algorithm 1: X, X_V and the union X_V^{1:k}.

A point set P is voxelized (X = its occupied voxels); a view V sees voxel x when the majority of
x's points are visible from V (the paper: "we take the label of the larger set of points"; ties
count as seen, as in :func:`activehof.geometry.voxels.voxelize_labels`). The functional core is
:func:`voxel_membership` + :func:`majority_visible`; :class:`CoverageState` holds one P, its
voxels and the covered set, and scores candidate views by the voxels they would newly cover.

Shapes: N points, M occupied voxels, V views.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy import sparse

from activehof.geometry.camera import Intrinsics
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.visibility import PointSet, exact_visibility, point_visibility
from activehof.geometry.voxels import VoxelGrid

Visibility = Callable[[np.ndarray | PointSet, np.ndarray], np.ndarray]
"""(points (N, 3) or a PointSet, camera_to_world (V, 4, 4)) -> (V, N) bool visibility."""

VISIBILITY_METHODS = ("fast", "hpr", "exact")


def make_visibility(method: str, intrinsics: Intrinsics,
                    raycaster: MeshRaycaster | None = None, **opts: Any) -> Visibility:
    """A visibility function for ``method``: "fast" (batched z-buffer, the default), "hpr"
    (Katz et al. 2007, the paper's choice) or "exact" (ray casting against a mesh's
    ``raycaster``: the true mesh for ground-truth points, or the depth-corrected mesh of
    Active-HOF with depth). Points outside the image count as unseen.
    """
    if method == "fast" or method == "hpr":
        point_method: Literal["fast", "hpr"] = "fast" if method == "fast" else "hpr"
        return lambda points, poses: point_visibility(points, poses, intrinsics,
                                                      method=point_method, **opts)
    if method == "exact":
        if raycaster is None:
            raise ValueError("exact visibility needs a mesh to cast rays against (a "
                             "MeshRaycaster); for predicted points use 'fast' or 'hpr'")
        return lambda points, poses: exact_visibility(raycaster, points, poses, intrinsics,
                                                      **opts)
    raise ValueError(f"unknown visibility method {method!r}; use one of {VISIBILITY_METHODS}")


def voxel_membership(points: np.ndarray, grid: VoxelGrid) -> tuple[np.ndarray, np.ndarray]:
    """Occupied voxels of points (N, 3) and each point's voxel.

    Returns (voxels (M,) sorted flat ids, inverse (N,) index into ``voxels``, -1 for points
    outside the grid).
    """
    flat = grid.flat_index(points)
    inside = flat >= 0
    voxels, inv = np.unique(flat[inside], return_inverse=True)
    inverse = np.full(len(flat), -1, dtype=np.int64)
    inverse[inside] = inv
    return voxels.astype(np.int64), inverse


def majority_visible(visible: np.ndarray, inverse: np.ndarray, n_voxels: int) -> np.ndarray:
    """(V, M) bool: voxel m is seen from view v when at least half of its points are visible.

    visible: (V, N) bool point visibility; inverse: (N,) voxel of each point (-1 = none).
    One sparse product counts the visible points of every voxel in every view at once.
    """
    visible = np.atleast_2d(np.asarray(visible, dtype=bool))
    inside = inverse >= 0
    cols = np.nonzero(inside)[0]
    # (M, N) membership times the dense (N, V) visibility: converting the dense (V, N) mask to a
    # sparse matrix instead cost 10x more and grew faster than linearly (benchmarks/planning_step).
    member = sparse.csr_matrix((np.ones(len(cols), np.float32), (inverse[inside], cols)),
                               shape=(n_voxels, len(inverse)))
    seen = np.asarray(member @ visible.T.astype(np.float32)).T
    total = np.bincount(inverse[inside], minlength=n_voxels)
    return 2 * seen >= total[None, :]


@dataclass
class CoverageState:
    """One point set voxelized on ``grid`` and the voxels covered by the views so far.

    ``target`` marks the voxels that count in X (all of them unless limited to the voxels some
    view of W can see); ``covered`` is X_V^{1:k}.
    """

    grid: VoxelGrid
    voxels: np.ndarray
    """(M,) flat ids of the occupied voxels X."""
    inverse: np.ndarray
    """(N,) index into ``voxels`` of each point, -1 outside the grid."""
    target: np.ndarray
    """(M,) bool: the voxel counts towards |X|."""
    covered: np.ndarray
    """(M,) bool: the voxel is in X_V^{1:k}."""

    @classmethod
    def build(cls, points: np.ndarray, grid: VoxelGrid,
              past_visibility: np.ndarray | None = None,
              reference_visibility: np.ndarray | None = None) -> CoverageState:
        """X from points (N, 3); X_V^{1:k} from the past views' visibility (k, N).

        ``reference_visibility`` (R, N): if given, X keeps only the voxels seen from at least
        one of these reference views (the externally visible part of P).
        """
        voxels, inverse = voxel_membership(points, grid)
        if len(voxels) == 0:
            raise ValueError("no point lies inside the voxel grid; build the grid around the "
                             "points (VoxelGrid.bounding_cube)")
        target: np.ndarray = np.ones(len(voxels), dtype=bool)
        if reference_visibility is not None:
            target = np.asarray(majority_visible(reference_visibility, inverse,
                                                 len(voxels)).any(axis=0))
        state = cls(grid, voxels, inverse, target, np.zeros(len(voxels), dtype=bool))
        if past_visibility is not None and len(past_visibility):
            state.add(past_visibility)
        return state

    @property
    def num_target(self) -> int:
        """|X|."""
        return int(self.target.sum())

    @property
    def num_covered(self) -> int:
        """|X_V^{1:k}| (counting only voxels of X)."""
        return int((self.covered & self.target).sum())

    @property
    def fraction(self) -> float:
        """|X_V^{1:k}| / |X| (0 when X is empty)."""
        n = self.num_target
        return self.num_covered / n if n else 0.0

    def view_voxels(self, visible: np.ndarray) -> np.ndarray:
        """(V, M) bool X_V of each view from its point visibility (V, N)."""
        return majority_visible(visible, self.inverse, len(self.voxels))

    def add(self, visible: np.ndarray) -> None:
        """X_V^{1:k} <- X_V^{1:k} ∪ X_V for each view's visibility (V, N) or (N,)."""
        self.covered |= self.view_voxels(visible).any(axis=0)

    def gains(self, visible: np.ndarray) -> np.ndarray:
        """(n,) int: |X_V' ∩ (X − X_V^{1:k})| for each candidate's visibility (n, N)."""
        return self.gains_of(self.view_voxels(visible))

    def gains_of(self, view_voxels: np.ndarray) -> np.ndarray:
        """(n,) int: the newly covered target voxels of each view's voxels X_V (n, M)."""
        new = view_voxels & (self.target & ~self.covered)[None, :]
        counts: np.ndarray = new.sum(axis=1)
        return counts
