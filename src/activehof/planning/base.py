"""The planner protocol, candidate view sources, and the errors every planner shares.

A planner is a small object with explicit state (scikit-learn's estimator shape): it is
``reset`` with the first observation, ``update``-d with each new observation, and asked for the
next view among candidate poses. Planners never see the simulator, only
:class:`~activehof.capture.sensor.Observation` objects, so the same planner drives a simulated
camera and a real robot (docs/api.md).

Shapes: n candidate poses (n, 4, 4) ``camera_to_world``; N points (N, 3).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from activehof.capture.sensor import Observation
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import FRAMING_MARGIN, ViewSpace
from activehof.model.calibration import Evidence, PlannerCalibration
from activehof.planning.snapshot import PlannerSnapshot


class UnreachableCoverageError(ValueError):
    """The requested coverage alpha is outside (0, 1] or can never be reached."""


def check_alpha(alpha: float) -> float:
    """Return ``alpha`` as a float, or raise :class:`UnreachableCoverageError` if not in (0, 1]."""
    alpha = float(alpha)
    if not 0.0 < alpha <= 1.0:
        raise UnreachableCoverageError(
            f"coverage alpha must be a fraction in (0, 1], got {alpha} (for 90% pass 0.9)")
    return alpha


@runtime_checkable
class Planner(Protocol):
    """A next-best-view planner.

    Call order: ``reset(first)``, then repeatedly ``next_view(candidates)`` -> index, capture the
    chosen pose, ``update(observation)``. ``predicted_coverage()`` is the planner's own estimate
    of the covered fraction of the surface after the views so far, or None for planners that
    have no such estimate (random, uniform, info-gain); the episode runner stops on it.
    """

    name: str

    def reset(self, observation: Observation) -> None:
        """Start a new episode from the first observation (clears all state)."""
        ...

    def update(self, observation: Observation) -> None:
        """Add the observation taken at the pose last chosen (or any new pose)."""
        ...

    def next_view(self, candidates: np.ndarray) -> int:
        """Index into candidates (n, 4, 4) of the next view to take."""
        ...

    def predicted_coverage(self) -> float | None:
        """The planner's own coverage estimate in [0, 1] after the views so far, or None."""
        ...


@runtime_checkable
class ScoresCandidates(Protocol):
    """A planner that scores every candidate of a ``next_view`` call (shown by the viewers)."""

    last_gains: np.ndarray | None
    """(n,) the score of each candidate of the last ``next_view`` (None before it)."""


@runtime_checkable
class CoverageGains(ScoresCandidates, Protocol):
    """A planner whose scores are newly covered voxels, comparable as fractions of |X|
    (what the motion-aware wrapper trades against arm motion)."""

    def gain_fractions(self) -> np.ndarray:
        """(n,) the last candidates' gains divided by |X|."""
        ...


@runtime_checkable
class EstimatesViewsLeft(Protocol):
    """A planner with its own estimate of how many views it still needs (the cover planners:
    the size of the cover it is executing)."""

    def views_left(self) -> int | None:
        """Views still to take to reach its target, the next one included (None: no estimate)."""
        ...


@runtime_checkable
class ReportsEvidence(Protocol):
    """A planner that reports what it knows after each view (its own coverage, how its belief
    moved, what the masks contradict), and from it, with a :attr:`calibration`, a calibrated
    estimate of the true coverage and its lower bound (:mod:`activehof.model.calibration`)."""

    calibration: PlannerCalibration | None
    """Maps the evidence to the estimate and the bound (None: no calibrated estimate)."""

    def evidence(self) -> Evidence | None:
        """The evidence after the views so far (None before ``reset``)."""
        ...

    def calibrated_coverage(self, alpha: float) -> tuple[float, float, bool] | None:
        """(estimate, lower bound for target ``alpha``, whether the calibrated stop for alpha
        fires now) of the true coverage (None without a calibration)."""
        ...


@runtime_checkable
class Snapshots(Protocol):
    """A planner that can show what it believes after each view (the episode viewers)."""

    def snapshot(self) -> PlannerSnapshot | None:
        """P and its covered / uncovered voxels now, or None before ``reset``."""
        ...


