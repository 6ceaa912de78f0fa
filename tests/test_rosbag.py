"""ROS bags -> captures (``activehof import BAG --format rosbag``), on bags written with rosbags:
ROS 1 ``.bag``, ROS 2 sqlite3 and ROS 2 mcap."""

from __future__ import annotations

import io
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

pytest.importorskip("rosbags")

from rosbags.rosbag1 import Writer as Ros1Writer  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Ros2Writer  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from activehof.captures.formats import CaptureError, read_middlebury, rigid  # noqa: E402
from activehof.captures.rosbag import (  # noqa: E402
    BagTopics,
    TransformBuffer,
    distort,
    import_rosbag,
    read_bag,
    undistort,
)
from activehof.geometry.camera import Intrinsics, invert_rigid  # noqa: E402

TEMPLE = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-capture" / "temple"
KINDS = ("ros1", "sqlite3", "mcap")
SEC = 1_000_000_000
ARM_TO_CAMERA = rigid(Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_matrix(), [0.01, 0.02, 0.05])
"""The static link from the moving arm frame to the camera's optical frame."""


@dataclass
class BagWriter:
    """Writes sensor_msgs / tf2_msgs messages into a ROS 1 or ROS 2 bag, as a robot would."""

    path: Path
    kind: str
    _messages: list[tuple[str, str, int, object]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.ts = get_typestore(Stores.ROS1_NOETIC if self.kind == "ros1" else Stores.ROS2_HUMBLE)
        if "tf2_msgs/msg/TFMessage" not in self.ts.types:  # rosbags' noetic store lacks it
            self.ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                "tf2_msgs/msg/TFMessage"))
        self.empty_topics: list[tuple[str, str]] = []

    def _t(self, name: str):
        return self.ts.types[name]

    def header(self, stamp: int, frame: str):
        time = self._t("builtin_interfaces/msg/Time")(sec=stamp // SEC, nanosec=stamp % SEC)
        extra = {"seq": 0} if self.kind == "ros1" else {}
        return self._t("std_msgs/msg/Header")(stamp=time, frame_id=frame, **extra)

    def add(self, topic: str, msgtype: str, stamp: int, msg) -> None:
        self._messages.append((topic, msgtype, stamp, msg))

    def image(self, topic: str, stamp: int, pixels: np.ndarray, encoding: str,
              frame: str = "camera_optical") -> None:
        data = np.ascontiguousarray(pixels)
        h, w = data.shape[:2]
        msg = self._t("sensor_msgs/msg/Image")(
            header=self.header(stamp, frame), height=h, width=w, encoding=encoding,
            is_bigendian=0, step=data.nbytes // h,
            data=np.frombuffer(data.tobytes(), np.uint8))
        self.add(topic, "sensor_msgs/msg/Image", stamp, msg)

    def compressed(self, topic: str, stamp: int, rgb: np.ndarray, fmt: str = "png") -> None:
        from PIL import Image

        buffer = io.BytesIO()
        Image.fromarray(rgb).save(buffer, format=fmt)
        msg = self._t("sensor_msgs/msg/CompressedImage")(
            header=self.header(stamp, "camera_optical"), format=fmt,
            data=np.frombuffer(buffer.getvalue(), np.uint8))
        self.add(topic, "sensor_msgs/msg/CompressedImage", stamp, msg)

    def camera_info(self, topic: str, stamp: int, k: Intrinsics, model: str = "plumb_bob",
                    d: tuple[float, ...] = (0.0,) * 5) -> None:
        # ROS puts pixel centres on integers: cx, cy are this project's minus half a pixel.
        kmat = [k.fx, 0.0, k.cx - 0.5, 0.0, k.fy, k.cy - 0.5, 0.0, 0.0, 1.0]
        roi = self._t("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0,
                                                          width=0, do_rectify=False)
        arrays = {"d": np.array(d, float), "k": np.array(kmat), "r": np.eye(3).ravel(),
                  "p": np.array(kmat[:3] + [0.0] + kmat[3:6] + [0.0] + kmat[6:] + [0.0])}
        if self.kind == "ros1":
            arrays = {name.upper(): value for name, value in arrays.items()}
        msg = self._t("sensor_msgs/msg/CameraInfo")(
            header=self.header(stamp, "camera_optical"), height=k.height, width=k.width,
            distortion_model=model, binning_x=0, binning_y=0, roi=roi, **arrays)
        self.add(topic, "sensor_msgs/msg/CameraInfo", stamp, msg)

    def transform(self, stamp: int, parent: str, child: str, pose: np.ndarray,
                  static: bool = False) -> None:
        t = self._t
        q = Rotation.from_matrix(pose[:3, :3]).as_quat()
        stamped = t("geometry_msgs/msg/TransformStamped")(
            header=self.header(stamp, parent), child_frame_id=child,
            transform=t("geometry_msgs/msg/Transform")(
                translation=t("geometry_msgs/msg/Vector3")(*map(float, pose[:3, 3])),
                rotation=t("geometry_msgs/msg/Quaternion")(*map(float, q))))
        self.add("/tf_static" if static else "/tf", "tf2_msgs/msg/TFMessage", stamp,
                 t("tf2_msgs/msg/TFMessage")(transforms=[stamped]))

    def write(self) -> Path:
        if self.kind == "ros1":
            writer, serialize = Ros1Writer(self.path), self.ts.serialize_ros1
        else:
            plugin = StoragePlugin.MCAP if self.kind == "mcap" else StoragePlugin.SQLITE3
            writer = Ros2Writer(self.path, version=9, storage_plugin=plugin)
            serialize = self.ts.serialize_cdr
        with writer:
            conns = {}
            for topic, msgtype in [(m[0], m[1]) for m in self._messages] + self.empty_topics:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=self.ts)
            for topic, msgtype, stamp, msg in sorted(self._messages, key=lambda m: m[2]):
                writer.write(conns[topic], stamp, serialize(msg, msgtype))
        return self.path


