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
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace, fit_radius
from activehof.objects.mesh import bounding_radius, object_center, validate_mesh
from activehof.planning.active_hof import PredictorLike
from activehof.planning.base import (
    FixedCandidates,
    Planner,
    ResampledCandidates,
    candidate_count,
    check_object_in_view_space,
    first_view,
)
from activehof.planning.episode import EpisodeRecord, run_episode
from activehof.planning.factory import make_planner
from activehof.planning.ground_truth import GroundTruth


@dataclass
class PlanningScene:
    """A mesh seen by a simulated camera from a view space, with its true coverage."""

    mesh: trimesh.Trimesh
    intrinsics: Intrinsics
    viewspace: ViewSpace
    sensor: SimulatedCamera
    ground_truth: GroundTruth

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, size: int = 128, radius: float | None = None,
                  gt_points: int = 8192, gt_reference: int = 512, seed: int = 0,
                  depth_noise: DepthNoise | None = None) -> PlanningScene:
        """W centred on the mesh's bounding-box centre; radius by default
        ``fit_radius(bounding radius, intrinsics)`` = 1.25 R / sin(half fov) (the object's
        bounding sphere, grown by 1.25, fills the narrower half field of view). depth_noise:
        the camera's depth noise (None: exact depth).
        Raises ValueError if the mesh does not fit the view space."""
        validate_mesh(mesh)
        intrinsics = Intrinsics.square(size)
        center = object_center(mesh)
        r_bound = bounding_radius(mesh, center)
        radius = fit_radius(r_bound, intrinsics) if radius is None else float(radius)
        # The object rests on its lowest point wherever it is (a mesh may lie far from the
        # origin): the predictor works in the frame of that ground plane.
        viewspace = ViewSpace(tuple(float(v) for v in center), radius,
                              ground_z=float(mesh.bounds[0, 2]))
        check_object_in_view_space(r_bound, viewspace, intrinsics)
        sensor = SimulatedCamera(mesh, intrinsics, depth_noise=depth_noise, seed=seed)
        truth = GroundTruth(mesh, viewspace, intrinsics, gt_points, gt_reference, seed)
        return cls(mesh, intrinsics, viewspace, sensor, truth)


def plan(scene: PlanningScene, planner_name: str, alpha: float = 0.9, max_views: int = 20,
         seed: int = 0, candidates: int | None = None, epsilon: float | None = None,
         fixed_candidates: bool = False, stop: str = "own", visibility: str = "fast",
         resolution: int = 24, ig_metric: str = "rear-side-entropy",
         predictor: PredictorLike | None = None, progress: bool = False,
         snapshots: bool = False, candidate_poses: np.ndarray | None = None
         ) -> tuple[EpisodeRecord, Planner]:
    """Run one episode of ``planner_name`` on the scene; returns the record and the planner.

    The first view and every candidate set are deterministic functions of ``seed``. Candidates
    are resampled at every step unless ``fixed_candidates`` (always fixed for set-cover, which
    plans once over one set). snapshots: keep each step's belief (for the episode page).
    candidate_poses: (n, 4, 4) the only views there are (a replayed capture): every step
    chooses among them and the first view is one of them, drawn by ``seed``.
    """
    if candidate_poses is not None:
        source = FixedCandidates(candidate_poses)
        first = source.poses[np.random.default_rng([int(seed), 0]).integers(len(source.poses))]
    else:
        n = candidate_count(scene.viewspace, candidates, epsilon)
        source = ResampledCandidates(scene.viewspace, n, seed)
        if fixed_candidates or planner_name == "set-cover":
            source = FixedCandidates(source(1))
        first = first_view(scene.viewspace, seed)
    # The scene (and its camera) may serve many episodes: restart the depth noise so this one
    # depends on its seed only, not on what ran before it.
    scene.sensor.reseed(seed)
    planner = make_planner(planner_name, scene.viewspace, alpha=alpha, seed=seed,
                           predictor=predictor, ground_truth=scene.ground_truth,
                           visibility=visibility, resolution=resolution, ig_metric=ig_metric)
    record = run_episode(planner, scene.sensor, first, source,
                         alpha, max_views, stop, scene.ground_truth, progress, snapshots)
    return record, planner
