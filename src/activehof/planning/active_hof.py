"""Active-HOF (the paper's Algorithm 1) and the greedy visibility-coverage core it shares with
the oracle baseline.

Each step: predict P with Multi-HOF from the images so far (dynamic) or from the first image
only (static); voxelize P (majority rule); X_V^{1:k} = voxels seen from every past view; score
each candidate V' by |X_V' ∩ (X − X_V^{1:k})| and take the best; stop when
|X_V^{1:k}| >= alpha |X|. When P is re-predicted, X changes, so X_V^{1:k} is recomputed from all
past views on the new P.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import trimesh

from activehof.capture.sensor import Observation, require_object_in_view
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.viewspace import ViewSpace
from activehof.geometry.voxels import VoxelGrid
from activehof.objects.mesh import sample_surface
from activehof.planning.base import check_candidates, least_crowded
from activehof.planning.coverage import CoverageState, Visibility, make_visibility
from activehof.planning.depth_fusion import DepthFusionConfig, fuse_depth, fuse_points
from activehof.planning.snapshot import PlannerSnapshot


class PredictorLike(Protocol):
    """What Active-HOF needs of :class:`activehof.model.Predictor` (duck typing)."""

    num_views: int

    def reset(self, origin: np.ndarray | None = None) -> None: ...

    def add(self, observation: Observation) -> None: ...

    def sample(self, n: int, seed: int = 0) -> np.ndarray: ...


class GreedyCoveragePlanner:
    """Greedy maximisation of newly covered voxels of a point set P (subclasses provide P).

    Subclasses set ``self._visibility`` and call :meth:`_set_points` whenever P changes.
    """

    name = "greedy-coverage"

    def __init__(self, resolution: int, reference_views: int = 0,
                 viewspace: ViewSpace | None = None, tie_tolerance: float = 0.0,
                 explore_after: float = 1.0):
        if not 0.0 <= tie_tolerance < 1.0:
            raise ValueError(f"tie_tolerance is a fraction of |X| in [0, 1), got {tie_tolerance}")
        if resolution < 2:
            raise ValueError(f"voxel resolution must be >= 2 per edge, got {resolution}")
        if reference_views and viewspace is None:
            raise ValueError("reference views need the view space they are drawn from")
        self.resolution = int(resolution)
        self.reference_views = int(reference_views)
        self.viewspace = viewspace
        self.poses: list[np.ndarray] = []
        self.points: np.ndarray | None = None
        self.state: CoverageState | None = None
        self.last_gains: np.ndarray | None = None
        self.tie_tolerance = float(tie_tolerance)
        self.explore_after = float(explore_after)
        self._visibility: Visibility | None = None

    def _set_points(self, points: np.ndarray) -> None:
        """Voxelize a new P and recompute X_V^{1:k} from all past views on it."""
        points = np.asarray(points, dtype=np.float64)
        grid = VoxelGrid.bounding_cube(points, self.resolution)
        past = self._visibility(points, np.stack(self.poses))
        reference = None
        if self.reference_views:
            ref_poses = self.viewspace.poses(self.viewspace.fibonacci(self.reference_views))
            reference = self._visibility(points, ref_poses)
        self.points = points
        self.state = CoverageState.build(points, grid, past, reference)

    def _add_view(self, pose: np.ndarray) -> None:
        self.poses.append(np.asarray(pose, dtype=np.float64))
        self.state.add(self._visibility(self.points, pose[None]))

    def next_view(self, candidates: np.ndarray) -> int:
        """argmax over candidates (n, 4, 4) of newly covered voxels, ties broken by spread.

        Ties go to the tied candidate farthest in angle from every view taken so far. Once the
        own coverage estimate has reached ``explore_after`` (the planner believes it is done,
        yet the episode goes on: `--stop true`), gains within ``tie_tolerance`` x |X| of the
        best count as ties too. Algorithm 1 is unchanged up to its own stopping point; past
        it, chasing the last few predicted voxels re-picks near-duplicate views of an object
        whose prediction is wrong, while spreading keeps exploring W (measured: docs/planning.md).
        """
        if self.state is None:
            raise RuntimeError(f"{self.name}: call reset(first_observation) before next_view")
        candidates = check_candidates(candidates)
        self.last_gains = self.state.gains(self._visibility(self.points, candidates))
        tolerance = 0.0
        if self.tie_tolerance and self.state.fraction >= self.explore_after:
            tolerance = self.tie_tolerance * max(self.state.num_target, 1)
        tied = np.flatnonzero(self.last_gains >= self.last_gains.max() - tolerance)
        if len(tied) == 1 or not self.poses:
            return int(tied[0])
        # Every camera looks at W's centre, so the angle between optical axes (+z columns) is the
        # angle between the views' directions from the centre.
        return int(tied[least_crowded(candidates[tied, :3, 2],
                                      np.stack([p[:3, 2] for p in self.poses]))])

    def predicted_coverage(self) -> float | None:
        """|X_V^{1:k}| / |X| on the current P."""
        return None if self.state is None else self.state.fraction

    def snapshot(self) -> PlannerSnapshot | None:
        """What the planner believes now: P, its covered and uncovered target voxels."""
        if self.state is None:
            return None
        centres = self.state.grid.centers(self.state.voxels)
        target = self.state.target
        return PlannerSnapshot(points=self.points.copy(),
                               covered_voxels=centres[target & self.state.covered],
                               uncovered_voxels=centres[target & ~self.state.covered],
                               voxel_size=float(self.state.grid.voxel_size))


@dataclass
class ActiveHOFConfig:
    """Settings of Active-HOF."""

    dynamic: bool = True
    """Re-predict P from all images after every view (True) or keep the first prediction."""
    n_points: int = 4096
    """Points of P at every prediction: sampled from the predictor (with ``depth_fusion``:
    from the depth-corrected surface)."""
    resolution: int = 24
    """Voxels per edge of P's bounding cube."""
    visibility: str = "fast"
    """Point-set visibility: "fast" (batched z-buffer) or "hpr" (Katz et al., the paper).
    With ``depth_fusion`` the visibility is exact ray casting against the corrected mesh."""
    reference_views: int = 64
    """X keeps only voxels seen from one of this many Fibonacci views of W (the paper's
    externally-visible assumption: "our algorithm can cover only the visible points"), so the
    coverage estimate can reach 1. 0 = X is every voxel of P, Algorithm 1 to the letter."""
    seed: int = 0
    """Seed of the predictor's point samples (same seed = same P for the same images)."""
    tie_tolerance: float = 0.05
    """Past ``explore_after``, gains within this fraction of |X| of the best are ties, broken
    by spread over W (0 = exact ties only)."""
    explore_after: float = 1.0
    """Own coverage estimate from which near-ties count (make_planner sets the target α)."""
    depth_fusion: DepthFusionConfig | None = None
    """Correct P with the measured depth of every image so far (planning/depth_fusion.py);
    None = Algorithm 1, which uses the masked RGB images only."""