def bag_path(tmp_path: Path, kind: str, name: str = "capture") -> Path:
    return tmp_path / (f"{name}.bag" if kind == "ros1" else name)


# ---------------------------------------------------------------------------------------------
# The temple, through a bag and back


@pytest.fixture(scope="module")
def temple_subset(tmp_path_factory) -> Path:
    """Twelve spread views of the temple, as a Middlebury folder."""
    if not TEMPLE.is_dir():
        pytest.skip("shared/data/real-capture/temple is not beside the repository")
    folder = tmp_path_factory.mktemp("temple")
    lines = (TEMPLE / "temple_par.txt").read_text().splitlines()[1:]
    picked = lines[::26][:12]
    (folder / "temple_par.txt").write_text(f"{len(picked)}\n" + "\n".join(picked) + "\n")
    for line in picked:
        shutil.copy(TEMPLE / line.split()[0], folder / line.split()[0])
    return folder


def temple_bag(temple: Path, path: Path, kind: str) -> Path:
    """The temple's views as a robot bag: each image stamped, the arm frame on /tf at the
    same stamps, a static arm -> camera link and the CameraInfo."""
    from PIL import Image

    raw = read_middlebury(temple)
    bag = BagWriter(path, kind)
    bag.transform(0, "arm", "camera_optical", ARM_TO_CAMERA, static=True)
    for i, (image, k, pose) in enumerate(zip(raw.images, raw.intrinsics, raw.camera_to_world,
                                             strict=True)):
        stamp = 10 * SEC + i * SEC // 2
        rgb = np.asarray(Image.open(image).convert("RGB"))
        # bgr8, as most ROS camera drivers publish it
        bag.image("/camera/color/image_raw", stamp, rgb[..., ::-1], "bgr8")
        bag.camera_info("/camera/color/camera_info", stamp, k)
        bag.transform(stamp, "world", "arm", pose @ invert_rigid(ARM_TO_CAMERA))
    return bag.write()


@pytest.mark.parametrize("kind", KINDS)
def test_temple_round_trip_poses_and_images(temple_subset, tmp_path, kind):
    from PIL import Image

    raw = read_middlebury(temple_subset)
    frames = read_bag(temple_bag(temple_subset, bag_path(tmp_path, kind), kind))
    assert frames.info["base_frame"] == "world"  # the root of the tf tree
    assert frames.info["camera_frame"] == "camera_optical"
    assert np.abs(frames.camera_to_base - raw.camera_to_world).max() < 1e-6
    for got, image, k_got, k_raw in zip(frames.rgb, raw.images, frames.intrinsics,
                                        raw.intrinsics, strict=True):
        assert np.array_equal(got, np.asarray(Image.open(image).convert("RGB")))
        assert k_got == k_raw


