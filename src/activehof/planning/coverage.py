"""Voxel coverage bookkeeping of Algorithm 1: X, X_V and the union X_V^{1:k}.

A point set P is voxelized (X = its occupied voxels); a view V sees voxel x when the majority of
x's points are visible from V (the paper: "we take the label of the larger set of points"; ties
count as seen). The functional core, :func:`~activehof.geometry.voxels.voxel_membership` and
:func:`~activehof.geometry.voxels.majority_visible` (the one majority rule, which
:func:`~activehof.geometry.voxels.voxelize_labels` also applies), lives in geometry;
:class:`CoverageState` holds one P, its voxels and the covered set, and scores candidate views
by the voxels they would newly cover. Which points a view sees comes from
:func:`activehof.geometry.visibility.make_visibility`.

Shapes: N points, M occupied voxels, V views.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from activehof.geometry.voxels import VoxelGrid, majority_visible, voxel_membership


class CoverageCounts:
    """|X|, |X_V^{1:k}| and the own coverage estimate of a ``target`` (M,) and a ``covered``
    (M,) voxel mask (the coverage state, and the choice rules' context)."""

    target: np.ndarray
    covered: np.ndarray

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

    @property
    def open_voxels(self) -> np.ndarray:
        """(M,) bool: voxels of X not covered yet, X − X_V^{1:k}."""
        opened: np.ndarray = self.target & ~self.covered
        return opened


@dataclass
class CoverageState(CoverageCounts):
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

    def view_voxels(self, visible: np.ndarray) -> np.ndarray:
        """(V, M) bool X_V of each view from its point visibility (V, N)."""
        return majority_visible(visible, self.inverse, len(self.voxels))

    def add(self, visible: np.ndarray) -> None:
        """X_V^{1:k} <- X_V^{1:k} ∪ X_V for each view's visibility (V, N) or (N,)."""
        self.add_voxels(self.view_voxels(visible))

    def add_voxels(self, view_voxels: np.ndarray) -> None:
        """X_V^{1:k} <- X_V^{1:k} ∪ X_V for each view's voxels X_V (V, M)."""
        self.covered |= np.atleast_2d(view_voxels).any(axis=0)

    def gains(self, visible: np.ndarray) -> np.ndarray:
        """(n,) int: |X_V' ∩ (X − X_V^{1:k})| for each candidate's visibility (n, N)."""
        return self.gains_of(self.view_voxels(visible))

    def gains_of(self, view_voxels: np.ndarray) -> np.ndarray:
        """(n,) int: the newly covered target voxels of each view's voxels X_V (n, M)."""
        new = view_voxels & (self.target & ~self.covered)[None, :]
        counts: np.ndarray = new.sum(axis=1)
        return counts
