"""Voxel grids over point sets: occupancy, majority labels, IoU, voting and entropy.

The paper represents reconstructions and visibility as voxel grids: a voxel takes the label of
the larger set of its points (visible or not), reconstructions are compared by the IoU of their
occupancy, and the single-view predictions vote for each voxel's occupancy, whose binary entropy
measures uncertainty.

Voxel (i, j, k) of a :class:`VoxelGrid` holds the points with
``floor((p - origin) / voxel_size) == (i, j, k)``; flat ids are C-order over ``dims``
(``np.ravel_multi_index``). Shapes: N points, M occupied voxels, D grid side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

# voxel_keys packs three signed voxel indices into one int64, 21 bits each.
_KEY_BITS = 21
_KEY_OFFSET = 1 << (_KEY_BITS - 1)


def _as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} contains NaN or inf; drop those points first")
    return p


_OFF_BOUNDARY = 1e-9
"""Relative growth of a bounding cube that keeps its extreme points off voxel boundaries."""


@dataclass(frozen=True)
class VoxelGrid:
    """An axis-aligned grid of ``dims`` voxels of side ``voxel_size`` from corner ``origin``."""

    origin: tuple[float, float, float]
    """World position (3,) of the grid's minimum corner, metres."""
    voxel_size: float
    """Edge length of one voxel, metres."""
    dims: tuple[int, int, int]
    """Number of voxels (3,) along x, y and z."""

    def __post_init__(self) -> None:
        origin = tuple(float(v) for v in np.asarray(self.origin, dtype=float).reshape(-1))
        dims = tuple(int(v) for v in np.asarray(self.dims).reshape(-1))
        if len(origin) != 3 or len(dims) != 3:
            raise ValueError(f"VoxelGrid needs a 3-vector origin and dims, got {origin}, {dims}")
        if not np.all(np.isfinite(origin)):
            raise ValueError(f"VoxelGrid origin must be finite, got {origin}")
        if not (np.isfinite(self.voxel_size) and self.voxel_size > 0):
            raise ValueError(
                f"VoxelGrid voxel_size must be a positive length, got {self.voxel_size}")
        if min(dims) < 1:
            raise ValueError(f"VoxelGrid dims must be >= 1 along every axis, got {dims}")
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "voxel_size", float(self.voxel_size))

    @classmethod
    def cube(cls, center: np.ndarray, side: float, resolution: int) -> VoxelGrid:
        """A cube of edge ``side`` centred on ``center`` (3,), ``resolution`` voxels per edge."""
        if resolution < 1:
            raise ValueError(f"resolution must be >= 1 voxel per edge, got {resolution}")
        if not side > 0:
            raise ValueError(f"cube side must be a positive length, got {side}")
        center = np.asarray(center, dtype=float).reshape(3)
        return cls(tuple(center - side / 2), side / resolution, (resolution,) * 3)

    @classmethod
    def bounding_cube(cls, points: np.ndarray, resolution: int, pad: float = 0.05) -> VoxelGrid:
        """The cube around the points' bounding box, its edge grown by ``pad`` on each side.

        points: (N, 3). The edge is ``max extent * (1 + 2 * pad)``, centred on the bounding-box
        centre, so every point lies strictly inside when pad > 0. It is grown by a further
        1e-9 of itself: where ``pad * resolution / (1 + 2 pad)`` is a whole number (pad 0.1 at
        48 voxels, the depth-fusion grid) the extreme points would lie exactly on a voxel
        boundary, and the last bit of a coordinate, which differs between CPUs, would choose
        their voxel and so the carved belief (issue 31).
        """
        p = _as_points(points)
        if len(p) == 0:
            raise ValueError("bounding_cube needs at least one point")
        lo, hi = p.min(axis=0), p.max(axis=0)
        extent = float(np.max(hi - lo))
        if extent <= 0:
            raise ValueError("bounding_cube: the points span zero extent (all coincide); "
                             "use VoxelGrid.cube with an explicit side instead")
        if pad < 0:
            raise ValueError(f"pad must be >= 0, got {pad}")
        return cls.cube((lo + hi) / 2, extent * (1 + 2 * pad) * (1 + _OFF_BOUNDARY), resolution)

    @property
    def size(self) -> int:
        """Total number of voxels."""
        return int(np.prod(self.dims))

    @property
    def side(self) -> np.ndarray:
        """Edge lengths (3,) of the whole grid in metres."""
        return np.asarray(self.dims) * self.voxel_size

    def indices(self, points: np.ndarray) -> NDArray[np.int64]:
        """Integer voxel coordinates (N, 3) of points; may lie outside ``[0, dims)``."""
        p = _as_points(points)
        ijk: NDArray[np.int64] = np.floor((p - np.asarray(self.origin))
                                          / self.voxel_size).astype(np.int64)
        return ijk

    def flat_index(self, points: np.ndarray) -> NDArray[np.int64]:
        """(N,) int64 C-order flat voxel id of each point, -1 for points outside the grid."""
        ijk = self.indices(points)
        inside = np.all((ijk >= 0) & (ijk < np.asarray(self.dims)), axis=1)
        out = np.full(len(ijk), -1, dtype=np.int64)
        if inside.any():
            out[inside] = np.ravel_multi_index(tuple(ijk[inside].T), self.dims)
        return out

    def centers(self, flat_ids: np.ndarray | None = None) -> NDArray[np.float64]:
        """World centres (M, 3) of the given flat voxel ids (all voxels when None)."""
        ids = np.arange(self.size) if flat_ids is None else np.asarray(flat_ids, dtype=np.int64)
        ijk = np.stack(np.unravel_index(ids, self.dims), axis=1)
        out: NDArray[np.float64] = np.asarray(self.origin) + (ijk + 0.5) * self.voxel_size
        return out


