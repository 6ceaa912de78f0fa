"""PB-NBV's voxel structure: five voxel states inside a growing bounding box B.

Every voxel starts as *none*. Each depth image updates the voxels inside B (the paper's rules,
by ray traversal with :func:`activehof.planning.info_gain.march`):

1. a voxel holding a measured object point becomes *occupied*;
2. voxels a ray passes behind the first occupied voxel on it become *unknown* (if still none);
3. voxels a ray passes before any occupied voxel become *empty*;
4. then an unknown voxel with both an empty and an occupied voxel among its neighbours is a
   *frontier* voxel.

The paper says "spatial neighbourhood" without naming one; here all 26 voxels that touch (or
the 6 face neighbours, ``neighbourhood=6``). With 26, unknown voxels inside the object under a
slanted stretch of surface touch an occupied and, across an edge, an empty voxel and stay
frontier voxels for good; with 6 there are a fifth as many frontier voxels, but the views chosen
measured no better (docs/benchmark.md), so 26 is kept.

Two choices the paper leaves open, made here: a voxel seen free (rule 3) in a later image
leaves *unknown* for *empty* (the back of an object is unknown only until a view sees through
it), and a measured point makes any voxel occupied, not only a *none* one (measurements win).
Background pixels with a depth (the table) free their ray up to that depth; pixels without one
free it to the grid's edge.

B starts as the box of the first image's occupied voxels, stretched along that view's direction
until its diagonal doubles; after every image it grows to hold the occupied and unknown voxels
and a ball of radius gamma around each frontier voxel. B is kept in whole voxels of one fixed
grid (:func:`map_grid`).

The object rests on a table (the plane z = 0, docs/conventions.md), which the paper's turntable
setting leaves implicit: the grid's bottom face lies on the table plane, so no voxel lies under
the table or straddles it. Space under the table is never observable (the rays behind the
object would make it *unknown*, and its voxels next to the object's base frontier voxels that
draw views towards the object's underside).

Shapes: G grid voxels, R rays, S samples per ray.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from scipy import ndimage

from activehof.capture.sensor import Observation
from activehof.geometry.camera import Intrinsics, backproject_depth, rotate_vectors
from activehof.geometry.viewspace import ViewSpace
from activehof.geometry.voxels import VoxelGrid
from activehof.planning.info_gain import default_info_grid, march

_RAY_CHUNK = 4096
NEIGHBOURHOODS = {6: ndimage.generate_binary_structure(3, 1),
                  26: np.ones((3, 3, 3), dtype=bool)}
"""The frontier test's neighbourhoods: face neighbours, or every voxel touching."""


class State(IntEnum):
    """The voxel states of PB-NBV (the frontier state is derived: see :meth:`frontier`)."""

    NONE = 0
    EMPTY = 1
    OCCUPIED = 2
    UNKNOWN = 3


def map_grid(viewspace: ViewSpace, intrinsics: Intrinsics, resolution: int = 32,
             table_z: float | None = 0.0) -> VoxelGrid:
    """The map's grid: the cube around W's centre holding the largest object W frames,
    ``resolution`` voxels per edge (the info-gain map's voxel edge), with its bottom face moved
    up onto the table plane ``table_z`` (None: no table, the whole cube). The layers are kept
    whole above the table; the top one may reach past the cube."""
    full = default_info_grid(viewspace, intrinsics, resolution, floor_z=None)
    if table_z is None or full.origin[2] >= table_z:
        return full
    top = full.origin[2] + resolution * full.voxel_size
    if top <= table_z:
        raise ValueError(f"pb-nbv: the view space's map lies wholly under the table plane "
                         f"z = {table_z} m; is the object above the table?")
    layers = max(1, int(np.ceil((top - table_z) / full.voxel_size - 1e-9)))
    return VoxelGrid((full.origin[0], full.origin[1], float(table_z)), full.voxel_size,
                     (resolution, resolution, layers))


