"""The field's measures of an episode: point coverage at 5 mm, coverage after k views, its AUC,
the final reconstruction's Chamfer-L1 and F-score, time per view and camera path length.

**Point coverage** is PB-NBV's (RA-L 2025): the share of 10,000 points sampled uniformly by area
on the whole true mesh that have an observed point within tau = 5 mm. The observed points are
the object pixels of the depth images taken, back-projected (:attr:`PointCoverage.depth`); for
a planner that reads only RGB there is no measured cloud, so its observed points are the true
surface samples its views see by exact ray casting, inside the image
(:attr:`PointCoverage.seen`; the benchmark reports this one for planners that do not read depth).
Our objects keep their real size in metres (normalising only moves them onto the table, z = 0,
centred in x/y), as PB-NBV's Stanford / Linemod / HomebrewedDB objects do, so 5 mm stays 5 mm
(0.25 to 2 % of our objects' 0.08-0.26 m extents; a 128 px image samples them every 1-3 mm).

**Coverage after k views** reads a per-view curve at view k; an episode that stopped earlier
(its true coverage reached its target) keeps its last value. **AUC** is the curve's mean over
views 1..budget (GenNBV's and Hestia's area under the coverage curve, in [0, 1]).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from activehof.capture.sensor import Observation
from activehof.geometry.camera import backproject_depth
from activehof.geometry.visibility import exact_visibility
from activehof.model.metrics import point_metrics
from activehof.objects.mesh import sample_surface
from activehof.planning.base import Planner
from activehof.planning.belief import HoldsBelief, Reconstructing
from activehof.planning.ground_truth import GroundTruth

POINT_COVERAGE_POINTS = 10_000
"""Points sampled on the true mesh (PB-NBV's 10,000)."""
POINT_COVERAGE_TAU = 0.005
"""Distance within which a sampled point counts as observed, metres (PB-NBV's 5 mm)."""
RECONSTRUCTION_POINTS = 4096
"""Points drawn from a planner's final reconstruction for Chamfer-L1 and F-score."""


def _within(points: np.ndarray, observed: np.ndarray, tau: float) -> np.ndarray:
    """(N,) bool: each point has an observed point (M, 3) within ``tau``."""
    if len(observed) == 0:
        return np.zeros(len(points), dtype=bool)
    distance = cKDTree(observed).query(points, distance_upper_bound=tau)[0]
    near: np.ndarray = distance <= tau
    return near


class PointCoverage:
    """PB-NBV's point coverage of one episode, both ways (module docstring), view by view."""

    def __init__(self, ground_truth: GroundTruth, n_points: int = POINT_COVERAGE_POINTS,
                 tau: float = POINT_COVERAGE_TAU, seed: int = 0):
        if n_points < 1 or not tau > 0:
            raise ValueError(f"point coverage needs n_points >= 1 and tau > 0 metres, got "
                             f"{n_points}, {tau}")
        self.ground_truth, self.tau = ground_truth, float(tau)
        self.points = sample_surface(ground_truth.mesh, n_points, seed=seed)[0]
        """(N, 3) the samples of the whole true mesh coverage is measured on."""
        self._depth = np.zeros(len(self.points), dtype=bool)
        self._seen = np.zeros(len(self.points), dtype=bool)
        self._seen_near = np.zeros(len(self.points), dtype=bool)
        self._has_depth = False

    def add(self, observation: Observation) -> tuple[float | None, float]:
        """Take in one view; returns (depth coverage or None without any depth reading yet,
        seen coverage) after it."""
        pose = np.asarray(observation.camera_to_world, dtype=np.float64)
        cloud = backproject_depth(observation.depth, pose, observation.intrinsics,
                                  observation.mask)
        if len(cloud):
            self._has_depth = True
            self._depth |= _within(self.points, cloud, self.tau)
        visible = exact_visibility(self.ground_truth.raycaster, self.points, pose[None],
                                   observation.intrinsics)[0]
        new = visible & ~self._seen
        self._seen |= visible
        self._seen_near |= _within(self.points, self.points[new], self.tau)
        depth = float(self._depth.mean()) if self._has_depth else None
        return depth, float(self._seen_near.mean())


def final_reconstruction(planner: Planner, n: int = RECONSTRUCTION_POINTS, seed: int = 0
                         ) -> np.ndarray | None:
    """(n, 3) the planner's reconstruction from every image taken: its belief's (Active-HOF's
    prediction, carved or depth-corrected), or its own (PB-NBV's measured cloud); None for
    planners that make none (random, uniform, info-gain, the true-surface baselines)."""
    belief = planner.belief if isinstance(planner, HoldsBelief) else None
    if isinstance(belief, Reconstructing):
        return np.asarray(belief.reconstruction(n, seed=seed), dtype=np.float64)
    if isinstance(planner, Reconstructing):
        return np.asarray(planner.reconstruction(n, seed=seed), dtype=np.float64)
    return None


def reconstruction_scores(points: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Chamfer-L1 (metres) and F-score (threshold 1 % of the true bounding-box diagonal, the
    project's convention: :mod:`activehof.model.metrics`) of points (n, 3) against the true
    surface samples (N, 3)."""
    m = point_metrics(points, truth)
    return {"chamfer_l1": m.chamfer_l1, "fscore": m.fscore, "precision": m.precision,
            "recall": m.recall, "tau": m.tau}


def value_at(curve: Sequence[float] | None, k: int) -> float | None:
    """The curve's value after view k (1-based); past its end its last value; None for none."""
    if not curve or k < 1:
        return None
    return float(curve[min(k, len(curve)) - 1])


def curve_auc(curve: Sequence[float] | None, budget: int) -> float | None:
    """Mean of the curve over views 1..budget, carried at its last value past its end."""
    if not curve or budget < 1:
        return None
    return float(np.mean([value_at(curve, k) for k in range(1, budget + 1)]))


def path_length(poses: np.ndarray) -> float:
    """Metres the camera travels between consecutive views (K, 4, 4), in straight lines."""
    centres = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    return float(np.linalg.norm(np.diff(centres, axis=0), axis=1).sum())
