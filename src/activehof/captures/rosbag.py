"""ROS 1 ``.bag`` and ROS 2 (sqlite3 ``.db3`` or ``.mcap``) bags -> the project's capture.

``activehof import BAG --format rosbag`` (docs/captures.md). The bag is read with ``rosbags``
(pure Python, no ROS install; extra ``activehof[ros]``):

* colour images: ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8, mono16) or
  ``sensor_msgs/CompressedImage`` (PNG, JPEG); optional depth (16UC1 millimetres, 32FC1 metres,
  or compressedDepth PNG) and mask images, each matched to the colour image nearest in time;
* ``sensor_msgs/CameraInfo``: K and the distortion (plumb_bob, rational_polynomial and
  equidistant are undistorted to the same K; any other model with non-zero coefficients is
  refused); ROS puts pixel centres on integers, this project on integer + 0.5
  (docs/conventions.md), so cx and cy gain half a pixel;
* ``tf`` and ``tf_static``: the camera's optical frame (the image header's ``frame_id``) in the
  base frame at each image's stamp, chained through the tf tree and interpolated between the
  samples that bracket the stamp (linear translation, slerp rotation); no extrapolation.

ROS optical frames are x right, y down, z forward: the project's camera axes, so the poses need
no axis change. The frames are written as a nerfstudio folder (:func:`extract_bag`) and imported
by :func:`activehof.captures.importer.import_capture` (alignment, rolls, masks, hull), with the
base frame's +z (REP 103) as the default up axis.
"""

from __future__ import annotations

import io
import os
import struct
import tempfile
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from activehof.captures.formats import OPENGL_TO_OPENCV, CaptureError, rigid
from activehof.geometry.camera import Intrinsics, depth_in_metres, invert_rigid
from activehof.io import atomic_save_png, atomic_savez, atomic_write_json, read_json

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")  # ROS 1 bags may hold either
DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "equidistant")
SYNC_TOLERANCE_S = 0.02
"""Default: a depth or mask image belongs to the colour image within 20 ms of it."""


@dataclass(frozen=True)
class BagTopics:
    """Which topics and frames of a bag make the capture (None: found in the bag)."""

    image: str | None = None
    """Colour images; None: the bag's one Image/CompressedImage topic (besides depth and mask)."""
    camera_info: str | None = None
    """CameraInfo; None: the one beside the image topic, or the bag's only one."""
    depth: str | None = None
    """Depth images registered to the colour camera (optional)."""
    mask: str | None = None
    """Object masks, non-zero on the object (optional; else the import segments)."""
    base_frame: str | None = None
    """The world of the poses; None: the root of the camera's tf tree."""
    camera_frame: str | None = None
    """The camera's optical frame; None: the image header's frame_id."""
    sync_tolerance_s: float = SYNC_TOLERANCE_S
    """Largest stamp difference of a depth or mask image from its colour image."""


@dataclass
class BagFrames:
    """The colour images of a bag that could be posed, with what belongs to them."""

    rgb: list[np.ndarray]
    """(H, W, 3) uint8 per view, undistorted."""
    camera_to_base: np.ndarray
    """(V, 4, 4) the optical frame in the base frame at each image's stamp."""
    intrinsics: list[Intrinsics]
    """Per view, this project's pixel convention (centres at + 0.5)."""
    stamps_ns: list[int]
    """Each image's header stamp."""
    masks: list[np.ndarray] | None = None
    """(H, W) bool per view, when a mask topic was given."""
    depth: list[np.ndarray] | None = None
    """(H, W) float32 metres per view (0: no reading), when a depth topic was given."""
    info: dict[str, Any] = field(default_factory=dict)
    """Topics, frames, distortion and what was skipped (for capture.json)."""


def _stamp_ns(msg: Any, log_time: int) -> int:
    stamp = msg.header.stamp
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return ns or int(log_time)  # an unstamped header: the time it was recorded


def _field(msg: Any, name: str) -> Any:
    """A CameraInfo field in ROS 2 (``k``) or ROS 1 (``K``) spelling."""
    return getattr(msg, name, None) if hasattr(msg, name) else getattr(msg, name.upper())