def test_temple_bag_imports_as_the_middlebury_capture(temple_subset, tmp_path):
    """`activehof import BAG --format rosbag` gives the capture `--format middlebury` gives:
    the same poses (1e-6) and the same images, and replay loads it."""
    from activehof.captures.replay import CapturedViews
    from activehof.cli import main

    bag = temple_bag(temple_subset, bag_path(tmp_path, "mcap"), "mcap")
    common = ["--up", "+y", "--hull-resolution", "32", "--json"]
    assert main(["import", str(temple_subset), "--format", "middlebury", "--out",
                 str(tmp_path / "mb"), *common]) == 0
    assert main(["import", str(bag), "--format", "rosbag", "--base-frame", "world",
                 "--image-topic", "/camera/color/image_raw", "--out", str(tmp_path / "bag"),
                 *common]) == 0
    with np.load(tmp_path / "mb" / "views.npz") as a, np.load(tmp_path / "bag" / "views.npz") as b:
        assert np.abs(a["camera_to_world"] - b["camera_to_world"]).max() < 1e-6
        assert np.array_equal(a["rgb"], b["rgb"]) and np.array_equal(a["mask"], b["mask"])
        assert np.allclose(a["intrinsics"], b["intrinsics"])
    views = CapturedViews.load(tmp_path / "bag")
    assert len(views.rgb) == 12
    import json

    summary = json.loads((tmp_path / "bag" / "capture.json").read_text())
    assert summary["format"] == "rosbag" and summary["source"] == str(bag)
    assert summary["rosbag"]["topics"]["camera_info"] == "/camera/color/camera_info"
    assert not list(tmp_path.glob(".bag-*"))  # the scratch folder is gone


# ---------------------------------------------------------------------------------------------
# Stamps, tf and sync