def stretch_along(lo: np.ndarray, hi: np.ndarray, direction: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The box [lo, hi] (3,) stretched along the unit ``direction`` (away from the camera)
    until its diagonal is twice as long: the extents grow by L |direction| with
    |e + L |d||^2 = 4 |e|^2, L = -e.|d| + sqrt((e.|d|)^2 + 3 |e|^2)."""
    e = np.asarray(hi, float) - np.asarray(lo, float)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    b = float(e @ np.abs(d))
    length = -b + np.sqrt(b * b + 3.0 * float(e @ e))
    shift = length * d
    return np.minimum(lo, lo + shift), np.maximum(hi, hi + shift)


class VoxelStates:
    """The five-state voxel map of one episode on a fixed grid, with its bounding box B."""

    def __init__(self, grid: VoxelGrid, gamma: int = 2, ray_stride: int = 2,
                 neighbourhood: int = 26):
        if gamma < 0 or ray_stride < 1:
            raise ValueError(f"need gamma >= 0 voxels and ray_stride >= 1 px, got {gamma}, "
                             f"{ray_stride}")
        if neighbourhood not in NEIGHBOURHOODS:
            raise ValueError(f"the frontier neighbourhood is 6 or 26 voxels, got {neighbourhood}")
        self.grid, self.gamma, self.ray_stride = grid, int(gamma), int(ray_stride)
        self.neighbourhood = int(neighbourhood)
        self.state = np.zeros(grid.dims, dtype=np.int8)
        """(D, D, D) :class:`State` of every voxel."""
        self.box: tuple[np.ndarray, np.ndarray] | None = None
        """B as voxel index bounds [lo, hi) (3,) each; None before the first image."""
        self.points = np.zeros((0, 3))
        """(N, 3) every measured object point so far (the registered cloud P_f)."""

    def in_box(self) -> np.ndarray:
        """(D, D, D) bool: the voxels inside B."""
        mask = np.zeros(self.grid.dims, dtype=bool)
        if self.box is not None:
            lo, hi = self.box
            mask[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
        return mask

    def frontier(self) -> np.ndarray:
        """(D, D, D) bool: unknown voxels in B with an empty and an occupied neighbour."""
        ring = NEIGHBOURHOODS[self.neighbourhood]
        near_empty = ndimage.binary_dilation(self.state == State.EMPTY, ring)
        near_occupied = ndimage.binary_dilation(self.state == State.OCCUPIED, ring)
        out: np.ndarray = ((self.state == State.UNKNOWN) & near_empty & near_occupied
                           & self.in_box())
        return out

    def occupied(self) -> np.ndarray:
        """(D, D, D) bool: occupied voxels in B."""
        out: np.ndarray = (self.state == State.OCCUPIED) & self.in_box()
        return out

    def integrate(self, observation: Observation) -> None:
        """Update the states and B from one depth image (module docstring)."""
        pose = np.asarray(observation.camera_to_world, dtype=np.float64)
        obj = observation.mask & (observation.depth > 0)
        points = backproject_depth(observation.depth, pose, observation.intrinsics, obj)
        self.points = np.concatenate([self.points, points])
        ids = self.grid.flat_index(points)
        occupied = np.unique(ids[ids >= 0])
        self.state.reshape(-1)[occupied] = State.OCCUPIED
        if self.box is None:
            self._start_box(occupied, pose[:3, 2])
        self._trace(observation, pose)
        self._grow_box()

    def _start_box(self, occupied: np.ndarray, direction: np.ndarray) -> None:
        if len(occupied) == 0:
            raise ValueError("pb-nbv: the first depth image holds no object point inside the "
                             "map (is the object in view, with a depth reading?)")
        ijk = np.stack(np.unravel_index(occupied, self.grid.dims), axis=1)
        lo, hi = stretch_along(ijk.min(0), ijk.max(0) + 1, direction)
        self._set_box(lo, hi)

    def _set_box(self, lo: np.ndarray, hi: np.ndarray) -> None:
        dims = np.asarray(self.grid.dims)
        self.box = (np.clip(np.floor(lo), 0, dims).astype(np.int64),
                    np.clip(np.ceil(hi), 0, dims).astype(np.int64))

    def _trace(self, observation: Observation, pose: np.ndarray) -> None:
        """Rules 2 and 3 along every ``ray_stride``-th pixel's ray, inside B."""
        s = self.ray_stride
        k = observation.intrinsics
        dirs_cam = k.ray_directions()[::s, ::s].reshape(-1, 3)
        depth = observation.depth[::s, ::s].reshape(-1).astype(np.float64)
        on_object = observation.mask[::s, ::s].reshape(-1) & (depth > 0)
        # Every ray is free up to half a voxel before its reading (the object, or a table) or
        # to the grid's edge; an object ray goes on from half a voxel behind its point, all of
        # it hidden. (Marching on through the point could step past its voxel at a corner.)
        t_hit = np.where(depth > 0, depth / dirs_cam[:, 2], np.inf)
        half = 0.5 * self.grid.voxel_size
        dirs = rotate_vectors(dirs_cam, pose[:3, :3])
        origins = np.broadcast_to(pose[:3, 3], dirs.shape)
        behind_from = origins[on_object] + dirs[on_object] * (t_hit[on_object, None] + half)
        free, hidden = [], []
        for i in range(0, len(dirs), _RAY_CHUNK):
            chunk = slice(i, i + _RAY_CHUNK)
            seen, occluded = self._split(march(self.grid, origins[chunk], dirs[chunk],
                                               t_hit[chunk] - half))
            free.append(seen)
            hidden.append(occluded)
            hidden.append(self._split(march(self.grid, behind_from[chunk],
                                            dirs[on_object][chunk],
                                            np.full(len(behind_from[chunk]), np.inf)),
                                      all_hidden=True)[1])
        flat = self.state.reshape(-1)
        seen_free = np.unique(np.concatenate(free))
        behind = np.unique(np.concatenate(hidden))
        behind = behind[flat[behind] == State.NONE]
        flat[np.setdiff1d(behind, seen_free, assume_unique=True)] = State.UNKNOWN
        seen_free = seen_free[np.isin(flat[seen_free], (State.NONE, State.UNKNOWN))]
        flat[seen_free] = State.EMPTY

    def _split(self, ids: np.ndarray, all_hidden: bool = False
               ) -> tuple[np.ndarray, np.ndarray]:
        """The voxels in B of marched rays (R, S) before / after each ray's first occupied
        voxel (all after with ``all_hidden``)."""
        flat = self.state.reshape(-1)
        valid = ids >= 0
        safe = np.where(valid, ids, 0)
        keep = valid & self.in_box().reshape(-1)[safe]
        if all_hidden:
            return np.zeros(0, np.int64), ids[keep]
        hit = valid & (flat[safe] == State.OCCUPIED)
        first = np.where(hit.any(axis=1), np.argmax(hit, axis=1), ids.shape[1])
        steps = np.arange(ids.shape[1])[None, :]
        return ids[keep & (steps < first[:, None])], ids[keep & (steps > first[:, None])]

    def _grow_box(self) -> None:
        """B grows to hold the occupied and unknown voxels and gamma-balls around frontiers."""
        assert self.box is not None  # set by the first integrate
        lo, hi = self.box[0].astype(float), self.box[1].astype(float)
        inside = self.in_box()
        for mask, pad in (((self.state == State.OCCUPIED) | (self.state == State.UNKNOWN), 0),
                          (self.frontier(), self.gamma)):
            ijk = np.argwhere(mask & inside) if pad == 0 else np.argwhere(mask)
            if len(ijk):
                lo = np.minimum(lo, ijk.min(0) - pad)
                hi = np.maximum(hi, ijk.max(0) + 1 + pad)
        # Occupied voxels measured outside B (a part first seen now) join it too.
        outside = np.argwhere((self.state == State.OCCUPIED) & ~inside)
        if len(outside):
            lo, hi = np.minimum(lo, outside.min(0)), np.maximum(hi, outside.max(0) + 1)
        self._set_box(lo, hi)
