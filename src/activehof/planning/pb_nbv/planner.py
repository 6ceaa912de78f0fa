"""The PB-NBV planner (Jia et al., RA-L 2025), re-implemented from the paper's method section.

Each depth image updates the five-state voxel map (:mod:`.voxel_states`). The occupied and
the frontier voxels are each clustered by a Gaussian mixture whose number of components
T in [1, T_max] minimises the BIC (scikit-learn, EM); every cluster becomes the minimum-volume
ellipsoid enclosing its voxels (:func:`.ellipsoids.mvee`, over the voxels' corners so that a
flat cluster still has volume). A candidate view is scored without ray casting: its ellipsoids
are ranked by the depth of their centres in the camera (nearest first, r = 0, 1, ...), each is
projected through its dual quadric and its pixel count L weighted by 0.5^r, and

    F = sum over frontier ellipsoids of 0.5^r L  -  sum over occupied ellipsoids of 0.5^r L.

The next view is the best F within the sectors the global partitioning strategy allows
(:mod:`.partition`, beta longitude sectors).

What follows this project rather than the paper: the candidates are the episode's (the same
for every planner: W's hemisphere, each camera looking at W's centre, W's radius sized to frame
the object, as the paper's R = d_c + d_b does; the paper's are 800 on alpha parallels, looking
at B's centre), and the voxel edge is the info-gain map's, scaled to the object like every grid
of this project: 32 voxels across the cube that holds the largest object W frames
(:func:`.voxel_states.map_grid`, whose floor is the table plane), i.e. the object's bounding
radius / 16 (about 6 mm for a 20 cm object; the paper used 3 cm voxels in simulation and 1 cm
on its robot). The frontier test uses all 26 neighbours (the paper names none; 6 measured no better:
docs/benchmark.md). T ranges
over [1, T_max] (the paper writes [0, T_max]; a mixture of no component fits nothing) and is fit
on at most ``max_samples`` voxels; one voxel alone is one cluster. T_max = 10 and beta = 4 are
the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits  # type: ignore[import-untyped]

from activehof.capture.sensor import Observation, require_object_in_view
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace
from activehof.geometry.voxels import VoxelGrid
from activehof.planning.base import check_candidates
from activehof.planning.pb_nbv.ellipsoids import Ellipsoid, mvee, pixel_grid, projected_pixels
from activehof.planning.pb_nbv.partition import choose, sectors
from activehof.planning.pb_nbv.voxel_states import VoxelStates, map_grid

_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=float)


@dataclass(frozen=True)
class PBNBVConfig:
    """Settings of PB-NBV (the paper's T_max and beta, and this project's grid)."""

    t_max: int = 10
    """Most Gaussian components (ellipsoids) per voxel kind."""
    beta: int = 4
    """Longitude sectors of the global partitioning strategy (1 = greedy over all views)."""
    resolution: int = 32
    """Voxels per edge of the map's cube (module docstring)."""
    neighbourhood: int = 26
    """Neighbours of the frontier test: 26 (every voxel touching) or 6 (faces only)."""
    table_z: float | None = 0.0
    """Height of the table plane the object rests on (the map's floor); None: no table."""
    gamma: int = 2
    """Radius, in voxels, of the ball around each frontier voxel that B grows to hold."""
    ray_stride: int = 2
    """Every this many pixels' rays update the map."""
    score_stride: int = 2
    """Candidates are scored on an image this many times coarser (the same field of view)."""
    max_samples: int = 2000
    """At most this many voxels of one kind enter the mixture fit (a seeded subsample)."""
    seed: int = 0
    """Seeds the mixtures' EM initialisation (same seed = same episode)."""

    def __post_init__(self) -> None:
        if self.t_max < 1 or self.beta < 1:
            raise ValueError(f"pb-nbv needs t_max >= 1 and beta >= 1, got {self.t_max}, "
                             f"{self.beta}")
        if min(self.resolution, self.ray_stride, self.score_stride, self.max_samples) < 1:
            raise ValueError("pb-nbv: resolution, strides and max_samples must be >= 1")


def fit_ellipsoids(voxels: np.ndarray, grid: VoxelGrid, t_max: int, seed: int = 0,
                   max_samples: int = 2000) -> list[Ellipsoid]:
    """The ellipsoids of one voxel kind: flat ids (M,) -> GMM with T by BIC -> one MVEE per
    cluster (none for no voxels)."""
    if len(voxels) == 0:
        return []
    ijk = np.stack(np.unravel_index(voxels, grid.dims), axis=1).astype(float)
    rng = np.random.default_rng(seed)
    sample = ijk if len(ijk) <= max_samples else ijk[rng.choice(len(ijk), max_samples, False)]
    best: GaussianMixture | None = None
    best_bic = np.inf
    # Fitted in voxel units (the covariance floor is then a fixed share of a voxel), on one
    # BLAS thread: 3x3 solves on many threads of a busy machine were 100x slower.
    # A mixture needs two distinct voxels; one alone is its own cluster (its cube's MVEE).
    distinct = len(np.unique(sample, axis=0))
    t_top = min(t_max, distinct) if distinct > 1 else 0
    with threadpool_limits(1):
        for t in range(1, t_top + 1):
            gmm = GaussianMixture(t, covariance_type="full", reg_covar=1e-3,
                                  init_params="k-means++", random_state=seed)
            gmm.fit(sample)
            bic = float(gmm.bic(sample))
            if bic < best_bic:
                best, best_bic = gmm, bic
    labels = best.predict(ijk) if best is not None else np.zeros(len(ijk), dtype=np.int64)
    out = []
    for label in np.unique(labels):
        corners = (ijk[labels == label][:, None, :] + _CORNERS[None]).reshape(-1, 3)
        e = mvee(np.unique(corners, axis=0))
        size = grid.voxel_size
        out.append(Ellipsoid(np.asarray(grid.origin) + e.center * size, e.shape / size ** 2))
    return out


