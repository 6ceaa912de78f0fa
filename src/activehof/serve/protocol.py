"""The wire protocol: message classes built at run time from the shipped descriptor, and the
conversions between messages and the project's arrays.

``planner.proto`` is the protocol's source (give it to ``protoc`` for a client in any
language); ``planner.desc`` is the same file compiled to a ``FileDescriptorSet`` (``python -m
activehof.serve.protocol``, which needs ``grpcio-tools`` at development time only). The message
classes are built from ``planner.desc`` with protobuf's descriptor pool and message factory
rather than shipped as ``protoc`` gencode: gencode from protoc N refuses to import under a
protobuf runtime older than N, which would tie the package to the newest protobuf, while a
descriptor works with every runtime from 4.21 on (``protobuf>=4.25`` in pyproject.toml). The
service needs no generated stubs either: the server registers generic handlers and the client
calls methods by path.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from activehof.geometry.camera import Intrinsics, depth_in_metres

PROTOCOL_VERSION = "1"
PACKAGE = "activehof.planner.v1"
SERVICE = f"{PACKAGE}.Planner"
METHODS: dict[str, tuple[str, str]] = {
    "StartSession": ("StartSessionRequest", "StartSessionReply"),
    "Observe": ("ObserveRequest", "ObserveReply"),
    "Reconstruction": ("ReconstructionRequest", "ReconstructionReply"),
    "EndSession": ("EndSessionRequest", "EndSessionReply"),
    "ServerInfo": ("ServerInfoRequest", "ServerInfoReply"),
}
"""Each RPC: its request and reply message names."""
HERE = Path(__file__).resolve().parent
PROTO, DESCRIPTOR = HERE / "planner.proto", HERE / "planner.desc"


@dataclass
class Step:
    """The service's answer to one observation (an ObserveReply as Python values)."""

    done: bool
    """The episode stopped: there is no next view."""
    next_view: np.ndarray | None
    """(4, 4) camera_to_world of the next view to take (None when done)."""
    stopped_by: str | None
    """When done: "own", "calibrated" or "cap"."""
    coverage_predicted: float | None
    """The planner's own coverage estimate (None for planners without one)."""
    coverage_estimate: float | None
    """The calibrated estimate of the true coverage (None without a calibration)."""
    coverage_bound: float | None
    """The calibrated lower bound on the true coverage for the target alpha."""
    views_left_estimate: int | None
    """Cover planners: the views they still need, the next one included."""
    views_taken: int
    views_remaining: int
    """The budget: max_views - views_taken."""


class ProtocolError(ValueError):
    """A request that does not say what it must; the message names the field."""


def _message_classes() -> dict[str, Any]:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(DESCRIPTOR.read_bytes())
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    get = getattr(message_factory, "GetMessageClass", None)  # protobuf >= 4.22
    classes = {}
    for file in files.file:
        for message in file.message_type:
            desc = pool.FindMessageTypeByName(f"{file.package}.{message.name}")
            classes[message.name] = (get(desc) if get is not None else
                                     message_factory.MessageFactory(pool).GetPrototype(desc))
    return classes


class _Messages:
    """Message classes by name, built on first use (``messages.Pose(...)``)."""

    _classes: dict[str, Any] | None = None

    def __getattr__(self, name: str) -> Any:
        if _Messages._classes is None:
            _Messages._classes = _message_classes()
        try:
            return _Messages._classes[name]
        except KeyError:
            raise AttributeError(name) from None


messages = _Messages()


def method_path(name: str) -> str:
    """The gRPC path of an RPC, e.g. ``/activehof.planner.v1.Planner/Observe``."""
    return f"/{SERVICE}/{name}"


def pose_message(pose: np.ndarray) -> Any:
    """A (4, 4) camera_to_world as a Pose message."""
    return messages.Pose(matrix=np.asarray(pose, dtype=np.float64).reshape(16).tolist())


def pose_array(msg: Any, field: str) -> np.ndarray:
    """A Pose message as (4, 4), checked: 16 finite values forming a rigid transform."""
    values = np.asarray(msg.matrix, dtype=np.float64)
    if values.size != 16:
        raise ProtocolError(f"{field}: a pose is 16 values (4x4, row-major), got {values.size}")
    pose = values.reshape(4, 4)
    if not np.all(np.isfinite(pose)):
        raise ProtocolError(f"{field}: the pose has NaN or inf entries")
    rot = pose[:3, :3]
    if (not np.allclose(pose[3], [0, 0, 0, 1]) or not np.allclose(rot.T @ rot, np.eye(3),
                                                                   atol=1e-4)
            or np.linalg.det(rot) < 0):
        raise ProtocolError(f"{field}: the pose is not a rigid transform (a rotation and a "
                            "translation, last row 0 0 0 1; docs/conventions.md)")
    return pose


