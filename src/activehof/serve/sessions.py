"""Planning sessions: one episode each, driven by the observations a robot sends.

A :class:`Session` is :func:`activehof.planning.episode.run_episode` turned inside out: the
robot, not a :class:`~activehof.capture.sensor.Sensor`, takes each view, so every ``observe``
is one step of the runner (the same planner, candidates, evidence, calibration and stopping
rule, recorded in the same :class:`~activehof.planning.episode.EpisodeRecord`), and a session
with the seed of an ``activehof plan`` run chooses the same views. The
:class:`SessionManager` holds the one network every session predicts with, bounds the number
of sessions and closes idle ones. Nothing here knows gRPC: a bad request raises
:class:`ServiceError` with the status code the server returns.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from activehof.capture.sensor import EmptyMaskError, Observation, require_object_in_view
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace
from activehof.memory import BYTES_PER_RAY, InsufficientMemoryError, require_memory
from activehof.planning.base import EstimatesViewsLeft, Planner, ReportsEvidence
from activehof.planning.belief import HoldsBelief, MeshBelief
from activehof.planning.episode import (
    EpisodeRecord,
    EpisodeSettings,
    EpisodeStep,
    EpisodeViews,
    step_evidence,
    stop_reason,
)
from activehof.planning.field_metrics import final_reconstruction
from activehof.planning.registry import REGISTRY, PlannerSpec, planner_spec
from activehof.planning.scene import (
    calibrated_or_own,
    check_candidate_memory,
    episode_views,
    planner_calibration,
)
from activehof.serve.protocol import Step

if TYPE_CHECKING:
    from activehof.model.calibration import CoverageCalibration
    from activehof.model.network import MultiHOF
    from activehof.model.predictor import Predictor
    from activehof.planning.scene import PlanningScene


class ServiceError(Exception):
    """A request the service refuses: ``code`` is the gRPC status name, the message names the
    problem and what to do."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


def invalid(message: str) -> ServiceError:
    return ServiceError("INVALID_ARGUMENT", message)


@dataclass(frozen=True)
class ServiceLimits:
    """What one server accepts."""

    max_sessions: int = 32
    """Sessions open at once; StartSession beyond them gets RESOURCE_EXHAUSTED."""
    idle_timeout_s: float = 300.0
    """A session without a call for this long is closed (its id is then NOT_FOUND)."""
    max_message_bytes: int = 64 << 20
    """Largest request or reply (gRPC refuses larger ones with RESOURCE_EXHAUSTED)."""
    max_pixels: int = 4096 * 4096
    """Largest image (width x height) a session may declare."""
    max_points: int = 1_000_000
    """Largest reconstruction a client may ask for."""
    max_views: int = 200
    """Most views a session may ask for (options.max_views); a session keeps every image."""

    def __post_init__(self) -> None:
        if self.max_sessions < 1 or self.idle_timeout_s <= 0 or self.max_message_bytes < 1024:
            raise ValueError(f"service limits must be positive (max_sessions >= 1, idle timeout "
                             f"> 0, messages >= 1 KiB), got {self}")


class SharedModel:
    """The one network in memory: every session gets its own :class:`Predictor` (the codes of
    its own images) on the same weights, with the model's calibration."""

    def __init__(self, network: MultiHOF, calibration: CoverageCalibration | None, digest: str):
        self.network, self.calibration, self.digest = network, calibration, digest

    @classmethod
    def load(cls, name_or_path: str) -> SharedModel:
        """The model of ``activehof plan --model`` (a shipped name, weights file or run)."""
        from activehof.model.checkpoint import sha256_file
        from activehof.model.predictor import load_predictor, resolve_weights

        predictor = load_predictor(name_or_path)
        return cls(predictor.model, predictor.calibration,
                   sha256_file(resolve_weights(name_or_path)))

    def predictor(self) -> Predictor:
        from activehof.model.predictor import Predictor

        predictor = Predictor(self.network)
        predictor.calibration = self.calibration
        return predictor