def view_score(pose: np.ndarray, frontier: list[Ellipsoid], occupied: list[Ellipsoid],
               intrinsics: Intrinsics, pixels: np.ndarray | None = None) -> float:
    """F of one camera pose (4, 4): depth-rank-weighted pixel counts, frontier minus occupied."""
    both = [(e, 1.0) for e in frontier] + [(e, -1.0) for e in occupied]
    if not both:
        return 0.0
    eye, axis = pose[:3, 3], pose[:3, 2]
    depth = np.array([float(axis @ (e.center - eye)) for e, _ in both])
    rank = np.empty(len(both), dtype=np.int64)
    rank[np.argsort(depth, kind="stable")] = np.arange(len(both))
    return float(sum(sign * 0.5 ** r * projected_pixels(e, pose, intrinsics, pixels)
                     for (e, sign), r in zip(both, rank, strict=True)))


class PBNBVPlanner:
    """PB-NBV: the module docstring. ``last_gains`` holds each candidate's F."""

    def __init__(self, viewspace: ViewSpace, config: PBNBVConfig | None = None,
                 name: str = "pb-nbv"):
        self.viewspace, self.config, self.name = viewspace, config or PBNBVConfig(), name
        self.states: VoxelStates | None = None
        self.ellipsoids: tuple[list[Ellipsoid], list[Ellipsoid]] = ([], [])
        """(frontier, occupied) ellipsoids after the last image."""
        self.last_gains: np.ndarray | None = None
        self.poses: list[np.ndarray] = []
        self._score_intrinsics: Intrinsics | None = None
        self._pixels: np.ndarray | None = None

    def reset(self, observation: Observation) -> None:
        require_object_in_view(observation)
        c, k = self.config, observation.intrinsics
        grid = map_grid(self.viewspace, k, c.resolution, c.table_z)
        self.states = VoxelStates(grid, c.gamma, c.ray_stride, c.neighbourhood)
        self._score_intrinsics = k.resized(max(1, k.width // c.score_stride),
                                           max(1, k.height // c.score_stride))
        self._pixels = pixel_grid(self._score_intrinsics)
        self.poses, self.last_gains = [], None
        self._take(observation)

    def update(self, observation: Observation) -> None:
        require_object_in_view(observation)
        if self.states is None:
            raise RuntimeError("pb-nbv: call reset(first_observation) before update")
        self._take(observation)

    def _take(self, observation: Observation) -> None:
        assert self.states is not None
        self.poses.append(np.asarray(observation.camera_to_world, dtype=np.float64))
        self.states.integrate(observation)
        c, grid = self.config, self.states.grid
        frontier = np.flatnonzero(self.states.frontier())
        occupied = np.flatnonzero(self.states.occupied())
        self.ellipsoids = (fit_ellipsoids(frontier, grid, c.t_max, c.seed, c.max_samples),
                           fit_ellipsoids(occupied, grid, c.t_max, c.seed, c.max_samples))

    def next_view(self, candidates: np.ndarray) -> int:
        if self.states is None or self._score_intrinsics is None:
            raise RuntimeError("pb-nbv: call reset(first_observation) before next_view")
        candidates = check_candidates(candidates)
        frontier, occupied = self.ellipsoids
        self.last_gains = np.array([view_score(pose, frontier, occupied,
                                               self._score_intrinsics, self._pixels)
                                    for pose in candidates])
        center, beta = np.asarray(self.viewspace.center), self.config.beta
        scanned = {int(s) for s in sectors(np.stack([p[:3, 3] for p in self.poses]), center,
                                           beta)}
        return choose(self.last_gains, sectors(candidates[:, :3, 3], center, beta), scanned,
                      beta)

    def predicted_coverage(self) -> float | None:
        """None: PB-NBV has no estimate of the surface coverage (it runs a fixed view count)."""
        return None

    def reconstruction(self, n: int, seed: int = 0) -> np.ndarray:
        """(n, 3) points drawn from the measured cloud P_f (PB-NBV's reconstruction)."""
        if self.states is None or len(self.states.points) == 0:
            raise RuntimeError("pb-nbv: no image taken yet, nothing to reconstruct")
        pts = self.states.points
        rng = np.random.default_rng(seed)
        out: np.ndarray = pts[rng.choice(len(pts), n, replace=len(pts) < n)]
        return out