def _pixels(msg: Any, topic: str) -> np.ndarray:
    """An Image message as an array (H, W) or (H, W, C) of its encoding's dtype, RGB order."""
    enc = str(msg.encoding).lower()
    layouts = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "rgba8": (np.uint8, 4),
               "bgra8": (np.uint8, 4), "mono8": (np.uint8, 1), "8uc1": (np.uint8, 1),
               "8uc3": (np.uint8, 3), "mono16": (np.uint16, 1), "16uc1": (np.uint16, 1),
               "32fc1": (np.float32, 1)}
    if enc not in layouts:
        raise CaptureError(f"{topic}: image encoding {msg.encoding!r} is not supported (use one of "
                           f"{', '.join(layouts)})")
    dtype, channels = layouts[enc]
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    row = w * channels * dt.itemsize
    if step < row or data.size < step * h:
        raise CaptureError(f"{topic}: a {w}x{h} {msg.encoding} image has {data.size} bytes with "
                           f"step {step}; the message is truncated")
    pixels = data[:step * h].reshape(h, step)[:, :row].copy().view(dt).reshape(h, w, channels)
    pixels = pixels.astype(dt.newbyteorder("="))
    if enc.startswith("bgr") or enc == "8uc3":  # cv_bridge's default for 8UC3 is BGR
        pixels[..., :3] = pixels[..., 2::-1]
    return pixels[..., 0] if channels == 1 else pixels[..., :3]


def _decode(msg: Any, msgtype: str, topic: str, kind: str) -> np.ndarray:
    """A colour (H, W, 3) uint8, mask (H, W) bool or depth (H, W) float32 metres image."""
    from PIL import Image

    if msgtype.endswith("CompressedImage"):
        data, fmt = bytes(msg.data), str(msg.format)
        if "compresseddepth" in fmt.lower():
            if kind != "depth" or not fmt.startswith("16UC1"):
                raise CaptureError(f"{topic}: compressedDepth {fmt!r} is supported for 16UC1 "
                                   "depth only; record raw 32FC1 depth instead")
            data = data[struct.calcsize("<iff"):]  # image_transport's ConfigHeader
        try:
            with Image.open(io.BytesIO(data)) as im:
                pixels = (np.asarray(im) if kind == "depth" else
                          np.asarray(im.convert("L" if kind == "mask" else "RGB")))
        except OSError as exc:
            raise CaptureError(f"{topic}: a CompressedImage ({fmt!r}) does not decode ({exc})"
                               ) from None
    else:
        pixels = _pixels(msg, topic)
    if kind == "rgb":
        if pixels.dtype != np.uint8:  # mono16, 32FC1, ...: not a photograph to import as colour
            raise CaptureError(f"{topic}: colour images must be 8-bit (rgb8, bgr8, mono8, "
                               f"...), got {pixels.dtype} pixels; record an 8-bit image topic")
        return np.repeat(pixels[..., None], 3, 2) if pixels.ndim == 2 else pixels
    if kind == "mask":
        return (pixels.max(axis=2) if pixels.ndim == 3 else pixels) > (127 if pixels.dtype ==
                                                                      np.uint8 else 0)
    if pixels.ndim != 2:
        raise CaptureError(f"{topic}: depth must be one channel (16UC1 mm or 32FC1 m)")
    return depth_in_metres(pixels)


def camera_intrinsics(info: Any, topic: str) -> tuple[Intrinsics, str, np.ndarray]:
    """Intrinsics (this project's pixel convention), distortion model and coefficients of a
    CameraInfo; refuses a region of interest or binning, and unknown non-zero distortion."""
    k = np.asarray(_field(info, "k"), dtype=np.float64)
    w, h = int(info.width), int(info.height)
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0 or w <= 0 or h <= 0:
        raise CaptureError(f"{topic}: CameraInfo has no usable K ({k.tolist()}) or size {w}x{h}; "
                           "is the camera calibrated?")
    roi = info.roi
    if int(info.binning_x) > 1 or int(info.binning_y) > 1 or int(roi.width) or int(roi.height):
        raise CaptureError(f"{topic}: CameraInfo uses binning or a region of interest; record the "
                           "full-resolution image")
    d = np.asarray(_field(info, "d"), dtype=np.float64)
    model = str(info.distortion_model)
    if np.any(d != 0) and model not in DISTORTION_MODELS:
        raise CaptureError(f"{topic}: distortion model {model!r} with coefficients {d.tolist()} "
                           f"cannot be undistorted (supported: {', '.join(DISTORTION_MODELS)}); "
                           "record rectified images (image_rect) with their CameraInfo")
    return Intrinsics(w, h, k[0], k[4], k[2] + 0.5, k[5] + 0.5), model, d