@dataclass
class _ViewSpaceOnly:
    """What :func:`~activehof.planning.scene.episode_views` reads of a scene (no mesh: the
    robot's world has none), so that a session draws its first view and candidates exactly as
    ``activehof plan`` does."""

    viewspace: ViewSpace
    reach: None = None


OPTION_NAMES = ("alpha", "max_views", "stop", "seed", "candidates", "epsilon",
                "fixed_candidates", "visibility", "resolution", "carve_fraction", "cover_order",
                "fit_reconstruction")
"""What a client may set (EpisodeOptions in planner.proto): EpisodeSettings fields, and the
planner options of :data:`PLANNER_OPTION_NAMES`."""
PLANNER_OPTION_NAMES = ("visibility", "resolution", "carve_fraction", "cover_order",
                        "fit_reconstruction")
"""The client's options that are the planner's, by flat name (``activehof plan``'s flags; a
planner without one ignores it, as ``plan`` does)."""


def episode_settings(options: dict[str, Any], spec_name: str,
                     calibration: CoverageCalibration | None) -> EpisodeSettings:
    """EpisodeSettings from the client's options (unknown names and bad values refused); the
    stop defaults as ``activehof plan``'s: calibrated where the model calibrates the planner.
    The planner's own options are :func:`configured_planner`'s."""
    unknown = sorted(set(options) - set(OPTION_NAMES))
    if unknown:
        raise invalid(f"options: unknown {', '.join(unknown)} (known: {', '.join(OPTION_NAMES)})")
    spec = planner_spec(spec_name)
    stop = options.get("stop") or calibrated_or_own(spec, calibration)
    if stop == "true":
        raise invalid("options.stop 'true' needs the true surface, which a robot does not have: "
                      "use 'calibrated' or 'own'")
    if options.get("cover_order") == "arm-tour":
        raise invalid("options.cover_order 'arm-tour' needs a robot model on the server; use "
                      "'gain' or 'tour'")
    episode = {k: v for k, v in options.items() if k not in PLANNER_OPTION_NAMES}
    try:
        return EpisodeSettings(**{**episode, "stop": stop})
    except (ValueError, TypeError) as exc:
        raise invalid(f"options: {exc}") from None


def configured_planner(options: dict[str, Any], spec: PlannerSpec) -> PlannerSpec:
    """The planner's spec with the client's planner options (bad values refused)."""
    given = {k: v for k, v in options.items() if k in PLANNER_OPTION_NAMES}
    try:
        return spec.configured(**given)
    except (ValueError, TypeError) as exc:
        raise invalid(f"options: {exc}") from None


