"""A ROS 2 node that bridges a wrist camera to the activehof planner service.

It subscribes to the colour image, its CameraInfo, an object mask (and, for planners that read
depth, a registered depth image), looks the camera's optical frame up in the base frame with
tf2 at each image's stamp, sends the view to ``activehof serve`` and publishes the next view
to take as a ``geometry_msgs/PoseStamped`` on ``~/next_view`` (the optical frame's pose in the
base frame). Your motion stack moves the arm there; when the camera has arrived, publish
anything on ``~/capture`` (``std_msgs/Empty``) and the node sends the next frame it receives.
``~/done`` (``std_msgs/Bool``) says when the planner has stopped.

**This node cannot run in activehof's own environment** (no ROS 2 installs there); it was
checked with ``ruff`` only. It needs a sourced ROS 2 (Humble or newer: rclpy, tf2_ros,
sensor_msgs, geometry_msgs) and ``pip install 'activehof[serve]'``. Start the service first:

    activehof serve --model default                       # listens on 127.0.0.1:50051
    python examples/ros2_node.py --ros-args -p base_frame:=base_link \\
        -p image_topic:=/camera/color/image_raw -p mask_topic:=/object_mask \\
        -p center:="[0.5, 0.0, 0.05]" -p radius:=0.35

Parameters: ``server`` (host:port), ``token`` (for a server beyond loopback), ``planner``,
``image_topic``, ``camera_info_topic``, ``mask_topic``, ``depth_topic`` (empty: none),
``base_frame``, the view space (``center``, ``radius``, ``min_elevation_deg``,
``max_elevation_deg``, ``ground_z``, metres in the base frame, z up), ``alpha``, ``max_views``
and ``seed``. docs/serve.md describes the protocol.
"""

from __future__ import annotations

import numpy as np

try:  # ROS 2 is not installed where activehof is developed: the module stays importable
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.time import Time
    from sensor_msgs.msg import CameraInfo, Image
    from std_msgs.msg import Bool, Empty
    from tf2_ros import Buffer, TransformListener
except ImportError:  # pragma: no cover - depends on the machine
    rclpy = None
    Node = object

from scipy.spatial.transform import Rotation

from activehof.client import PlannerClient
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace

ENCODINGS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "8UC1": 1, "32FC1": 1, "16UC1": 1}


def image_array(msg) -> np.ndarray:
    """A sensor_msgs/Image as a numpy array (RGB for colour, metres for depth)."""
    channels = ENCODINGS.get(msg.encoding)
    if channels is None:
        raise ValueError(f"image encoding {msg.encoding} is not supported")
    dtype = {"32FC1": np.float32, "16UC1": np.uint16}.get(msg.encoding, np.uint8)
    row = msg.width * channels * np.dtype(dtype).itemsize
    data = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)[:, :row]
    pixels = data.copy().view(dtype).reshape(msg.height, msg.width, channels)
    if msg.encoding == "bgr8":
        pixels = pixels[..., ::-1]
    if msg.encoding == "16UC1":
        return pixels[..., 0].astype(np.float32) / 1000.0
    return pixels[..., 0] if channels == 1 else np.ascontiguousarray(pixels)


def transform_matrix(transform) -> np.ndarray:
    """A geometry_msgs/Transform as a 4x4 matrix."""
    t, q = transform.translation, transform.rotation
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    out[:3, 3] = [t.x, t.y, t.z]
    return out


def pose_stamped(pose: np.ndarray, frame: str, stamp) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id, msg.header.stamp = frame, stamp
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, pose[:3, 3])
    x, y, z, w = Rotation.from_matrix(pose[:3, :3]).as_quat()
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = float(x), float(y), float(z), float(w)
    return msg


