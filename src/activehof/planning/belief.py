"""Shape beliefs: what a coverage planner believes the object's surface to be, view by view.

A belief turns observations into a point set P (what the planner counts coverage on) and the
visibility function that says which points of P a camera would see. The greedy coverage planner
(:mod:`activehof.planning.greedy`) is the same for all of them:

* :class:`TrueSurfaceBelief`: the externally visible true surface points, exact ray casting on
  the true mesh (the oracle and set-cover baselines);
* :class:`PredictionBelief`: the Multi-HOF prediction from the masked RGB images, re-predicted
  after every view (dynamic) or kept from the first image (static), with a point-set visibility
  (Algorithm 1);
* :class:`CarvedBelief`: a prediction carved by every image so far, as a mesh, with exact ray
  casting against that mesh. Its carver says what of the images carves: the masks and the
  measured depth (a :class:`~activehof.reconstruction.carving.DepthCarver`, Active-HOF with
  depth), the masks alone (a :class:`~activehof.reconstruction.carving.SilhouetteCarver`,
  Active-HOF hull) or nothing (a :class:`~activehof.reconstruction.carving.NoCarver`,
  ``active-hof-mesh``: the prediction as a mesh).

Optional capabilities are protocols of their own: :class:`Reconstructing` (a high-resolution
reconstruction from every image taken) and :class:`MeshBelief` (the belief is a mesh).

Shapes: N points (N, 3), world frame, metres.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import trimesh

from activehof.capture.sensor import Observation
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.visibility import PointVisibility as PointVisibility  # re-exported
from activehof.geometry.visibility import Visibility, check_point_method, make_visibility
from activehof.objects.mesh import sample_surface
from activehof.planning.ground_truth import GroundTruth
from activehof.reconstruction.carving import Carver
from activehof.reconstruction.depth_fusion import (
    DepthFusionConfig,
    fuse_depth,
    fuse_points,
    predicted_draws,
)


class PredictorLike(Protocol):
    """What a prediction belief needs of :class:`activehof.model.Predictor` (duck typing)."""

    @property
    def num_views(self) -> int: ...

    def reset(self, origin: np.ndarray | None = None) -> None: ...

    def add(self, observation: Observation) -> None: ...

    def sample(self, n: int, seed: int = 0) -> np.ndarray: ...


@runtime_checkable
class ReconstructsAtTheEnd(Protocol):
    """A predictor whose reconstruction from every image is made apart from the samples it
    plans on (:class:`~activehof.planning.fitted_belief.FittedPredictor`: one final fit)."""

    def reconstruct(self, n: int, seed: int = 0) -> np.ndarray: ...


class ShapeBelief(Protocol):
    """The planner's current idea of the surface: a point set and how views see it.

    Call order: ``reset(first)``, then ``update(observation)`` for every new image; ``points()``
    and ``visibility()`` are valid after ``reset``.
    """

    def reset(self, observation: Observation) -> None:
        """Start from the first observation (clears all state)."""
        ...

    def update(self, observation: Observation) -> bool:
        """Take in a new observation; True when P (or its visibility) changed, so that the
        coverage of the past views must be recomputed on the new P."""
        ...

    def points(self) -> np.ndarray:
        """(N, 3) the point set P planned on."""
        ...

    def visibility(self) -> Visibility:
        """Which points of P each camera pose sees."""
        ...


@runtime_checkable
class HoldsBelief(Protocol):
    """A planner that plans on a shape belief (the coverage planners, and wrappers of them)."""

    @property
    def belief(self) -> ShapeBelief | None: ...


@runtime_checkable
class Reconstructing(Protocol):
    """A belief that can reconstruct the object from every image taken so far."""

    def reconstruction(self, n: int, seed: int = 0) -> np.ndarray:
        """(n, 3) points of a high-resolution reconstruction, world frame."""
        ...


@runtime_checkable
class MeshBelief(Protocol):
    """A belief whose surface is a mesh (the depth-corrected shape)."""

    def mesh(self) -> trimesh.Trimesh | None:
        """The surface P was last sampled from (None before ``reset``)."""
        ...


class TrueSurfaceBelief:
    """The true externally visible surface points; exact ray casting on the true mesh."""

    def __init__(self, ground_truth: GroundTruth, visibility: str = "exact"):
        self.ground_truth, self.method = ground_truth, visibility
        self._visibility: Visibility | None = None

    def reset(self, observation: Observation) -> None:
        self._visibility = make_visibility(self.method, observation.intrinsics,
                                           raycaster=self.ground_truth.raycaster)

    def update(self, observation: Observation) -> bool:
        return False

    def points(self) -> np.ndarray:
        return self.ground_truth.points

    def visibility(self) -> Visibility:
        return _ready(self._visibility)


def _ready(visibility: Visibility | None) -> Visibility:
    if visibility is None:
        raise RuntimeError("the belief has no observation yet: call reset(first_observation)")
    return visibility


class _DerivedBelief:
    """A belief whose P and visibility are computed from the observations (set by reset)."""

    _points: np.ndarray | None = None
    _visibility: Visibility | None = None

    def points(self) -> np.ndarray:
        if self._points is None:
            raise RuntimeError("the belief has no observation yet: call reset(first_observation)")
        return self._points

    def visibility(self) -> Visibility:
        return _ready(self._visibility)


def _checked_prediction(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise ValueError(f"the predictor returned {points.shape} points (or non-finite ones); "
                         "expected finite (n, 3) world-frame points")
    return points


class PredictionBelief(_DerivedBelief):
    """P = ``n_points`` points sampled from the predictor (Algorithm 1).

    dynamic: re-predict from all images after every view; else plan on the first image's
    prediction, and give the later images to the predictor only for the reconstruction.
    visibility: "fast" (batched z-buffer) or "hpr" (Katz et al., the paper's method).
    origin: the object frame's origin in the world (``ViewSpace.object_origin``).
    """

    def __init__(self, predictor: PredictorLike, origin: np.ndarray, dynamic: bool = True,
                 n_points: int = 4096, seed: int = 0, visibility: PointVisibility = "fast"):
        check_point_method(visibility)  # refused now, not at the first observation
        if n_points < 16:
            raise ValueError(f"n_points must be >= 16, got {n_points}")
        self.predictor, self.origin, self.dynamic = predictor, origin, bool(dynamic)
        self.n_points, self.seed, self.method = int(n_points), int(seed), visibility
        self._unused: list[Observation] = []

    def reset(self, observation: Observation) -> None:
        self._visibility = make_visibility(self.method, observation.intrinsics)
        self._unused = []
        self.predictor.reset(origin=self.origin)
        self.predictor.add(observation)
        self._points = self._predict()

    def update(self, observation: Observation) -> bool:
        if not self.dynamic:
            self._unused.append(observation)
            return False
        self.predictor.add(observation)
        self._points = self._predict()
        return True

    def _predict(self) -> np.ndarray:
        return _checked_prediction(self.predictor.sample(self.n_points, seed=self.seed))

    def reconstruction(self, n: int, seed: int = 0) -> np.ndarray:
        """(n, 3) predicted points from every image so far (static mode gives the predictor
        the later images now; the plan already made keeps using the first prediction), made
        by the predictor's own reconstruction where it has one (a fitted predictor's final
        fit)."""
        for observation in self._unused:
            self.predictor.add(observation)
        self._unused = []
        if isinstance(self.predictor, ReconstructsAtTheEnd):
            return np.asarray(self.predictor.reconstruct(n, seed=seed))
        return np.asarray(self.predictor.sample(n, seed=seed))


class CarvedBelief(_DerivedBelief):
    """A prediction carved by every image so far, as ``fusion.carver`` reads them: corrected
    by the measured depth (a ``DepthCarver``, ``active-hof-depth``; docs/planning.md) or
    carved by the masks alone (a ``SilhouetteCarver``, ``active-hof-hull``).

    The wrapped prediction (its own ``n_points`` being ``fusion.predicted_points``) is carved
    (and, with depth, completed by the measured points) into a mesh (:func:`fuse_depth`);
    P = ``n_points`` points sampled from that mesh, and visibility is exact ray casting
    against it. The mesh is rebuilt after every image, whether the prediction is dynamic or
    static.
    """

    def __init__(self, prediction: PredictionBelief, fusion: DepthFusionConfig | None = None,
                 n_points: int = 4096, seed: int = 0):
        self.prediction, self.fusion = prediction, fusion or DepthFusionConfig()
        self.n_points, self.seed = int(n_points), int(seed)
        self._observations: list[Observation] = []
        self._mesh: trimesh.Trimesh | None = None

    def reset(self, observation: Observation) -> None:
        self._observations = [observation]
        self.prediction.reset(observation)
        self._fuse()

    def update(self, observation: Observation) -> bool:
        self._observations.append(observation)
        self.prediction.update(observation)
        self._fuse()
        return True

    def _fuse(self) -> None:
        self._mesh = fuse_depth(self.prediction.points(), self._observations, self.fusion)
        self._visibility = make_visibility("exact", self._observations[0].intrinsics,
                                           MeshRaycaster(self._mesh))
        self._points = sample_surface(self._mesh, self.n_points, seed=self.seed)[0]

    @property
    def carver(self) -> Carver:
        """What of the images carves the prediction."""
        return self.fusion.carver

    def mesh(self) -> trimesh.Trimesh | None:
        return self._mesh

    def reconstruction(self, n: int, seed: int = 0) -> np.ndarray:
        """The prediction from every image, carved by them (with depth: completed by the
        measured points; :func:`fuse_points`)."""
        points = self.prediction.reconstruction(predicted_draws(n, self.fusion), seed=seed)
        return fuse_points(points, self._observations, n, seed, self.fusion)