class Session:
    """One episode on the robot (see the module docstring). Not thread-safe by itself: the
    manager's ``lock`` serialises the calls of a session."""

    def __init__(self, session_id: str, planner: Planner, views: EpisodeViews,
                 settings: EpisodeSettings, intrinsics: Intrinsics, reads_depth: bool):
        self.id, self.planner, self.views, self.settings = session_id, planner, views, settings
        self.intrinsics, self.reads_depth = intrinsics, reads_depth
        self.record = EpisodeRecord(planner.name, settings.alpha, int(settings.max_views),
                                    settings.stop)
        self.next_view: np.ndarray = np.asarray(views.first, float)
        self._index, self._choose_s = -1, 0.0
        self._left: int | None = None
        self.done = False
        self.lock = threading.Lock()
        self.last_used = time.monotonic()

    @contextmanager
    def busy(self) -> Iterator[None]:
        """Hold the session for one call; its idle time counts from the end of the call."""
        with self.lock:
            try:
                yield
            finally:
                self.last_used = time.monotonic()

    def observation(self, rgb: np.ndarray, mask: np.ndarray, depth: np.ndarray | None,
                    pose: np.ndarray) -> Observation:
        """The robot's view as an Observation; a bad one raises INVALID_ARGUMENT."""
        if depth is None:
            if self.reads_depth:
                raise invalid(f"depth: planner {self.planner.name!r} reads depth images; send "
                              "depth with every observation")
            depth = np.zeros(mask.shape, np.float32)
        try:
            obs = Observation(rgb, mask, depth, self.intrinsics, pose)
            require_object_in_view(obs)
        except EmptyMaskError as exc:
            raise invalid(f"mask: {exc}") from None
        except ValueError as exc:
            raise invalid(str(exc)) from None
        return obs

    def observe(self, obs: Observation) -> Step:
        """Take in the view the robot took (ideally :attr:`next_view`; the pose it reports is
        the one used) and choose the next one: one step of ``run_episode``."""
        if self.done:
            raise ServiceError("FAILED_PRECONDITION",
                               f"session {self.id}: the episode is done (stopped by "
                               f"{self.record.stopped_by}) after {self.record.views} views; call "
                               "Reconstruction or EndSession")
        planner, first = self.planner, self.record.views == 0
        t0 = time.perf_counter()
        planner.reset(obs) if first else planner.update(obs)
        seconds = time.perf_counter() - t0 + self._choose_s
        step = EpisodeStep(
            np.asarray(obs.camera_to_world, float), self._index, planner.predicted_coverage(),
            None, seconds, 0.0, self._left, None, observation=obs,
            **step_evidence(planner, self.settings.alpha))
        self.record.on_step(step)
        reason = stop_reason(self.record, step.coverage_pred is not None)
        if reason is None:
            cands = self.views.candidates(self.record.views)
            t0 = time.perf_counter()
            self._index = planner.next_view(cands)
            self._left = (planner.views_left() if isinstance(planner, EstimatesViewsLeft)
                          else None)
            self._choose_s = time.perf_counter() - t0
            self.next_view = np.asarray(cands[self._index], float)
        else:
            self.done, self.record.stopped_by = True, reason
        return Step(self.done, None if self.done else self.next_view, reason,
                         step.coverage_pred, step.coverage_estimate, step.coverage_bound,
                         None if self.done else self._left, self.record.views,
                         self.settings.max_views - self.record.views)

    def reconstruction(self, points: int, seed: int, mesh: bool
                       ) -> tuple[np.ndarray, np.ndarray | None]:
        """The object from every image so far: (points (n, 3), None), or with ``mesh`` the
        carved belief's (vertices (V, 3), faces (F, 3))."""
        if self.record.views == 0:
            raise ServiceError("FAILED_PRECONDITION", f"session {self.id}: no observation yet; "
                               "Observe the first view before asking for a reconstruction")
        belief = self.planner.belief if isinstance(self.planner, HoldsBelief) else None
        if mesh:
            surface = belief.mesh() if isinstance(belief, MeshBelief) else None
            if surface is None:
                raise ServiceError("FAILED_PRECONDITION",
                                   f"planner {self.planner.name!r} keeps no mesh; ask for points"
                                   " (mesh = false), or use active-hof-hull or active-hof-depth")
            return np.asarray(surface.vertices), np.asarray(surface.faces)
        cloud = final_reconstruction(self.planner, points, seed)
        if cloud is None:
            raise ServiceError("FAILED_PRECONDITION",
                               f"planner {self.planner.name!r} does not reconstruct the object; "
                               "use an active-hof planner or pb-nbv")
        return cloud, None