def moving_arm(t: float) -> np.ndarray:
    """A constant-rate turn about a fixed axis and a straight line: what slerp + lerp between
    any two samples reproduce exactly."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    return rigid(Rotation.from_rotvec(axis * 0.4 * t).as_matrix(),
                 np.array([0.5, 0.1, 0.3]) + t * np.array([0.02, -0.03, 0.01]))


def small_camera() -> Intrinsics:
    return Intrinsics(40, 30, 50.0, 52.0, 20.0, 15.0)


def synthetic_bag(tmp_path: Path, kind: str, *, info: bool = True, link: bool = True,
                  depth_offsets_ms: tuple[float, ...] = (), compressed: bool = False) -> Path:
    """Images at 5 Hz starting at 0.95 s, tf at 10 Hz from 1 s: the first image precedes
    every tf sample; depth, when offsets are given, at those offsets from each image."""
    k = small_camera()
    bag = BagWriter(bag_path(tmp_path, kind, "synthetic"), kind)
    if link:
        bag.transform(0, "arm", "camera_optical", ARM_TO_CAMERA, static=True)
    for j in range(11):  # tf samples at 1.0, 1.1, ..., 2.0 s
        bag.transform(SEC + j * SEC // 10, "base_link", "arm", moving_arm(1.0 + j / 10))
    rng = np.random.default_rng(0)
    for i in range(6):  # images at 0.95, 1.15, ..., 1.95 s
        stamp = 950_000_000 + i * 200_000_000
        rgb = rng.integers(0, 256, (k.height, k.width, 3), dtype=np.uint8)
        if compressed:
            bag.compressed("/cam/image", stamp, rgb)
        else:
            bag.image("/cam/image", stamp, rgb, "rgb8")
        if info:
            bag.camera_info("/cam/camera_info", stamp + 3_000_000, k)
        if i < len(depth_offsets_ms):
            depth_mm = np.full((k.height, k.width), 400 + i, np.uint16)
            bag.image("/cam/depth", stamp + int(depth_offsets_ms[i] * 1e6), depth_mm, "16UC1")
    if not info:
        bag.empty_topics.append(("/cam/camera_info", "sensor_msgs/msg/CameraInfo"))
    return bag.write()


@pytest.mark.parametrize("kind", KINDS)
def test_unsynchronised_stamps_are_interpolated_and_matched(tmp_path, kind):
    bag = synthetic_bag(tmp_path, kind, depth_offsets_ms=(0, 5, -12, 60, 19, 0),
                        compressed=kind == "mcap")
    frames = read_bag(bag, BagTopics(depth="/cam/depth", base_frame="base_link"))
    # image 0 (0.95 s) precedes tf; image 3's depth is 60 ms away (tolerance 20 ms)
    assert frames.info["skipped"] == {"tf does not reach the stamp": 1,
                                      "no depth within 0.02 s": 1}
    kept = [1, 2, 4, 5]
    assert frames.stamps_ns == [950_000_000 + i * 200_000_000 for i in kept]
    for stamp, pose in zip(frames.stamps_ns, frames.camera_to_base, strict=True):
        assert np.abs(pose - moving_arm(stamp / SEC) @ ARM_TO_CAMERA).max() < 1e-9
    assert frames.depth is not None
    assert [float(d[0, 0]) for d in frames.depth] == pytest.approx(
        [(400 + i) / 1000 for i in kept])
    assert frames.intrinsics[0] == small_camera()


def test_a_missing_transform_is_named(tmp_path):
    bag = synthetic_bag(tmp_path, "sqlite3", link=False)
    with pytest.raises(CaptureError, match="no transform involves the camera frame "
                                           "'camera_optical'.*arm, base_link"):
        read_bag(bag)
    # two trees: map -> odom and arm -> camera_optical, with no link between them
    bag = BagWriter(bag_path(tmp_path, "mcap", "two-trees"), "mcap")
    bag.transform(0, "arm", "camera_optical", ARM_TO_CAMERA, static=True)
    bag.transform(0, "map", "odom", np.eye(4), static=True)
    bag.image("/cam/image", SEC, np.zeros((30, 40, 3), np.uint8), "rgb8")
    bag.camera_info("/cam/camera_info", SEC, small_camera())
    with pytest.raises(CaptureError, match="'map' and 'camera_optical' are not connected"):
        read_bag(bag.write(), BagTopics(base_frame="map"))


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_a_camera_info_that_never_arrives_is_refused(tmp_path, kind):
    bag = synthetic_bag(tmp_path, kind, info=False)
    with pytest.raises(CaptureError, match="no CameraInfo arrived"):
        read_bag(bag)
    with pytest.raises(CaptureError, match="--camera-info-topic /other: no CameraInfo topic"):
        read_bag(bag, BagTopics(camera_info="/other"))


def test_unusable_bags_and_topics_are_named(tmp_path):
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"not a bag")
    with pytest.raises(CaptureError, match="not a readable ROS 1 or ROS 2 bag"):
        read_bag(broken)
    with pytest.raises(CaptureError, match="bag not found"):
        read_bag(tmp_path / "missing.bag")
    bag = synthetic_bag(tmp_path, "sqlite3")
    with pytest.raises(CaptureError, match="--image-topic /nope: no Image/CompressedImage"):
        read_bag(bag, BagTopics(image="/nope"))
    with pytest.raises(CaptureError, match="a ROS bag needs its topics"):
        from activehof.captures import import_capture

        import_capture(bag, "rosbag", tmp_path / "out")


# ---------------------------------------------------------------------------------------------
# Distortion


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.4, 0.4), st.floats(-0.3, 0.3))
def test_undistortion_puts_a_point_where_the_pinhole_sees_it(x, y):
    """A bright dot drawn where the distorted camera sees a point lands, after undistortion,
    within a pixel of the point's pinhole projection."""
    k = Intrinsics(120, 100, 100.0, 100.0, 60.0, 50.0)
    d = np.array([-0.25, 0.08, 0.001, -0.002, 0.0])
    xd, yd = distort(np.array(x), np.array(y), "plumb_bob", d)
    u, v = xd * k.fx + k.cx, yd * k.fy + k.cy
    image = np.zeros((k.height, k.width), np.uint8)
    vv, uu = np.mgrid[0:k.height, 0:k.width] + 0.5
    image[(uu - u) ** 2 + (vv - v) ** 2 <= 2.5 ** 2] = 255
    out = undistort(image, k, "plumb_bob", d).astype(float)
    assert out.sum() > 0
    cu, cv = (out * uu).sum() / out.sum(), (out * vv).sum() / out.sum()
    assert abs(cu - (x * k.fx + k.cx)) < 1.0 and abs(cv - (y * k.fy + k.cy)) < 1.0


def test_an_unknown_distortion_model_is_refused(tmp_path):
    k = small_camera()
    bag = BagWriter(bag_path(tmp_path, "sqlite3"), "sqlite3")
    bag.transform(0, "base", "camera_optical", np.eye(4), static=True)
    bag.image("/cam/image", SEC, np.zeros((k.height, k.width, 3), np.uint8), "rgb8")
    bag.camera_info("/cam/camera_info", SEC, k, model="fancy_lens", d=(0.1, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(CaptureError, match="distortion model 'fancy_lens'.*image_rect"):
        read_bag(bag.write())


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > .1),
       st.floats(-2.5, 2.5), st.integers(1, SEC), st.floats(0.0, 1.0))