def distort(x: np.ndarray, y: np.ndarray, model: str, d: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Normalised undistorted image coordinates -> distorted ones (OpenCV's models)."""
    c = np.zeros(8)
    c[:min(8, d.size)] = d[:8]
    if model == "equidistant":
        r = np.hypot(x, y)
        theta = np.arctan(r)
        t2 = theta ** 2
        theta_d = theta * (1 + c[0] * t2 + c[1] * t2 ** 2 + c[2] * t2 ** 3 + c[3] * t2 ** 4)
        scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-12), 1.0)
        return x * scale, y * scale
    k1, k2, p1, p2, k3, k4, k5, k6 = c
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    return (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)


def undistort(image: np.ndarray, k: Intrinsics, model: str, d: np.ndarray,
              nearest: bool = False) -> np.ndarray:
    """The image as a pinhole camera with the same K would see it (bilinear, or nearest for
    masks and depth); pixels that come from outside the image are 0."""
    if not np.any(d != 0):
        return image
    from scipy.ndimage import map_coordinates

    # ROS pixel coordinates: centres on integers (cx, cy here are this project's, + 0.5).
    v, u = np.mgrid[0:k.height, 0:k.width].astype(np.float64)
    xd, yd = distort((u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, model, d)
    coords = [yd * k.fy + k.cy - 0.5, xd * k.fx + k.cx - 0.5]
    order = 0 if nearest else 1
    planes = image[..., None] if image.ndim == 2 else image
    out = np.stack([map_coordinates(planes[..., c].astype(np.float64), coords, order=order,
                                    mode="constant", cval=0.0) for c in range(planes.shape[2])],
                   axis=-1)
    if image.dtype == np.uint8:
        out = np.clip(np.rint(out), 0, 255)
    out = out.astype(image.dtype)
    return out[..., 0] if image.ndim == 2 else out


class TransformBuffer:
    """tf and tf_static of a bag: look up one frame in another at a time, interpolated."""

    def __init__(self) -> None:
        self._samples: dict[str, list[tuple[int, np.ndarray, np.ndarray]]] = defaultdict(list)
        self._parent: dict[str, str] = {}
        self._static: set[str] = set()

    def add(self, parent: str, child: str, stamp_ns: int, translation: np.ndarray,
            quat_xyzw: np.ndarray, static: bool) -> None:
        """One transform: ``child``'s pose in ``parent``."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if self._parent.setdefault(child, parent) != parent:
            raise CaptureError(f"tf: frame {child!r} has two parents, {self._parent[child]!r} "
                               f"and {parent!r}; a tf tree gives each frame one")
        if static:
            self._static.add(child)
            self._samples[child] = []
        self._samples[child].append((int(stamp_ns), np.asarray(translation, float),
                                     np.asarray(quat_xyzw, float)))

    @property
    def frames(self) -> set[str]:
        return set(self._parent) | set(self._parent.values())

    def root(self, frame: str) -> str:
        while frame in self._parent:
            frame = self._parent[frame]
        return frame

    def _edge(self, child: str, stamp_ns: int) -> np.ndarray:
        samples = self._samples[child]
        if child in self._static:
            _, t, q = samples[-1]
            return rigid(Rotation.from_quat(q).as_matrix(), t)
        samples.sort(key=lambda s: s[0])
        stamps = np.array([s[0] for s in samples])
        if stamp_ns < stamps[0] or stamp_ns > stamps[-1]:
            raise _Extrapolation(f"{self._parent[child]} -> {child} is known from "
                                 f"{stamps[0] * 1e-9:.3f} s to {stamps[-1] * 1e-9:.3f} s")
        i = int(np.searchsorted(stamps, stamp_ns))
        if stamps[i] == stamp_ns:
            return rigid(Rotation.from_quat(samples[i][2]).as_matrix(), samples[i][1])
        (t0, p0, q0), (t1, p1, q1) = samples[i - 1], samples[i]
        a = (stamp_ns - t0) / (t1 - t0)
        rot = Slerp([0.0, 1.0], Rotation.from_quat([q0, q1]))([a])[0]
        return rigid(rot.as_matrix(), (1 - a) * p0 + a * p1)

    def _to_root(self, frame: str, stamp_ns: int) -> np.ndarray:
        pose = np.eye(4)
        while frame in self._parent:
            pose = self._edge(frame, stamp_ns) @ pose
            frame = self._parent[frame]
        return pose

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        """(4, 4) ``source``'s pose in ``target`` at ``stamp_ns``: p_target = T @ p_source.
        Raises CaptureError when the frames are not connected, _Extrapolation outside the
        samples."""
        target, source = target.lstrip("/"), source.lstrip("/")
        for frame in (target, source):
            if frame not in self.frames:
                known = ", ".join(sorted(self.frames)) or "none"
                raise CaptureError(f"tf: no transform involves frame {frame!r} (the bag's tf "
                                   f"frames: {known}); check --base-frame and --camera-frame")
        if self.root(target) != self.root(source):
            raise CaptureError(f"tf: frames {target!r} and {source!r} are not connected (their "
                               f"trees have roots {self.root(target)!r} and "
                               f"{self.root(source)!r}): a transform is missing from the bag")
        return invert_rigid(self._to_root(target, stamp_ns)) @ self._to_root(source, stamp_ns)


class _Extrapolation(CaptureError):
    """A stamp outside the tf samples of some link."""


def _topics_of(reader: Any, types: Iterable[str]) -> list[str]:
    types = tuple(types)
    return sorted({c.topic for c in reader.connections if c.msgtype in types})


def _messages(reader: Any, topic: str) -> list[tuple[int, Any, str]]:
    """(stamp ns, message, msgtype) of every message on ``topic``, by stamp."""
    conns = [c for c in reader.connections if c.topic == topic]
    out = [(_stamp_ns(msg, t), msg, c.msgtype) for c, t, raw in reader.messages(connections=conns)
           for msg in (reader.deserialize(raw, c.msgtype),)]
    return sorted(out, key=lambda m: m[0])


def _choose_topic(given: str | None, found: list[str], what: str, option: str,
                  near: str | None = None) -> str:
    if given is not None:
        if given not in found:
            raise CaptureError(f"{option} {given}: no {what} topic of that name in the bag (it "
                               f"has: {', '.join(found) or 'none'})")
        return given
    if near is not None:
        beside = [t for t in found if t.rsplit("/", 1)[0] == near.rsplit("/", 1)[0]]
        if len(beside) == 1:
            return beside[0]
    if len(found) != 1:
        raise CaptureError(f"the bag has {len(found)} {what} topics ({', '.join(found) or 'none'})"
                           f"; name one with {option}")
    return found[0]


def _nearest(stamps: np.ndarray, t: int) -> int:
    i = int(np.clip(np.searchsorted(stamps, t), 1, len(stamps) - 1)) if len(stamps) > 1 else 0
    return i - 1 if len(stamps) > 1 and abs(stamps[i - 1] - t) <= abs(stamps[i] - t) else i


def read_bag(path: str | Path, topics: BagTopics | None = None) -> BagFrames:
    """The posed, undistorted frames of a ROS 1 or ROS 2 bag (see the module docstring).

    An image is skipped when the tf samples do not reach its stamp, or when a depth or mask
    topic has no image within the sync tolerance of it; ``info["skipped"]`` counts them, and a
    bag where every image is skipped is refused with the reason.
    """
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise CaptureError("reading ROS bags needs rosbags: pip install 'activehof[ros]'"
                           ) from None
    topics = topics or BagTopics()
    path = Path(path)
    if not path.exists():
        raise CaptureError(f"bag not found: {path}")
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:  # rosbags raises its own error types for each kind of bad file
        raise CaptureError(f"{path} is not a readable ROS 1 or ROS 2 bag ({exc})") from None
    try:
        images = [t for t in _topics_of(reader, IMAGE_TYPES)
                  if t not in (topics.depth, topics.mask)]
        image_topic = _choose_topic(topics.image, images, "Image/CompressedImage",
                                    "--image-topic")
        info_topic = _choose_topic(topics.camera_info, _topics_of(reader, [CAMERA_INFO_TYPE]),
                                   "CameraInfo", "--camera-info-topic", near=image_topic)
        extra = {kind: _choose_topic(t, _topics_of(reader, IMAGE_TYPES), kind,
                                     f"--{kind}-topic")
                 for kind, t in (("depth", topics.depth), ("mask", topics.mask)) if t}
        colour = _messages(reader, image_topic)
        infos = _messages(reader, info_topic)
        others = {kind: _messages(reader, t) for kind, t in extra.items()}
        tf = TransformBuffer()
        for topic in _topics_of(reader, TF_TYPES):
            for _, msg, _ in _messages_raw(reader, topic):
                for tr in msg.transforms:
                    t, q = tr.transform.translation, tr.transform.rotation
                    tf.add(tr.header.frame_id, tr.child_frame_id, _stamp_ns(tr, 0),
                           np.array([t.x, t.y, t.z]), np.array([q.x, q.y, q.z, q.w]),
                           static=topic.rstrip("/").endswith("tf_static"))
    finally:
        reader.close()
    if not colour:
        raise CaptureError(f"{image_topic} has no messages")
    if not infos:
        raise CaptureError(f"{info_topic}: no CameraInfo arrived in the bag, so the camera is "
                           "unknown; record the camera_info topic with the images")
    return _pose_frames(path, colour, infos, others, tf, topics,
                        {"image": image_topic, "camera_info": info_topic, **extra})


def _messages_raw(reader: Any, topic: str) -> list[tuple[int, Any, str]]:
    """Messages of a topic in bag order (tf messages carry their stamps per transform)."""
    conns = [c for c in reader.connections if c.topic == topic]
    return [(t, reader.deserialize(raw, c.msgtype), c.msgtype)
            for c, t, raw in reader.messages(connections=conns)]


def _pose_frames(path: Path, colour: list, infos: list, others: dict[str, list],
                 tf: TransformBuffer, topics: BagTopics, names: dict[str, str]) -> BagFrames:
    tol_ns = int(round(topics.sync_tolerance_s * 1e9))
    info_stamps = np.array([m[0] for m in infos])
    other_stamps = {kind: np.array([m[0] for m in msgs]) for kind, msgs in others.items()}
    camera_frame = topics.camera_frame or str(colour[0][1].header.frame_id).lstrip("/")
    if not camera_frame:
        raise CaptureError(f"{names['image']}: the images name no frame_id; give the camera's "
                           "optical frame with --camera-frame")
    if camera_frame not in tf.frames:
        raise CaptureError(f"tf: no transform involves the camera frame {camera_frame!r} (the "
                           f"bag's tf frames: {', '.join(sorted(tf.frames)) or 'none'}); record "
                           "tf/tf_static, or name the optical frame with --camera-frame")
    base = topics.base_frame or tf.root(camera_frame)
    frames = BagFrames([], np.zeros((0, 4, 4)), [], [],
                       [] if "mask" in others else None, [] if "depth" in others else None)
    skipped: dict[str, int] = defaultdict(int)
    poses, models = [], set()
    first_error = ""
    for stamp, msg, msgtype in colour:
        matched = {}
        for kind, stamps in other_stamps.items():
            j = _nearest(stamps, stamp)
            if abs(int(stamps[j]) - stamp) <= tol_ns:
                matched[kind] = others[kind][j]
        if len(matched) < len(others):
            skipped[f"no {'/'.join(sorted(set(others) - set(matched)))} within "
                    f"{topics.sync_tolerance_s:g} s"] += 1
            continue
        try:
            pose = tf.lookup(base, camera_frame, stamp)
        except _Extrapolation as exc:
            skipped["tf does not reach the stamp"] += 1
            first_error = first_error or str(exc)
            continue
        k, model, d = camera_intrinsics(infos[_nearest(info_stamps, stamp)][1],
                                        names["camera_info"])
        rgb = _decode(msg, msgtype, names["image"], "rgb")
        if rgb.shape[:2] != (k.height, k.width):
            raise CaptureError(f"{names['image']}: images are {rgb.shape[1]}x{rgb.shape[0]} but "
                               f"{names['camera_info']} says {k.width}x{k.height}")
        frames.rgb.append(undistort(rgb, k, model, d))
        for kind, store in (("mask", frames.masks), ("depth", frames.depth)):
            if kind in matched:
                _, m, mtype = matched[kind]
                image = _decode(m, mtype, names[kind], kind)
                if image.shape != rgb.shape[:2]:
                    raise CaptureError(f"{names[kind]}: {kind} images are {image.shape[1]}x"
                                       f"{image.shape[0]}, the colour images {k.width}x"
                                       f"{k.height}; record the {kind} registered to colour")
                assert store is not None
                store.append(undistort(image, k, model, d, nearest=True))
        poses.append(pose)
        frames.intrinsics.append(k)
        frames.stamps_ns.append(stamp)
        models.add(model if np.any(d != 0) else "none")
    if not poses:
        reasons = "; ".join(f"{n} images: {why}" for why, n in skipped.items())
        raise CaptureError(f"{path}: none of the {len(colour)} images of {names['image']} could "
                           f"be used ({reasons}){': ' + first_error if first_error else ''}")
    frames.camera_to_base = np.stack(poses)
    frames.info = {"topics": names, "base_frame": base, "camera_frame": camera_frame,
                   "images_in_bag": len(colour), "skipped": dict(skipped),
                   "sync_tolerance_s": topics.sync_tolerance_s,
                   "distortion": sorted(models), "stamps_ns": frames.stamps_ns}
    return frames


def extract_bag(frames: BagFrames, folder: str | Path) -> Path | None:
    """Write the frames as a nerfstudio folder: ``transforms.json`` (OpenGL camera axes, as
    nerfstudio wants), ``images/NNNNNN.png`` and, with masks, ``masks/NNNNNN.png``; returns the
    masks folder (None without masks)."""
    folder = Path(folder)
    entries = []
    for i, (rgb, k, pose) in enumerate(zip(frames.rgb, frames.intrinsics, frames.camera_to_base,
                                           strict=True)):
        atomic_save_png(folder / "images" / f"{i:06d}.png", rgb)
        entries.append({"file_path": f"images/{i:06d}.png", "w": k.width, "h": k.height,
                        "fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy,
                        "transform_matrix": (pose @ OPENGL_TO_OPENCV).tolist()})
    atomic_write_json(folder / "transforms.json", {"frames": entries})
    if frames.masks is None:
        return None
    for i, mask in enumerate(frames.masks):
        atomic_save_png(folder / "masks" / f"{i:06d}.png", mask.astype(np.uint8) * 255)
    return folder / "masks"


def _roll_depth(depth: np.ndarray, k: Intrinsics, angle_deg: float) -> np.ndarray:
    """Depth rolled as :func:`activehof.captures.frame.roll_view` rolls the mask (nearest:
    depth must not blend across edges); z-depth is unchanged by a roll."""
    from PIL import Image

    from activehof.captures.frame import roll_resample

    if abs(angle_deg) <= 0.5:
        return depth
    return roll_resample(depth.astype(np.float32), k, np.radians(angle_deg),
                         Image.Resampling.NEAREST).astype(np.float32)


def import_rosbag(bag: str | Path, out: str | Path, topics: BagTopics | None = None,
                  up: str | None = "+z", **import_options: Any) -> dict:
    """Import a bag into ``out`` as ``activehof import`` does (see the module docstring);
    returns the summary written as capture.json, which also records the bag's topics, frames,
    stamps and skipped images. ``up``: the base frame's up axis (REP 103: +z).
    ``import_options``: those of :func:`~activehof.captures.importer.import_capture` (not
    ``masks``: a mask topic gives the masks). With a depth topic views.npz also holds ``depth``
    (V, H, W) float32 metres, rolled upright with its image."""
    from activehof.captures.importer import import_capture

    frames = read_bag(bag, topics)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # Import into a scratch folder beside OUT, then move the finished files in: a failure
    # leaves OUT as it was.
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{out.name}-") as scratch:
        extracted, staged = Path(scratch) / "extracted", Path(scratch) / "capture"
        masks = extract_bag(frames, extracted)
        summary = import_capture(extracted, "transforms", staged, up, masks, **import_options)
        if frames.depth is not None:
            with np.load(staged / "views.npz") as z:
                arrays = dict(z)
            arrays["depth"] = np.stack([
                _roll_depth(d, k, roll) for d, k, roll in
                zip(frames.depth, frames.intrinsics, summary["roll_to_upright_deg"],
                    strict=True)])
            atomic_savez(staged / "views.npz", **arrays)
        summary.update(source=str(bag), format="rosbag", masks=(
            f"topic {frames.info['topics']['mask']}" if masks is not None else summary["masks"]),
            out=str(out), rosbag=frames.info)
        atomic_write_json(staged / "capture.json", summary)
        out.mkdir(parents=True, exist_ok=True)
        for file in staged.iterdir():
            os.replace(file, out / file.name)
    return read_json(out / "capture.json", "capture summary")
