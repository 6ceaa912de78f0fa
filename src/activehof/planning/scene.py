"""One simulated planning set-up: a mesh, its view space, a camera and the ground truth.

The glue of ``activehof plan`` and ``activehof demo``: build a :class:`PlanningScene` once per
mesh, then :func:`plan` any planner on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from activehof.capture.camera_sim import SimulatedCamera
from activehof.capture.noise import DepthNoise
from activehof.capture.sensor import Reseedable, Sensor
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace, epsilon_net_count
from activehof.memory import require_memory
from activehof.model.calibration import CoverageCalibration, PlannerCalibration
from activehof.objects.mesh import bounding_radius, validate_mesh, viewspace_around
from activehof.planning.base import (
    CandidateSource,
    CoverageGains,
    FixedCandidates,
    Planner,
    ReportsEvidence,
    ResampledCandidates,
    candidate_count,
    check_object_in_view_space,
    first_of,
    first_view,
)
from activehof.planning.belief import PredictorLike
from activehof.planning.episode import (
    EpisodeRecord,
    EpisodeSettings,
    EpisodeViews,
    StopRule,
    run_episode,
)
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.motion import MotionAwarePlanner, PricesMoves, PricesTours
from activehof.planning.options import CoverageOptions
from activehof.planning.reachable import Reachability, ReachableCandidates, first_reachable_pose
from activehof.planning.registry import REGISTRY, PlannerSpec, planner_spec


@dataclass
class PlanningScene:
    """A mesh seen by a simulated camera from a view space, with its true coverage."""

    mesh: trimesh.Trimesh
    intrinsics: Intrinsics
    viewspace: ViewSpace
    sensor: Sensor
    """The simulated camera by default; any :class:`Sensor` (a robot cell, a replayed
    capture). If it is :class:`Reseedable`, every episode restarts its noise from its seed."""
    ground_truth: GroundTruth

    @property
    def reach(self) -> Reachability | None:
        """The sensor, when it knows which poses it can take (a robot cell): episodes then offer
        only reachable candidates and start from a reachable view (None: any pose)."""
        return self.sensor if isinstance(self.sensor, Reachability) else None

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, size: int = 128, radius: float | None = None,
                  gt_points: int = 8192, gt_reference: int = 512, seed: int = 0,
                  depth_noise: DepthNoise | None = None) -> PlanningScene:
        """W by :func:`~activehof.objects.mesh.viewspace_around` (centred on the mesh's
        bounding box, radius by default ``FRAMING_MARGIN`` R / sin(half fov): the object's
        bounding sphere, grown by that margin, fills the narrower half field of view).
        depth_noise: the camera's depth noise (None: exact depth).
        Raises ValueError if the mesh does not fit the view space."""
        validate_mesh(mesh)
        intrinsics = Intrinsics.square(size)
        viewspace = viewspace_around(mesh, intrinsics, radius)
        r_bound = bounding_radius(mesh, np.asarray(viewspace.center))
        check_object_in_view_space(r_bound, viewspace, intrinsics)
        sensor = SimulatedCamera(mesh, intrinsics, depth_noise=depth_noise, seed=seed)
        truth = GroundTruth(mesh, viewspace, intrinsics, gt_points, gt_reference, seed)
        return cls(mesh, intrinsics, viewspace, sensor, truth)


def episode_views(scene: PlanningScene, spec: PlannerSpec, settings: EpisodeSettings,
                  candidate_poses: np.ndarray | None = None) -> EpisodeViews:
    """The first view and the candidate source of an episode on the scene.

    Both are deterministic functions of ``settings.seed``. Candidates are resampled at every
    step unless ``settings.fixed_candidates`` or the planner needs one fixed set; their count is
    the settings' (``candidates`` or ``epsilon``), else the planner's own default, else the
    ε-net's. With a ``scene.reach`` they are filtered by it (:class:`ReachableCandidates`, whose
    ``log`` says how many each step dropped) and the first view is the first reachable one.
    candidate_poses: (n, 4, 4) the only views there are (a replayed capture): every step chooses
    among them and the first view is one of them, drawn by the seed.
    """
    if candidate_poses is not None:
        fixed = FixedCandidates(candidate_poses)
        return EpisodeViews(first_of(fixed.poses, settings.seed), fixed)
    count = settings.candidates
    if count is None and settings.epsilon is None:
        count = spec.candidates  # the planner's own default (None: the ε-net count)
    n = candidate_count(scene.viewspace, count, settings.epsilon)
    source: CandidateSource = ResampledCandidates(scene.viewspace, n, settings.seed)
    if settings.fixed_candidates or spec.fixed_candidates:
        source = FixedCandidates(source(1))
    if scene.reach is not None:  # a robot: only the poses it can take, from one it can take
        return EpisodeViews(first_reachable_pose(scene.viewspace, scene.reach, settings.seed),
                            ReachableCandidates(source, scene.reach))
    return EpisodeViews(first_view(scene.viewspace, settings.seed), source)


def find_calibration(spec: PlannerSpec, calibrations: CoverageCalibration | None
                     ) -> PlannerCalibration | None:
    """The planner's entry in a model's calibrations (None: none). A cover planner without one
    of its own uses its greedy counterpart's (the same belief, so the same evidence)."""
    if calibrations is None:
        return None
    greedy = [s.name for s in REGISTRY.values() if s.cover_variant == spec.name]
    return next((c for name in (spec.name, *greedy)
                 if (c := calibrations.for_planner(name)) is not None), None)