def voxel_keys(points: np.ndarray, voxel_size: float, origin: np.ndarray
               ) -> NDArray[np.int64]:
    """(N,) int64 keys of the unbounded voxel grid of ``voxel_size`` anchored at ``origin``.

    Equal keys mean the same voxel. Unlike :meth:`VoxelGrid.flat_index` nothing is clipped: the
    grid extends in every direction up to 2**20 voxels from ``origin`` (a ValueError beyond).
    """
    if not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ValueError(f"voxel_size must be a positive length, got {voxel_size}")
    p = _as_points(points)
    ijk = np.floor((p - np.asarray(origin, dtype=float).reshape(3)) / voxel_size)
    if len(ijk) and np.max(np.abs(ijk)) >= _KEY_OFFSET:
        raise ValueError(f"points lie more than 2**20 voxels of {voxel_size} m from the origin; "
                         "use a larger voxel_size or drop the outliers")
    u = (ijk.astype(np.int64) + _KEY_OFFSET)
    keys: NDArray[np.int64] = (u[:, 0] << (2 * _KEY_BITS)) | (u[:, 1] << _KEY_BITS) | u[:, 2]
    return keys


def voxelize_labels(points: np.ndarray, labels: np.ndarray, grid: VoxelGrid
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Occupied voxels and the majority label of their points (the paper's rule).

    points: (N, 3); labels: (N,) bool (e.g. visible). Points outside the grid are ignored.
    Returns (flat ids (M,) int64 sorted ascending, label (M,) bool): a voxel is True when more of
    its points are True than False. **Tie rule**: a tie (as many True as False points) gives
    True, so that a voxel half of whose points a camera sees counts as seen.
    """
    labels = np.asarray(labels, dtype=bool).reshape(-1)
    voxels, inverse = voxel_membership(points, grid)
    if len(labels) != len(inverse):
        raise ValueError(f"labels has {len(labels)} entries for {len(inverse)} points")
    return voxels, majority_visible(labels[None], inverse, len(voxels))[0]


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

    The paper's majority rule, the one place it is written: a voxel takes the label of the
    larger set of its points, and a tie gives True (a voxel half of whose points a camera sees
    counts as seen). visible: (V, N) bool point labels (e.g. visibility); inverse: (N,) voxel of
    each point (-1 = none, :func:`voxel_membership`). One sparse product counts the True points
    of every voxel in every view at once.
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


def occupancy(points: np.ndarray, grid: VoxelGrid) -> np.ndarray:
    """Boolean grid of shape ``grid.dims`` (D, D, D): True where at least one point falls."""
    flat = grid.flat_index(points)
    occ = np.zeros(grid.size, dtype=bool)
    occ[flat[flat >= 0]] = True
    return occ.reshape(grid.dims)


def occupancy_iou(pred: np.ndarray, true: np.ndarray, resolution: int = 32) -> float:
    """Intersection over union of the voxels occupied by two point sets (N, 3) and (M, 3).

    The voxel size is the edge of ``true``'s bounding cube (``VoxelGrid.bounding_cube`` with its
    default pad) divided by ``resolution``. Predicted points outside that cube still occupy
    voxels of the same unbounded grid, so a scattered prediction is penalised rather than
    clipped. An empty prediction scores 0.
    """
    true = _as_points(true, "true")
    pred = _as_points(pred, "pred")
    if len(true) == 0:
        raise ValueError("occupancy_iou needs a non-empty true point set")
    grid = VoxelGrid.bounding_cube(true, resolution)
    true_voxels = np.unique(grid.indices(true), axis=0)
    # Far-off predicted voxels are counted as rows, so no index range limits them.
    scaled = (pred - np.asarray(grid.origin)) / grid.voxel_size
    pred_voxels = np.unique(np.floor(np.clip(scaled, -2.0**62, 2.0**62)).astype(np.int64), axis=0)
    # Only predicted voxels inside the true grid can be shared; pack those as flat ids.
    inside = np.all((pred_voxels >= 0) & (pred_voxels < np.asarray(grid.dims)), axis=1)
    shared = np.intersect1d(np.ravel_multi_index(tuple(pred_voxels[inside].T), grid.dims),
                            np.ravel_multi_index(tuple(true_voxels.T), grid.dims)).size
    return float(shared / (len(pred_voxels) + len(true_voxels) - shared))


def voting_probability(point_sets: list[np.ndarray], grid: VoxelGrid) -> np.ndarray:
    """Fraction (D, D, D) of the point sets that occupy each voxel (the paper's voting scheme).

    point_sets: K arrays (N_k, 3), e.g. K single-view reconstructions. Returns float64 in [0, 1].
    """
    if len(point_sets) == 0:
        raise ValueError("voting_probability needs at least one point set")
    votes = np.zeros(grid.dims, dtype=np.float64)
    for points in point_sets:
        votes += occupancy(points, grid)
    return votes / len(point_sets)


def binary_entropy(p: np.ndarray) -> np.ndarray:
    """Entropy in bits of Bernoulli(p), elementwise: -p log2 p - (1-p) log2 (1-p); 0 at 0 and 1."""
    p = np.asarray(p, dtype=np.float64)
    if np.any((p < 0) | (p > 1)) or not np.all(np.isfinite(p)):
        raise ValueError("binary_entropy needs probabilities in [0, 1]")
    q = 1.0 - p
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -(np.where(p > 0, p * np.log2(p), 0.0) + np.where(q > 0, q * np.log2(q), 0.0))
    return h