def intrinsics_message(k: Intrinsics) -> Any:
    return messages.Intrinsics(width=int(k.width), height=int(k.height), fx=k.fx, fy=k.fy,
                               cx=k.cx, cy=k.cy)


def intrinsics_from(msg: Any) -> Intrinsics:
    try:
        return Intrinsics(int(msg.width), int(msg.height), msg.fx, msg.fy, msg.cx, msg.cy)
    except ValueError as exc:
        raise ProtocolError(f"intrinsics: {exc}") from None


RAW: dict[str, tuple[np.dtype, int]] = {
    "rgb8": (np.dtype(np.uint8), 3), "mono8": (np.dtype(np.uint8), 1),
    "32FC1": (np.dtype("<f4"), 1), "16UC1": (np.dtype("<u2"), 1)}
"""Raw encodings: element type and channels."""


def image_message(array: np.ndarray, encoding: str | None = None) -> Any:
    """An array as an Image message: (H, W, 3) uint8 -> rgb8, (H, W) bool/uint8 -> mono8,
    (H, W) float -> 32FC1; ``encoding="png"`` compresses (colour, mask or uint16 depth)."""
    a = np.asarray(array)
    h, w = a.shape[:2]
    if a.dtype == np.bool_:
        a = a.astype(np.uint8) * 255
    if encoding in ("png", "jpeg"):
        from PIL import Image

        buffer = io.BytesIO()
        Image.fromarray(a).save(buffer, format=encoding)
        return messages.Image(encoding=encoding, width=w, height=h, data=buffer.getvalue())
    if encoding is None:
        encoding = ("rgb8" if a.ndim == 3 else "mono8" if a.dtype == np.uint8 else
                    "16UC1" if a.dtype == np.uint16 else "32FC1")
    dtype, _ = RAW[encoding]
    return messages.Image(encoding=encoding, width=w, height=h,
                          data=np.ascontiguousarray(a, dtype=dtype).tobytes())


def image_array(msg: Any, field: str, kind: str, k: Intrinsics) -> np.ndarray:
    """An Image message as the project's array: ``kind`` "rgb" (H, W, 3) uint8, "mask"
    (H, W) bool or "depth" (H, W) float32 metres; its size must be the session camera's."""
    if (msg.width, msg.height) != (k.width, k.height):
        raise ProtocolError(f"{field}: the image is {msg.width}x{msg.height} but the session's "
                            f"camera is {k.width}x{k.height}")
    enc = msg.encoding
    if enc in ("png", "jpeg"):
        from PIL import Image

        try:
            with Image.open(io.BytesIO(msg.data)) as im:
                # The header's size is checked before decoding: a small file may claim a giant
                # image (a decompression bomb).
                if im.size != (k.width, k.height):
                    raise ProtocolError(f"{field}: the {enc} image is {im.size[0]}x{im.size[1]}, "
                                        f"its message says {msg.width}x{msg.height}")
                im.load()
                pixels = np.asarray(im.convert("RGB") if kind == "rgb" else im)
        except (OSError, Image.DecompressionBombError) as exc:
            raise ProtocolError(f"{field}: the {enc} data does not decode ({exc})") from None
    elif enc in RAW:
        dtype, channels = RAW[enc]
        expected = k.width * k.height * channels * dtype.itemsize
        if len(msg.data) != expected:
            raise ProtocolError(f"{field}: {enc} data of {msg.width}x{msg.height} pixels is "
                                f"{expected} bytes, got {len(msg.data)}")
        pixels = np.frombuffer(msg.data, dtype=dtype).reshape(
            (k.height, k.width) if channels == 1 else (k.height, k.width, channels))
    else:
        raise ProtocolError(f"{field}: unknown encoding {enc!r} (use rgb8, mono8, 32FC1, 16UC1, "
                            "png or jpeg)")
    return _as_kind(pixels, field, kind)


def _as_kind(pixels: np.ndarray, field: str, kind: str) -> np.ndarray:
    if kind == "rgb":
        if pixels.ndim != 3 or pixels.dtype != np.uint8:
            raise ProtocolError(f"{field}: colour must be rgb8 (or png/jpeg colour)")
        return np.ascontiguousarray(pixels)
    if kind == "mask":
        if pixels.ndim == 3:
            pixels = pixels.max(axis=2)
        return np.asarray(pixels > 0)
    if pixels.ndim != 2:
        raise ProtocolError(f"{field}: depth is one channel (32FC1 metres, 16UC1 millimetres)")
    return depth_in_metres(pixels)


def compile_descriptor() -> None:
    """Regenerate planner.desc from planner.proto (development only: needs grpcio-tools)."""
    from grpc_tools import protoc

    code = protoc.main(["protoc", f"-I{HERE}", f"--descriptor_set_out={DESCRIPTOR}",
                        str(PROTO)])
    if code:
        raise SystemExit(f"protoc failed ({code})")


if __name__ == "__main__":
    compile_descriptor()