def calibrated_or_own(spec: PlannerSpec, calibrations: CoverageCalibration | None) -> StopRule:
    """The stop a planner can run with a model's calibrations: "calibrated" where they
    calibrate it (or it plans without a model, so needs none), else "own"."""
    if not spec.needs_predictor or find_calibration(spec, calibrations) is not None:
        return "calibrated"
    return "own"


def planner_calibration(spec: PlannerSpec, predictor: PredictorLike | None,
                        settings: EpisodeSettings) -> PlannerCalibration | None:
    """The calibration that ships with the predictor's model for the planner (None: none).
    ``stop="calibrated"`` needs one for every planner that plans on a prediction: a clear
    error says how to make it."""
    calibrations = getattr(predictor, "calibration", None)
    if not isinstance(calibrations, CoverageCalibration):
        calibrations = None
    found = find_calibration(spec, calibrations)
    if found is None and settings.stop == "calibrated" and spec.needs_predictor:
        model = f" {calibrations.model[:12]}" if calibrations is not None else ""
        raise ValueError(
            f"--stop calibrated: the model{model} has no calibration for planner "
            f"{spec.name!r}; fit one with `activehof calibrate --model MODEL --planners "
            f"{spec.name}`, or stop with 'own' or 'true'")
    return found


def plan(scene: PlanningScene, planner: str | PlannerSpec,
         settings: EpisodeSettings | None = None, predictor: PredictorLike | None = None,
         views: EpisodeViews | None = None) -> tuple[EpisodeRecord, Planner]:
    """Run one episode of the registered ``planner`` (a name, or a spec that need not be
    registered: :func:`activehof.planning.checks.check_planner`) on the scene; returns the
    record and the planner (for its reconstruction and belief). views: the episode's views (default
    :func:`episode_views`; pass its result to keep the candidate source, or to replay a
    capture's poses). With a ``motion_weight`` in its options (a spec's
    ``with_options(ActiveHOFOptions(motion_weight=...))``) the planner is wrapped to trade its
    gains against the cost of each move, which ``scene.reach`` must price
    (:class:`PricesMoves`)."""
    settings = settings or EpisodeSettings()
    spec = planner if isinstance(planner, PlannerSpec) else planner_spec(planner)
    calibration = planner_calibration(spec, predictor, settings)
    if views is None:
        views = episode_views(scene, spec, settings)
    # The scene (and its camera) may serve many episodes: restart the sensor's noise so this one
    # depends on its seed only, not on what ran before it.
    if isinstance(scene.sensor, Reseedable):
        scene.sensor.reseed(settings.seed)
    mover = scene.reach if isinstance(scene.reach, PricesTours) else None
    built = spec.make(scene.viewspace, settings, predictor, scene.ground_truth, mover)
    if calibration is not None and isinstance(built, ReportsEvidence):
        built.calibration = calibration
    weight = spec.options.motion_weight if isinstance(spec.options, CoverageOptions) else 0.0
    if weight:
        if not isinstance(scene.reach, PricesMoves):
            raise ValueError("a motion weight needs a scene whose reach prices each move "
                             "(candidate_costs), e.g. a robot cell")
        if not isinstance(built, CoverageGains):
            raise TypeError(f"a motion weight trades newly covered voxels against motion; the "
                            f"planner {spec.name!r} does not score candidates by coverage "
                            "(CoverageGains)")
        built = MotionAwarePlanner(built, scene.reach, weight)
    return run_episode(built, scene.sensor, views, settings, scene.ground_truth), built


CANDIDATE_BYTES = 16384
"""Bytes per candidate view of a step: its pose and its visibility rows over the belief's and
the ground truth's points (8192)."""


def check_candidate_memory(candidates: int | None, epsilon: float | None,
                           flag: str = "--") -> None:
    """Refuse a candidate count (or an ε whose ε-net) cannot fit in memory, before any work.

    flag: how the caller names the settings in its message (``--`` for the CLI's
    ``--candidates``, ``options.`` for the planning service's).
    """
    if candidates is not None:
        require_memory(candidates * CANDIDATE_BYTES, f"{flag}candidates {candidates}",
                       "use fewer candidates (the default ε-net has 60)")
    elif epsilon is not None:
        # The ε-net count depends only on the ratio of the areas (epsilon is a fraction of W).
        n = epsilon_net_count(1.0, epsilon)
        require_memory(n * CANDIDATE_BYTES,
                       f"{flag}epsilon {epsilon:g} ({n:.3g} candidates a step)",
                       "use a larger epsilon (0.05 gives 60 candidates)")