def check_candidates(candidates: np.ndarray) -> np.ndarray:
    """Validate candidate poses: a non-empty, finite (n, 4, 4) array (returned as float64)."""
    c = np.asarray(candidates, dtype=np.float64)
    if c.ndim != 3 or c.shape[1:] != (4, 4) or len(c) == 0:
        raise ValueError(f"candidates must be (n, 4, 4) camera_to_world poses with n >= 1, "
                         f"got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("candidate poses contain NaN or inf")
    return c


CandidateSource = Callable[[int], np.ndarray]
"""Step k (1 for the second view, ...) -> candidate poses (n, 4, 4) for that step."""


class ResampledCandidates:
    """n fresh uniform samples of the view space at every step (Algorithm 1, line 8).

    The samples of step k are a deterministic function of (seed, k), so episodes replay.
    """

    def __init__(self, viewspace: ViewSpace, n: int, seed: int = 0):
        if n < 1:
            raise ValueError(f"need at least one candidate view per step, got n = {n}")
        self.viewspace, self.n, self.seed = viewspace, int(n), int(seed)

    def __call__(self, step: int) -> np.ndarray:
        rng = np.random.default_rng([self.seed, int(step)])
        return self.viewspace.poses(self.viewspace.sample_uniform(self.n, rng))


class FixedCandidates:
    """The same candidate poses (n, 4, 4) at every step (needed by the set-cover baseline)."""

    def __init__(self, poses: np.ndarray):
        self.poses = check_candidates(poses)

    def __call__(self, step: int) -> np.ndarray:
        return self.poses


def candidate_count(viewspace: ViewSpace, n: int | None = None,
                    epsilon: float | None = None) -> int:
    """Number of candidates per step: ``n`` if given, else the ε-net count for ``epsilon``.

    ``epsilon`` is the smallest visibility region, as a fraction of the view space's area
    (:meth:`ViewSpace.epsilon_net_count`); neither given means ε = 0.05 (60 candidates).
    """
    if n is not None and epsilon is not None:
        raise ValueError("give either a candidate count or an epsilon, not both")
    if n is not None:
        if n < 1:
            raise ValueError(f"candidate count must be >= 1, got {n}")
        return int(n)
    eps = 0.05 if epsilon is None else float(epsilon)
    if not 0 < eps < 1:
        raise ValueError(f"epsilon is a fraction of the view space's area in (0, 1), got {eps}")
    return viewspace.epsilon_net_count(eps)


def first_view_rng(seed: int) -> np.random.Generator:
    """The random stream an episode's first view is drawn from: (seed, step 0), next to the
    candidate streams (seed, k) of :class:`ResampledCandidates`. Every way of drawing a first
    view (the view space, a fixed candidate set, a robot's reachable views) uses it."""
    return np.random.default_rng([int(seed), 0])


def first_view(viewspace: ViewSpace, seed: int) -> np.ndarray:
    """The episode's first pose (4, 4): one uniform sample of the view space, fixed by ``seed``."""
    pose: np.ndarray = viewspace.poses(viewspace.sample_uniform(1, first_view_rng(seed)))[0]
    return pose


def first_of(poses: np.ndarray, seed: int) -> np.ndarray:
    """The first view (4, 4) among fixed poses (n, 4, 4): one of them, drawn by ``seed``."""
    pose: np.ndarray = poses[first_view_rng(seed).integers(len(poses))]
    return pose


def view_space_half_extent(viewspace: ViewSpace, intrinsics: Intrinsics,
                           margin: float = FRAMING_MARGIN) -> float:
    """Radius of the largest object the view space frames: the inverse of ``fit_radius``.

    ``fit_radius`` places cameras at r = margin * R / sin(half_fov), so an object the view
    space was built for lies within R = r * sin(half_fov) / margin of the centre.
    """
    return float(viewspace.radius * np.sin(min(intrinsics.half_fov)) / margin)


def check_object_in_view_space(mesh_bounds_radius: float, viewspace: ViewSpace,
                               intrinsics: Intrinsics) -> None:
    """Raise ValueError unless an object of bounding radius R around W's centre fits W.

    Every camera of W must be outside the object's bounding sphere and see all of it:
    R < r * sin(half_fov). The message gives the smallest radius that works.
    """
    need = mesh_bounds_radius / np.sin(min(intrinsics.half_fov))
    if viewspace.radius <= need:
        raise ValueError(
            f"the object (bounding radius {mesh_bounds_radius:.3f} m around the view-space "
            f"centre) does not fit the view space: from radius {viewspace.radius:.3f} m the "
            f"camera cannot see all of it. Use a radius above {need:.3f} m (the default rule "
            f"fit_radius gives {FRAMING_MARGIN * need:.3f} m)")


def nearest_taken_cosine(candidate_directions: np.ndarray, taken_directions: np.ndarray
                         ) -> np.ndarray:
    """(n,) the cosine of each candidate's angle to its nearest taken view (unit view
    directions, (n, 3) and (k, 3))."""
    cosines: np.ndarray = (candidate_directions @ taken_directions.T).max(axis=1)
    return cosines


def least_crowded(candidate_directions: np.ndarray, taken_directions: np.ndarray) -> int:
    """Index of the candidate whose nearest taken view is farthest away in angle.

    Both arguments are unit view directions, (n, 3) and (k, 3): farthest-point sampling on the
    view sphere, the largest angle to the nearest taken view being the smallest maximum cosine.
    """
    return int(np.argmin(nearest_taken_cosine(candidate_directions, taken_directions)))