def test_tf_interpolation_follows_a_steady_turn(axis, rate, period, where):
    """Between two samples of a link turning at a constant rate about a fixed axis while moving
    on a line, the looked-up pose is the motion's own (slerp + lerp are exact for it)."""
    axis = np.asarray(axis) / np.linalg.norm(axis)

    def motion(t: float) -> np.ndarray:  # under half a turn between the samples (< 2.5 rad)
        return rigid(Rotation.from_rotvec(axis * rate * t).as_matrix(), [0.1 * t, -0.2, 0.3 * t])

    tf = TransformBuffer()
    t0, t1 = 5 * SEC, 5 * SEC + period
    for stamp in (t0, t1):
        pose = motion(stamp / SEC)
        tf.add("base", "cam", stamp, pose[:3, 3], Rotation.from_matrix(pose[:3, :3]).as_quat(),
               static=False)
    stamp = t0 + int(where * period)
    assert np.abs(tf.lookup("base", "cam", stamp) - motion(stamp / SEC)).max() < 1e-9


def test_tf_buffer_chains_and_refuses_extrapolation():
    tf = TransformBuffer()
    tf.add("a", "b", 0, np.array([1.0, 0, 0]), np.array([0, 0, 0, 1.0]), static=True)
    tf.add("b", "c", 10, np.zeros(3), Rotation.from_rotvec([0, 0, 0.2]).as_quat(), False)
    tf.add("b", "c", 20, np.zeros(3), Rotation.from_rotvec([0, 0, 0.4]).as_quat(), False)
    pose = tf.lookup("a", "c", 15)
    assert np.allclose(pose[:3, :3], Rotation.from_rotvec([0, 0, 0.3]).as_matrix())
    assert np.allclose(pose[:3, 3], [1, 0, 0])
    assert np.allclose(tf.lookup("c", "a", 15), invert_rigid(pose))
    with pytest.raises(CaptureError, match="known from"):
        tf.lookup("a", "c", 25)
    with pytest.raises(CaptureError, match="two parents"):
        tf.add("x", "c", 0, np.zeros(3), np.array([0, 0, 0, 1.0]), static=True)


def test_import_with_depth_and_mask_topics(tmp_path):
    """Depth and mask topics: masks come from the bag, depth lands in views.npz rolled with
    its image (a disk in front of cameras on a ring, at a roll that import undoes)."""
    from activehof.geometry.camera import look_at

    k = Intrinsics(64, 48, 60.0, 60.0, 32.0, 24.0)
    bag = BagWriter(bag_path(tmp_path, "mcap"), "mcap")
    bag.transform(0, "arm", "camera_optical", np.eye(4), static=True)
    vv, uu = np.mgrid[0:k.height, 0:k.width] + 0.5
    disk = (uu - k.cx) ** 2 + (vv - k.cy) ** 2 <= 10 ** 2
    for i in range(6):
        az = 2 * np.pi * i / 6
        pose = look_at(np.array([0.5 * np.cos(az), 0.5 * np.sin(az), 0.35]), np.zeros(3))
        roll = rigid(Rotation.from_rotvec([0, 0, 0.6]).as_matrix(), np.zeros(3))
        stamp = SEC + i * SEC
        bag.transform(stamp, "base_link", "arm", pose @ roll)
        rgb = np.where(disk[..., None], 200, 10).astype(np.uint8) * np.ones(3, np.uint8)
        bag.image("/cam/image", stamp, rgb, "rgb8")
        bag.image("/cam/mask", stamp + 4_000_000, disk.astype(np.uint8) * 255, "mono8")
        bag.image("/cam/depth", stamp - 2_000_000, np.where(disk, 0.61, np.nan).astype(
            np.float32), "32FC1")
        bag.camera_info("/cam/camera_info", stamp, k)
    summary = import_rosbag(bag.write(), tmp_path / "cap",
                            BagTopics(depth="/cam/depth", mask="/cam/mask"),
                            hull_resolution=16, progress=False)
    assert summary["masks"] == "topic /cam/mask"
    assert summary["rosbag"]["base_frame"] == "base_link"
    assert all(abs(abs(r) - np.degrees(0.6)) < 1 for r in summary["roll_to_upright_deg"])
    with np.load(tmp_path / "cap" / "views.npz") as z:
        depth, mask = z["depth"], z["mask"]
    assert depth.shape == mask.shape == (6, k.height, k.width)
    # the disk is round and centred, so rolled it stays itself; depth keeps its values
    assert set(np.unique(depth).tolist()) == {0.0, float(np.float32(0.61))}
    assert ((depth > 0) == mask).mean() > 0.99
    from activehof.captures.replay import CapturedViews

    assert len(CapturedViews.load(tmp_path / "cap").rgb) == 6  # replay reads it unchanged
