"""The gRPC server of the planner service (``activehof serve``; docs/serve.md).

Generic handlers over the descriptor-built messages of :mod:`activehof.serve.protocol`, one
thread pool, the :class:`~activehof.serve.sessions.SessionManager` and a reaper thread that
closes idle sessions. Every refused request ends with a status code and a message naming the
field or the state at fault; nothing a client sends can stop the server.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from activehof.serve.protocol import (
    METHODS,
    PROTOCOL_VERSION,
    SERVICE,
    ProtocolError,
    image_array,
    intrinsics_from,
    messages,
    pose_array,
    pose_message,
)
from activehof.serve.sessions import OPTION_NAMES, ServiceError, SessionManager, invalid

log = logging.getLogger("activehof.serve")
TOKEN_HEADER = "authorization"
"""Metadata key of the token: ``authorization: Bearer TOKEN``."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class PlannerService:
    """The RPCs, each taking a request message and returning a reply message."""

    def __init__(self, manager: SessionManager):
        self.manager = manager

    def StartSession(self, request: Any) -> Any:
        from activehof.geometry.viewspace import ViewSpace

        if not request.HasField("view_space") or not request.HasField("intrinsics"):
            raise invalid("StartSession needs view_space and intrinsics")
        vs = request.view_space
        if len(vs.center) != 3:
            raise invalid(f"view_space.center: 3 coordinates (metres), got {len(vs.center)}")
        try:
            center = (float(vs.center[0]), float(vs.center[1]), float(vs.center[2]))
            viewspace = ViewSpace(center, vs.radius, vs.min_elevation_deg, vs.max_elevation_deg,
                                  vs.ground_z)
        except ValueError as exc:
            raise invalid(f"view_space: {exc}") from None
        options = {name: getattr(request.options, name) for name in OPTION_NAMES
                   if request.options.HasField(name)}
        session = self.manager.start(request.planner, viewspace,
                                     intrinsics_from(request.intrinsics), options)
        return messages.StartSessionReply(
            session_id=session.id, first_view=pose_message(session.next_view),
            max_views=session.settings.max_views, stop=session.settings.stop,
            reads_depth=session.reads_depth, protocol_version=PROTOCOL_VERSION)

    def Observe(self, request: Any) -> Any:
        session = self.manager.get(request.session_id)
        k = session.intrinsics
        for name in ("rgb", "mask", "camera_to_world"):
            if not request.HasField(name):
                raise invalid(f"Observe needs {name}")
        rgb = image_array(request.rgb, "rgb", "rgb", k)
        mask = image_array(request.mask, "mask", "mask", k)
        depth = (image_array(request.depth, "depth", "depth", k) if request.HasField("depth")
                 else None)
        pose = pose_array(request.camera_to_world, "camera_to_world")
        with session.busy():
            obs = session.observation(rgb, mask, depth, pose)
            try:
                step = session.observe(obs)
            except ServiceError:
                raise
            except Exception as exc:  # the planner failed mid-step: its state is unknown
                log.exception("session %s failed", session.id)
                self.manager.discard(session.id)
                raise ServiceError("INTERNAL", f"the planner failed on this view ({exc}); the "
                                   "session is closed, start a new one") from exc
        reply = messages.ObserveReply(done=step.done, views_taken=step.views_taken,
                                      views_remaining=step.views_remaining)
        if step.next_view is not None:
            reply.next_view.CopyFrom(pose_message(step.next_view))
        if step.stopped_by is not None:
            reply.stopped_by = step.stopped_by
        for name in ("coverage_predicted", "coverage_estimate", "coverage_bound",
                     "views_left_estimate"):
            value = getattr(step, name)
            if value is not None:
                setattr(reply, name, value)
        return reply

    def Reconstruction(self, request: Any) -> Any:
        session = self.manager.get(request.session_id)
        points = request.points or 20000
        if points > self.manager.limits.max_points:
            raise invalid(f"points: at most {self.manager.limits.max_points}, got {points}")
        with session.busy():
            array, faces = session.reconstruction(points, int(request.seed), request.mesh)
        flat = np.asarray(array, np.float32).reshape(-1)
        size = flat.nbytes + (0 if faces is None else np.asarray(faces).size * 4)
        if size > self.manager.limits.max_message_bytes - 4096:
            raise ServiceError("RESOURCE_EXHAUSTED",
                               f"the reconstruction ({size} bytes) exceeds the server's message "
                               f"limit ({self.manager.limits.max_message_bytes} bytes); ask for "
                               "fewer points, or start the server with a larger --max-message-mb")
        if faces is None:
            return messages.ReconstructionReply(points=flat)
        return messages.ReconstructionReply(vertices=flat,
                                            faces=np.asarray(faces, np.uint32).reshape(-1))

    def EndSession(self, request: Any) -> Any:
        session = self.manager.end(request.session_id)
        return messages.EndSessionReply(views_taken=session.record.views)

    def ServerInfo(self, request: Any) -> Any:
        from activehof.planning.registry import REGISTRY

        limits = self.manager.limits
        return messages.ServerInfoReply(
            protocol_version=PROTOCOL_VERSION, model=self.manager.model.digest,
            sessions=len(self.manager), max_sessions=limits.max_sessions,
            idle_timeout_s=limits.idle_timeout_s, max_message_bytes=limits.max_message_bytes,
            planners=[s.name for s in REGISTRY.values() if not s.needs_ground_truth])