class PlannerBridge(Node):
    """Camera topics in, next view out (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("activehof_planner")
        p = {name: self.declare_parameter(name, default).value for name, default in {
            "server": "127.0.0.1:50051", "token": "", "planner": "active-hof",
            "image_topic": "/camera/color/image_raw",
            "camera_info_topic": "/camera/color/camera_info", "mask_topic": "/object_mask",
            "depth_topic": "", "base_frame": "base_link", "center": [0.5, 0.0, 0.05],
            "radius": 0.35, "min_elevation_deg": 10.0, "max_elevation_deg": 85.0,
            "ground_z": 0.0, "alpha": 0.9, "max_views": 20, "seed": 0}.items()}
        self.params = p
        self.client = PlannerClient(p["server"], token=p["token"] or None)
        self.tf = Buffer()
        self.listener = TransformListener(self.tf, self)
        self.intrinsics: Intrinsics | None = None
        self.mask: np.ndarray | None = None
        self.depth: np.ndarray | None = None
        self.session = None
        self.wanted = False
        self.next_pub = self.create_publisher(PoseStamped, "~/next_view", 1)
        self.done_pub = self.create_publisher(Bool, "~/done", 1)
        self.create_subscription(CameraInfo, p["camera_info_topic"], self.on_info, 1)
        self.create_subscription(Image, p["mask_topic"], self.on_mask, 1)
        if p["depth_topic"]:
            self.create_subscription(Image, p["depth_topic"], self.on_depth, 1)
        self.create_subscription(Image, p["image_topic"], self.on_image, 1)
        self.create_subscription(Empty, "~/capture", self.on_capture, 1)

    def on_info(self, msg: CameraInfo) -> None:
        if self.intrinsics is not None:
            return
        k = msg.k  # ROS pixel centres are on integers; activehof's at + 0.5
        self.intrinsics = Intrinsics(msg.width, msg.height, k[0], k[4], k[2] + 0.5, k[5] + 0.5)
        p = self.params
        space = ViewSpace(tuple(p["center"]), p["radius"], p["min_elevation_deg"],
                          p["max_elevation_deg"], p["ground_z"])
        self.session = self.client.start_session(p["planner"], space, self.intrinsics,
                                                 alpha=p["alpha"], max_views=p["max_views"],
                                                 seed=p["seed"])
        self.publish_next(self.session.first_view, msg.header.stamp)

    def on_mask(self, msg: Image) -> None:
        self.mask = image_array(msg) > 0

    def on_depth(self, msg: Image) -> None:
        self.depth = image_array(msg)

    def on_capture(self, _msg: Empty) -> None:
        self.wanted = True

    def on_image(self, msg: Image) -> None:
        if not self.wanted or self.session is None or self.mask is None:
            return
        try:
            tf = self.tf.lookup_transform(self.params["base_frame"], msg.header.frame_id,
                                          Time.from_msg(msg.header.stamp))
        except Exception as exc:  # tf2's lookup errors: wait for the next frame
            self.get_logger().warn(f"no camera pose yet: {exc}")
            return
        self.wanted = False
        step = self.session.observe(image_array(msg), self.mask,
                                    transform_matrix(tf.transform), self.depth)
        self.get_logger().info(f"view {step.views_taken}: coverage estimate "
                               f"{step.coverage_estimate}, bound {step.coverage_bound}")
        if step.done:
            self.done_pub.publish(Bool(data=True))
            self.get_logger().info(f"done ({step.stopped_by}) after {step.views_taken} views")
        else:
            self.publish_next(step.next_view, msg.header.stamp)

    def publish_next(self, pose: np.ndarray, stamp) -> None:
        self.next_pub.publish(pose_stamped(pose, self.params["base_frame"], stamp))


def main() -> None:
    if rclpy is None:
        raise SystemExit("this example needs ROS 2 (rclpy, tf2_ros): source your ROS 2 "
                         "installation first")
    rclpy.init()
    node = PlannerBridge()
    try:
        rclpy.spin(node)
    finally:
        if node.session is not None:
            node.session.end()
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