@dataclass
class SessionManager:
    """The open sessions and the shared model (see the module docstring)."""

    model: SharedModel
    limits: ServiceLimits = field(default_factory=ServiceLimits)

    def __post_init__(self) -> None:
        self._sessions: dict[str, Session] = {}
        self._lock = threading.Lock()
        self.closed_idle = 0

    def __len__(self) -> int:
        return len(self._sessions)

    def start(self, planner: str, viewspace: ViewSpace, intrinsics: Intrinsics,
              options: dict[str, Any]) -> Session:
        """A new session; raises ServiceError for a bad request or a full server."""
        if planner not in REGISTRY:
            raise invalid(f"planner: unknown {planner!r}; choose one of {', '.join(REGISTRY)}")
        spec = REGISTRY[planner]
        if spec.needs_ground_truth:
            raise invalid(f"planner {planner!r} plans on the true surface, which a robot does "
                          "not have; use a planner that needs no ground truth")
        if intrinsics.width * intrinsics.height > self.limits.max_pixels:
            raise invalid(f"intrinsics: {intrinsics.width}x{intrinsics.height} pixels exceed the "
                          f"server's limit of {self.limits.max_pixels}")
        self._require_room()  # before building anything
        settings = episode_settings(options, planner, self.model.calibration)
        spec = configured_planner(options, spec)
        self._require_memory(settings, intrinsics)
        predictor = self.model.predictor() if spec.needs_predictor else None
        try:
            calibration = planner_calibration(spec, predictor, settings)
        except ValueError as exc:
            raise ServiceError("FAILED_PRECONDITION", str(exc)) from None
        try:
            views = episode_views(cast("PlanningScene", _ViewSpaceOnly(viewspace)), spec,
                                  settings)
            built = spec.make(viewspace, settings, predictor)
        except ValueError as exc:
            raise invalid(str(exc)) from None
        if calibration is not None and isinstance(built, ReportsEvidence):
            built.calibration = calibration
        with self._lock:
            self._require_room()  # again under the lock: others may have started meanwhile
            session = Session(secrets.token_hex(16), built, views, settings, intrinsics,
                              spec.reads_depth)
            self._sessions[session.id] = session
        return session

    def _require_room(self) -> None:
        if len(self._sessions) >= self.limits.max_sessions:
            raise ServiceError("RESOURCE_EXHAUSTED",
                               f"the server holds its maximum of {self.limits.max_sessions} "
                               "sessions; end one (EndSession) or wait for an idle one to "
                               f"close ({self.limits.idle_timeout_s:g} s)")

    def _require_memory(self, settings: EpisodeSettings, intrinsics: Intrinsics) -> None:
        """Refuse a session whose candidates or kept images cannot fit in memory."""
        if settings.max_views > self.limits.max_views:
            raise invalid(f"options.max_views: {settings.max_views} exceeds the server's limit "
                          f"of {self.limits.max_views}")
        # Each view kept: RGB (3 bytes a pixel), mask (1) and depth (4), plus its simulation rays.
        per_view = intrinsics.width * intrinsics.height * (8 + BYTES_PER_RAY)
        try:
            check_candidate_memory(settings.candidates, settings.epsilon, "options.")
            require_memory(per_view * settings.max_views,
                           f"a session of {settings.max_views} views of "
                           f"{intrinsics.width}x{intrinsics.height} pixels",
                           "ask for fewer views (options.max_views) or smaller images")
        except InsufficientMemoryError as exc:
            raise ServiceError("RESOURCE_EXHAUSTED", str(exc)) from None

    def get(self, session_id: str) -> Session:
        """The open session ``session_id`` (NOT_FOUND: none, or it was closed)."""
        with self._lock:
            session = self._sessions.get(session_id)
        if session is None:
            raise ServiceError("NOT_FOUND", f"session_id: no open session {session_id!r} (ended, "
                               f"closed after {self.limits.idle_timeout_s:g} s idle, or never "
                               "started); start one with StartSession")
        session.last_used = time.monotonic()
        return session

    def end(self, session_id: str) -> Session:
        """Remove the open session ``session_id`` (NOT_FOUND: none)."""
        session = self.get(session_id)
        self.discard(session_id)
        return session

    def discard(self, session_id: str) -> None:
        """Remove ``session_id`` if it is still open (a failed session; never raises)."""
        with self._lock:
            self._sessions.pop(session_id, None)

    def close_idle(self, now: float | None = None) -> int:
        """Close every session idle for longer than the limit (and not busy); returns how
        many."""
        now = time.monotonic() if now is None else now
        with self._lock:
            idle = [s for s in self._sessions.values()
                    if now - s.last_used > self.limits.idle_timeout_s]
            closed = 0
            for session in idle:
                if session.lock.acquire(blocking=False):  # a call in progress keeps it open
                    try:
                        self._sessions.pop(session.id, None)
                        closed += 1
                    finally:
                        session.lock.release()
        self.closed_idle += closed
        return closed