def _wrap(method: Callable[[Any], Any], token: str | None) -> Callable[[Any, Any], Any]:
    """The RPC as gRPC calls it: the token checked, errors turned into status codes."""
    import grpc

    def call(request: Any, context: Any) -> Any:
        if token is not None:
            sent = dict(context.invocation_metadata()).get(TOKEN_HEADER, "")
            if not hmac.compare_digest(sent.encode(), f"Bearer {token}".encode()):
                context.abort(grpc.StatusCode.UNAUTHENTICATED,
                              "this server needs a token: send metadata 'authorization: Bearer "
                              "TOKEN' (PlannerClient(token=...))")
        try:
            return method(request)
        except ServiceError as exc:
            context.abort(getattr(grpc.StatusCode, exc.code), str(exc))
        except ProtocolError as exc:
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(exc))
        except Exception as exc:  # a bug must not take the server down; the client is told
            log.exception("%s failed", method.__name__)
            context.abort(grpc.StatusCode.INTERNAL, f"{method.__name__} failed: {exc}")

    return call


def build_server(manager: SessionManager, host: str = "127.0.0.1", port: int = 50051,
                 token: str | None = None, workers: int = 32) -> tuple[Any, int]:
    """A started-ready (not started) grpc server and its bound port (``port`` 0: any free).
    A non-loopback ``host`` needs a ``token``."""
    import grpc

    if not is_loopback(host) and not token:
        raise ValueError(f"--host {host} listens beyond this machine: give a token "
                         "(--token-file FILE or ACTIVEHOF_SERVE_TOKEN), or listen on 127.0.0.1")
    size = manager.limits.max_message_bytes
    server = grpc.server(ThreadPoolExecutor(max_workers=workers, thread_name_prefix="rpc"),
                         options=[("grpc.max_receive_message_length", size),
                                  ("grpc.max_send_message_length", size)])
    service = PlannerService(manager)
    handlers = {
        name: grpc.unary_unary_rpc_method_handler(
            _wrap(getattr(service, name), token),
            request_deserializer=getattr(messages, req).FromString,
            response_serializer=getattr(messages, rep).SerializeToString)
        for name, (req, rep) in METHODS.items()}
    server.add_generic_rpc_handlers((grpc.method_handlers_generic_handler(SERVICE, handlers),))
    bound = server.add_insecure_port(f"{host}:{port}")
    if bound == 0:
        raise OSError(f"cannot listen on {host}:{port} (in use, or not an address of this "
                      "machine)")
    return server, bound


def reap_idle(manager: SessionManager, stop: threading.Event) -> threading.Thread:
    """A daemon thread that closes idle sessions until ``stop`` is set."""
    period = min(5.0, manager.limits.idle_timeout_s / 4)

    def run() -> None:
        while not stop.wait(period):
            closed = manager.close_idle()
            if closed:
                log.info("closed %d idle session(s)", closed)

    thread = threading.Thread(target=run, name="reaper", daemon=True)
    thread.start()
    return thread
