"""A Python client of the planner service (``activehof serve``; docs/serve.md).

>>> from activehof.client import PlannerClient
>>> with PlannerClient("127.0.0.1:50051") as client:
...     session = client.start_session("active-hof", viewspace, intrinsics, seed=0)
...     pose = session.first_view
...     while pose is not None:
...         rgb, mask = robot.take(pose)           # move the arm, grab and segment an image
...         step = session.observe(rgb, mask, robot.camera_to_world())
...         pose = step.next_view                 # None when the episode is done
...     points = session.reconstruction()
...     session.end()

Light on purpose: numpy, grpcio, protobuf and the shipped protocol, no torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace
from activehof.serve.protocol import (
    METHODS,
    PROTOCOL_VERSION,
    Step,
    image_message,
    intrinsics_message,
    messages,
    method_path,
    pose_array,
    pose_message,
)

DEFAULT_TARGET = "127.0.0.1:50051"
__all__ = ["PlannerClient", "PlannerServiceError", "RemoteSession", "Step"]


class PlannerServiceError(RuntimeError):
    """A refused call: ``code`` is the gRPC status (``grpc.StatusCode``), the message the
    server's."""

    def __init__(self, code: Any, message: str):
        super().__init__(f"{getattr(code, 'name', code)}: {message}")
        self.code = code
        self.details = message


class PlannerClient:
    """A connection to a planner service. ``token``: the server's, when it listens beyond
    loopback. ``timeout``: seconds per call."""

    def __init__(self, target: str = DEFAULT_TARGET, token: str | None = None,
                 timeout: float = 120.0, max_message_bytes: int = 64 << 20):
        import grpc

        self._grpc = grpc
        size = max_message_bytes
        self._channel = grpc.insecure_channel(target, options=[
            ("grpc.max_receive_message_length", size), ("grpc.max_send_message_length", size)])
        self._metadata = (("authorization", f"Bearer {token}"),) if token else ()
        self.timeout = timeout
        self._calls = {
            name: self._channel.unary_unary(
                method_path(name), request_serializer=getattr(messages, req).SerializeToString,
                response_deserializer=getattr(messages, rep).FromString)
            for name, (req, rep) in METHODS.items()}

    def call(self, name: str, request: Any, timeout: float | None = None) -> Any:
        """One RPC by name with a request message; PlannerServiceError when refused."""
        try:
            return self._calls[name](request, timeout=timeout or self.timeout,
                                     metadata=self._metadata)
        except self._grpc.RpcError as exc:
            raise PlannerServiceError(exc.code(), exc.details()) from None

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Block until the server answers (raises PlannerServiceError after ``timeout``)."""
        try:
            self._grpc.channel_ready_future(self._channel).result(timeout=timeout)
        except self._grpc.FutureTimeoutError:
            raise PlannerServiceError("UNAVAILABLE", f"no server answered in {timeout:g} s"
                                      ) from None

    def server_info(self) -> dict[str, Any]:
        """Protocol version, model digest, open and maximum sessions, limits, planners."""
        reply = self.call("ServerInfo", messages.ServerInfoRequest())
        return {"protocol_version": reply.protocol_version, "model": reply.model,
                "sessions": reply.sessions, "max_sessions": reply.max_sessions,
                "idle_timeout_s": reply.idle_timeout_s, "planners": list(reply.planners),
                "max_message_bytes": reply.max_message_bytes}

    def start_session(self, planner: str, viewspace: ViewSpace, intrinsics: Intrinsics,
                      **options: Any) -> RemoteSession:
        """A planning session; ``options``: EpisodeOptions of planner.proto (alpha, max_views,
        stop, seed, candidates, epsilon, fixed_candidates, visibility, resolution,
        carve_fraction, cover_order)."""
        vs = messages.ViewSpace(center=list(viewspace.center), radius=viewspace.radius,
                                min_elevation_deg=viewspace.min_elevation_deg,
                                max_elevation_deg=viewspace.max_elevation_deg,
                                ground_z=viewspace.ground_z)
        try:
            opts = messages.EpisodeOptions(**options)
        except (ValueError, TypeError) as exc:
            raise PlannerServiceError("INVALID_ARGUMENT", f"options: {exc}") from None
        reply = self.call("StartSession", messages.StartSessionRequest(
            planner=planner, view_space=vs, intrinsics=intrinsics_message(intrinsics),
            options=opts))
        if reply.protocol_version != PROTOCOL_VERSION:
            raise PlannerServiceError("FAILED_PRECONDITION", f"the server speaks protocol "
                                      f"{reply.protocol_version}, this client {PROTOCOL_VERSION}")
        return RemoteSession(self, reply.session_id, pose_array(reply.first_view, "first_view"),
                             reply.max_views, reply.stop, reply.reads_depth)

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> PlannerClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class RemoteSession:
    """One planning session on the server."""

    client: PlannerClient
    id: str
    first_view: np.ndarray
    """(4, 4) the first view to take."""
    max_views: int
    stop: str
    reads_depth: bool
    """The planner uses depth: send it with every observation."""

    def observe(self, rgb: np.ndarray, mask: np.ndarray, camera_to_world: np.ndarray,
                depth: np.ndarray | None = None, encoding: str | None = None) -> Step:
        """Send the view taken (rgb (H, W, 3) uint8, mask (H, W) bool, depth (H, W) float32
        metres) and where it was taken; returns the next view or done. ``encoding="png"``
        compresses the colour image and the mask on the wire."""
        request = messages.ObserveRequest(
            session_id=self.id, rgb=image_message(rgb, encoding),
            mask=image_message(mask, encoding), camera_to_world=pose_message(camera_to_world))
        if depth is not None:
            request.depth.CopyFrom(image_message(np.asarray(depth, np.float32)))
        reply = self.client.call("Observe", request)

        def optional(name: str) -> Any:
            return getattr(reply, name) if reply.HasField(name) else None

        return Step(reply.done, None if reply.done else pose_array(reply.next_view, "next_view"),
                    reply.stopped_by or None, optional("coverage_predicted"),
                    optional("coverage_estimate"), optional("coverage_bound"),
                    optional("views_left_estimate"), reply.views_taken, reply.views_remaining)

    def reconstruction(self, points: int = 20000, seed: int = 0
                       ) -> np.ndarray:
        """(points, 3) the object from every image so far, world frame."""
        reply = self.client.call("Reconstruction", messages.ReconstructionRequest(
            session_id=self.id, points=points, seed=seed))
        return np.asarray(reply.points, np.float64).reshape(-1, 3)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3), faces (F, 3)) of the carved belief (hull and depth planners)."""
        reply = self.client.call("Reconstruction", messages.ReconstructionRequest(
            session_id=self.id, mesh=True))
        return (np.asarray(reply.vertices, np.float64).reshape(-1, 3),
                np.asarray(reply.faces, np.int64).reshape(-1, 3))

    def end(self) -> int:
        """Close the session; returns the views it took."""
        return int(self.client.call("EndSession", messages.EndSessionRequest(
            session_id=self.id)).views_taken)