class ActiveHOFPlanner(GreedyCoveragePlanner):
    """Algorithm 1 driven by a Multi-HOF predictor (dynamic or static prediction)."""

    def __init__(self, predictor: PredictorLike, viewspace: ViewSpace,
                 config: ActiveHOFConfig | None = None):
        self.config = config or ActiveHOFConfig()
        super().__init__(self.config.resolution, self.config.reference_views, viewspace,
                         self.config.tie_tolerance, self.config.explore_after)
        if self.config.visibility not in ("fast", "hpr"):
            raise ValueError(f"Active-HOF visibility must be 'fast' or 'hpr', got "
                             f"{self.config.visibility!r} (exact needs the true mesh)")
        if self.config.n_points < 16:
            raise ValueError(f"n_points must be >= 16, got {self.config.n_points}")
        self.predictor = predictor
        self.name = "active-hof" if self.config.dynamic else "active-hof-static"
        if self.config.depth_fusion is not None:
            self.name += "-depth"
        # Static mode plans on the first prediction; later images wait for the reconstruction.
        self._unused: list[Observation] = []
        # Depth fusion re-reads every image so far; Algorithm 1 keeps none.
        self._observations: list[Observation] = []
        self._prediction: np.ndarray | None = None
        self.belief: trimesh.Trimesh | None = None
        """With depth fusion: the corrected surface P was last sampled from (else None)."""

    def reset(self, observation: Observation) -> None:
        require_object_in_view(observation)
        if self.config.depth_fusion is None:
            self._visibility = make_visibility(self.config.visibility, observation.intrinsics)
        self.poses = [np.asarray(observation.camera_to_world, dtype=np.float64)]
        self._unused = []
        self._observations = [observation] if self.config.depth_fusion is not None else []
        self.predictor.reset(origin=self.viewspace.object_origin)
        self.predictor.add(observation)
        self._prediction = self._predict()
        self._plan_on_prediction()

    def update(self, observation: Observation) -> None:
        require_object_in_view(observation)
        if self.state is None:
            raise RuntimeError(f"{self.name}: call reset(first_observation) before update")
        if self.config.depth_fusion is not None:
            self._observations.append(observation)
        if self.config.dynamic:
            self.predictor.add(observation)
            self._prediction = self._predict()
        else:
            self._unused.append(observation)
        if self.config.dynamic or self.config.depth_fusion is not None:
            self.poses.append(np.asarray(observation.camera_to_world, dtype=np.float64))
            self._plan_on_prediction()
        else:
            self._add_view(observation.camera_to_world)

    def _plan_on_prediction(self) -> None:
        """P = the prediction (Algorithm 1), or points of the prediction corrected by the
        images' depth, whose visibility is then exact ray casting against that surface."""
        fusion = self.config.depth_fusion
        if fusion is None:
            self._set_points(self._prediction)
            return
        self.belief = fuse_depth(self._prediction, self._observations, fusion)
        self._visibility = make_visibility("exact", self._observations[0].intrinsics,
                                           MeshRaycaster(self.belief))
        self._set_points(sample_surface(self.belief, self.config.n_points,
                                        seed=self.config.seed)[0])

    def _predict(self) -> np.ndarray:
        fusion = self.config.depth_fusion
        n = self.config.n_points if fusion is None else fusion.predicted_points
        points = np.asarray(self.predictor.sample(n, seed=self.config.seed))
        if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
            raise ValueError(f"the predictor returned {points.shape} points (or non-finite "
                             "ones); expected finite (n, 3) world-frame points")
        return points

    def reconstruction(self, n: int, seed: int = 0) -> np.ndarray:
        """A high-resolution reconstruction (n, 3) from every image taken so far.

        In static mode the images taken after the first are given to the predictor now (the
        plan already made keeps using the first prediction). With depth fusion the prediction
        is corrected by the images' depth (:func:`~activehof.planning.depth_fusion.fuse_points`).
        """
        for observation in self._unused:
            self.predictor.add(observation)
        self._unused = []
        points = np.asarray(self.predictor.sample(n, seed=seed))
        if self.config.depth_fusion is None:
            return points
        return fuse_points(points, self._observations, n, seed, self.config.depth_fusion)
