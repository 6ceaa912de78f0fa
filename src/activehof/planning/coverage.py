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

from activehof.geometry.camera import as_poses
from activehof.geometry.visibility import (
    PointSet,
    Visibility,
    judges_each_point,
    visibility_of_wanted,
)
from activehof.geometry.voxels import VoxelGrid, majority_visible, voxel_membership

REFERENCE_CHUNK = 8
"""Views per call when finding the voxels some reference view sees
(:meth:`CoverageState.limit_to_seen`)."""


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
              past_visibility: np.ndarray | None = None) -> CoverageState:
        """X from points (N, 3); X_V^{1:k} from the past views' visibility (k, N). To count
        only the externally visible part of P in X: :meth:`limit_to_seen`."""
        voxels, inverse = voxel_membership(points, grid)
        if len(voxels) == 0:
            raise ValueError("no point lies inside the voxel grid; build the grid around the "
                             "points (VoxelGrid.bounding_cube)")
        state = cls(grid, voxels, inverse, np.ones(len(voxels), dtype=bool),
                    np.zeros(len(voxels), dtype=bool))
        if past_visibility is not None and len(past_visibility):
            state.add(past_visibility)
        return state

    def limit_to_seen(self, visibility: Visibility, points: PointSet,
                      camera_to_world: np.ndarray) -> None:
        """X keeps only its voxels that at least one of the views (V, 4, 4) sees (the majority
        rule): the externally visible part of P, for reference views spread over W.

        With ray casting (:func:`judges_each_point`) the views are asked in chunks of
        :data:`REFERENCE_CHUNK`, each only for the points of the voxels no earlier chunk saw:
        a seen voxel stays seen, and an unseen one has all its points asked, so the answer is
        that of one call on every point and view, at a fraction of the rays. The point-set
        methods judge all points at once anyway, so they are asked once.
        """
        poses = as_poses(camera_to_world)
        seen = np.zeros(len(self.voxels), dtype=bool)
        n = len(poses)
        chunk = REFERENCE_CHUNK if judges_each_point(visibility) else max(n, 1)
        # Each chunk takes every stride-th view, so that it spreads over W (neighbouring views
        # of a Fibonacci set see the same side): the first chunk then sees most voxels.
        stride = max(-(-n // chunk), 1)
        spread = np.argsort(np.arange(n) % stride, kind="stable")
        for start in range(0, n, chunk):
            wanted = self.points_in(self.target & ~seen)
            if not wanted.any():
                break
            visible = visibility_of_wanted(visibility, points,
                                           poses[spread[start:start + chunk]],
                                           wanted)
            seen |= self.view_voxels(visible).any(axis=0)
        self.target = self.target & seen

    def open_view_voxels(self, visibility: Visibility, points: PointSet,
                         camera_to_world: np.ndarray) -> np.ndarray:
        """(V, M) bool: X_V of each view on the open voxels X − X_V^{1:k}, False on the others
        (the covered ones and those outside X).

        What the gains need and no more: only the points of open voxels are asked (with ray
        casting a fraction of the rays, :func:`visibility_of_wanted`).
        """
        return self.view_voxels(visibility_of_wanted(visibility, points, camera_to_world,
                                                     self.points_in(self.open_voxels)))

    def points_in(self, voxels: np.ndarray) -> np.ndarray:
        """(N,) bool: the points whose voxel the (M,) mask marks (those outside the grid:
        False)."""
        marked: np.ndarray = np.asarray(voxels, dtype=bool)[self.inverse] & (self.inverse >= 0)
        return marked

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
