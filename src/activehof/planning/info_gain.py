"""The information-gain baseline: a log-odds occupancy grid and Delmerico et al.'s metrics.

Every voxel starts at p = 0.5 (no prior). Each true depth image updates the grid with Bayesian
log-odds (Thrun et al. 2005), assuming independent voxels: the voxel at each object pixel's
depth gets the hit update, the voxels its ray passes before it the miss update (rays of
background pixels are free up to their depth or the grid's edge), with OctoMap's precedence
(a voxel hit in this image is not also freed) and clamping. Candidate views are scored by casting
a coarse grid of rays through the map, each ray ending at its first occupied voxel, with one of
the volumetric information metrics compared by Delmerico et al. 2018 (after Isler et al. 2016):

* ``occlusion-aware``: sum over voxels of P_vis(x) H(x), P_vis(x) = prod of (1 - p) before x;
* ``unobserved-voxel``: sum of P_vis(x) over never-observed voxels;
* ``rear-side-voxel``: number of rays that reach an occupied voxel straight after unobserved
  space (the rear side of a surface seen so far);
* ``rear-side-entropy``: sum of P_vis(x) H(x) over the unobserved run just before such a rear
  surface;
* ``average-entropy``: mean entropy of all voxels the rays traverse.

Rays are marched at steps of a third of a voxel (consecutive samples in one voxel count once).
Shapes: R rays, S samples per ray, G grid voxels, n candidates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from activehof.capture.sensor import Observation, require_object_in_view
from activehof.geometry.camera import Intrinsics, rotate_vectors
from activehof.geometry.viewspace import ViewSpace
from activehof.geometry.voxels import VoxelGrid, binary_entropy
from activehof.planning.base import check_candidates, view_space_half_extent

# Rays marched at once when integrating an image (bounds the (R, S, 3) sample array).
_RAY_CHUNK = 4096

InfoGainMetric = Literal["occlusion-aware", "unobserved-voxel", "rear-side-voxel",
                         "rear-side-entropy", "average-entropy"]
"""The information metrics (docstring above)."""
METRICS: tuple[str, ...] = get_args(InfoGainMetric)


def logit(p: float) -> float:
    return float(np.log(p / (1.0 - p)))


@dataclass(frozen=True)
class LogOddsConfig:
    """Sensor model and clamping of the occupancy map (OctoMap's usual values)."""

    p_hit: float = 0.7
    """P(occupied | the voxel is a ray's end point)."""
    p_miss: float = 0.4
    """P(occupied | a ray passes through the voxel)."""
    p_min: float = 0.12
    """Lower clamp of every voxel's probability (keeps the map able to change)."""
    p_max: float = 0.97
    """Upper clamp."""
    p_occupied: float = 0.5
    """A voxel counts as occupied when its probability is above this."""

    def __post_init__(self) -> None:
        if not 0 < self.p_min < self.p_miss < 0.5 < self.p_hit < self.p_max < 1:
            raise ValueError("log-odds model needs 0 < p_min < p_miss < 0.5 < p_hit < p_max < 1")


def march(grid: VoxelGrid, origins: np.ndarray, directions: np.ndarray, t_max: np.ndarray,
          step_fraction: float = 1 / 3) -> np.ndarray:
    """Voxels along rays: (R, S) flat ids, -1 for padding, outside the grid or repeated.

    origins (R, 3), unit directions (R, 3), t_max (R,) metres (inf = to the grid's edge).
    Samples every ``step_fraction`` voxel from where each ray enters the grid to where it
    leaves or reaches t_max (exclusive); a voxel sampled twice in a row is listed once.
    """
    lo = np.asarray(grid.origin)
    hi = lo + grid.side
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / directions
        t1, t2 = (lo - origins) * inv, (hi - origins) * inv
    t_near = np.nanmax(np.minimum(t1, t2), axis=1).clip(min=0.0)
    t_far = np.minimum(np.nanmin(np.maximum(t1, t2), axis=1), t_max)
    step = grid.voxel_size * step_fraction
    length = np.where(t_far > t_near, t_far - t_near, 0.0)
    n_samples = int(np.ceil(length.max() / step)) if len(length) else 0
    if n_samples == 0:
        return np.full((len(origins), 0), -1, dtype=np.int64)
    t = (t_near[:, None] + (np.arange(n_samples) + 0.5) * step).astype(np.float32)
    inside_ray = t < t_far[:, None]
    # Voxel coordinates straight from the ray parameters (float32: this is the hot loop).
    start = ((origins - lo) / grid.voxel_size).astype(np.float32)
    slope = (directions / grid.voxel_size).astype(np.float32)
    ijk = np.floor(start[:, None, :] + t[..., None] * slope[:, None, :]).astype(np.int64)
    dims = np.asarray(grid.dims)
    inside_ray &= np.all((ijk >= 0) & (ijk < dims), axis=-1)
    ids = (ijk[..., 0] * dims[1] + ijk[..., 1]) * dims[2] + ijk[..., 2]
    ids[~inside_ray] = -1
    repeat = np.zeros_like(inside_ray)
    repeat[:, 1:] = ids[:, 1:] == ids[:, :-1]
    ids[repeat] = -1
    out: np.ndarray = ids
    return out


class LogOddsGrid:
    """An occupancy grid of log-odds, updated from depth images."""

    def __init__(self, grid: VoxelGrid, config: LogOddsConfig | None = None):
        self.grid = grid
        self.config = config or LogOddsConfig()
        self.logodds = np.zeros(grid.size)
        """(G,) log-odds of occupancy; 0 is the p = 0.5 prior."""
        self.observed = np.zeros(grid.size, dtype=bool)
        """(G,) the voxel has had at least one update."""
        c = self.config
        self._l_hit, self._l_miss = logit(c.p_hit), logit(c.p_miss)
        self._l_min, self._l_max = logit(c.p_min), logit(c.p_max)

    @property
    def probability(self) -> np.ndarray:
        """(G,) occupancy probability of every voxel."""
        return 1.0 / (1.0 + np.exp(-self.logodds))

    def update(self, hit_ids: np.ndarray, free_ids: np.ndarray) -> None:
        """One scan's update: hit voxels get l_hit, the other passed voxels l_miss, clamped.

        Ids are flat voxel ids (-1 entries are ignored); each voxel is updated once per scan
        and a hit takes precedence over a miss.
        """
        hit = np.unique(hit_ids[hit_ids >= 0])
        free = np.setdiff1d(np.unique(free_ids[free_ids >= 0]), hit, assume_unique=True)
        self.logodds[hit] += self._l_hit
        self.logodds[free] += self._l_miss
        np.clip(self.logodds, self._l_min, self._l_max, out=self.logodds)
        self.observed[hit] = True
        self.observed[free] = True

    def integrate(self, observation: Observation, stride: int = 1) -> None:
        """Update from an observation's depth and mask, every ``stride``-th pixel.

        Object pixels (mask and depth > 0) end in a hit; other pixels free their ray up to
        their depth (a table, say) or to the grid's edge.
        """
        k = observation.intrinsics
        dirs_cam = k.ray_directions()[::stride, ::stride].reshape(-1, 3)
        depth = observation.depth[::stride, ::stride].reshape(-1).astype(np.float64)
        on_object = observation.mask[::stride, ::stride].reshape(-1) & (depth > 0)
        pose = observation.camera_to_world
        dirs = rotate_vectors(dirs_cam, pose[:3, :3])
        origins = np.broadcast_to(pose[:3, 3], dirs.shape)
        t_depth = np.where(depth > 0, depth / dirs_cam[:, 2], np.inf)
        hits = self.grid.flat_index(origins[on_object] + dirs[on_object]
                                    * t_depth[on_object, None])
        # The ray stops half a voxel short of its end point: that voxel is the hit.
        t_free = t_depth - 0.5 * self.grid.voxel_size
        free = [march(self.grid, origins[i:i + _RAY_CHUNK], dirs[i:i + _RAY_CHUNK],
                      t_free[i:i + _RAY_CHUNK]).reshape(-1)
                for i in range(0, len(dirs), _RAY_CHUNK)]
        self.update(hits, np.concatenate(free))

    def entropy(self) -> np.ndarray:
        """(G,) binary entropy in bits of every voxel."""
        return binary_entropy(self.probability)

    def gain(self, camera_to_world: np.ndarray, intrinsics: Intrinsics, metric: str) -> float:
        """Expected information of one candidate pose (4, 4) under ``metric`` (see METRICS)."""
        if metric not in METRICS:
            raise ValueError(f"unknown information metric {metric!r}; use one of {METRICS}")
        dirs = rotate_vectors(intrinsics.ray_directions().reshape(-1, 3), camera_to_world[:3, :3])
        origins = np.broadcast_to(camera_to_world[:3, 3], dirs.shape)
        ids = march(self.grid, origins, dirs, np.full(len(dirs), np.inf))
        valid = ids >= 0
        safe = np.where(valid, ids, 0)
        p = np.where(valid, self.probability[safe], 0.0)
        known = valid & self.observed[safe]
        occupied = known & (p > self.config.p_occupied)
        # Each ray ends at (and includes) its first occupied voxel.
        s = np.arange(ids.shape[1])[None, :]
        has_end: np.ndarray = np.asarray(occupied.any(axis=1))
        end = np.where(has_end, np.argmax(occupied, axis=1), ids.shape[1])
        traversed = valid & (s <= end[:, None])
        free_prob = np.where(traversed, 1.0 - p, 1.0)
        p_vis = np.cumprod(np.concatenate([np.ones((len(ids), 1)), free_prob[:, :-1]], axis=1),
                           axis=1)
        h = np.where(traversed, binary_entropy(p), 0.0)
        unknown = traversed & ~known
        if metric == "occlusion-aware":
            return float((p_vis * h).sum())
        if metric == "unobserved-voxel":
            return float((p_vis * unknown).sum())
        if metric == "average-entropy":
            return float(h.sum() / max(int(traversed.sum()), 1))
        # Rear side: the unobserved run just before each ray's end point.
        before_end = traversed & (s < end[:, None])
        last_known = np.where(known & before_end, s, -1).max(axis=1)
        run = unknown & before_end & (s > last_known[:, None]) & has_end[:, None]
        if metric == "rear-side-voxel":
            return float(run.any(axis=1).sum())
        return float((p_vis * h * run).sum())


def default_info_grid(viewspace: ViewSpace, intrinsics: Intrinsics, resolution: int = 32,
                      floor_z: float | None = 0.0) -> VoxelGrid:
    """The map's grid: the cube around W's centre holding the largest object W frames
    (:func:`view_space_half_extent`), ``resolution`` voxels per edge, cut at the table
    plane ``floor_z`` (None = no table) so that space under the table is not explored."""
    half = view_space_half_extent(viewspace, intrinsics)
    full = VoxelGrid.cube(np.asarray(viewspace.center), 2 * half, resolution)
    if floor_z is None or full.origin[2] >= floor_z:
        return full
    skip = int(np.floor((floor_z - full.origin[2]) / full.voxel_size))
    dz = max(1, resolution - skip)
    origin = (full.origin[0], full.origin[1], full.origin[2] + skip * full.voxel_size)
    return VoxelGrid(origin, full.voxel_size, (resolution, resolution, dz))


class InfoGainPlanner:
    """Next view = the candidate with the largest expected information on the log-odds map."""

    def __init__(self, viewspace: ViewSpace, metric: str = "rear-side-entropy",
                 resolution: int = 32, config: LogOddsConfig | None = None,
                 ray_stride: int = 4, integrate_stride: int = 1, floor_z: float | None = 0.0,
                 name: str = "info-gain"):
        if metric not in METRICS:
            raise ValueError(f"unknown information metric {metric!r}; use one of {METRICS}")
        if ray_stride < 1 or integrate_stride < 1:
            raise ValueError("ray strides must be >= 1 pixel")
        self.viewspace, self.metric, self.resolution = viewspace, metric, int(resolution)
        self.config, self.floor_z = config, floor_z
        self.ray_stride, self.integrate_stride = int(ray_stride), int(integrate_stride)
        self.name = name
        """The registry's name, whatever the metric (records match ``--planner``; the metric
        is the episode settings' ``ig_metric``)."""
        self.map: LogOddsGrid | None = None
        self.last_gains: np.ndarray | None = None
        self._ray_intrinsics: Intrinsics | None = None

    def reset(self, observation: Observation) -> None:
        require_object_in_view(observation)
        k = observation.intrinsics
        grid = default_info_grid(self.viewspace, k, self.resolution, self.floor_z)
        self.map = LogOddsGrid(grid, self.config)
        # Candidates are scored with a coarser camera of the same field of view.
        self._ray_intrinsics = k.resized(max(1, k.width // self.ray_stride),
                                         max(1, k.height // self.ray_stride))
        self.map.integrate(observation, self.integrate_stride)

    def update(self, observation: Observation) -> None:
        require_object_in_view(observation)
        if self.map is None:
            raise RuntimeError("info-gain: call reset(first_observation) before update")
        self.map.integrate(observation, self.integrate_stride)

    def next_view(self, candidates: np.ndarray) -> int:
        if self.map is None:
            raise RuntimeError("info-gain: call reset(first_observation) before next_view")
        candidates = check_candidates(candidates)
        rays = self._ray_intrinsics
        assert rays is not None  # set with the map in reset
        self.last_gains = np.array([self.map.gain(pose, rays, self.metric)
                                    for pose in candidates])
        return int(np.argmax(self.last_gains))

    def predicted_coverage(self) -> float | None:
        """None: a local information map has no estimate of the object's surface coverage."""
        return None
