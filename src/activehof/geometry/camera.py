"""Pinhole cameras and poses.

Conventions, used everywhere in activehof (docs/conventions.md):

* world frame: z up, metres; the object rests on the plane z = 0.
* camera frame: OpenCV optical frame, +x right, +y down, +z forward (the optical axis).
* a pose is a 4x4 ``camera_to_world`` transform T with ``p_world = T @ p_camera``;
  its last column is the camera centre in the world frame.
* pixel (u, v): u along image columns (x), v along rows (y); pixel centres at integer + 0.5.

Shapes use N for points, V for viewpoints, H/W for image rows/columns.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

# Intel RealSense D435 colour stream at 640x480 (typical factory calibration).
D435_WIDTH, D435_HEIGHT, D435_FOCAL = 640, 480, 615.0


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels."""

    width: int
    """Image width in pixels."""
    height: int
    """Image height in pixels."""
    fx: float
    """Focal length along x, in pixels."""
    fy: float
    """Focal length along y, in pixels."""
    cx: float
    """Principal point x, in pixels (image centre = width / 2)."""
    cy: float
    """Principal point y, in pixels."""

    def __post_init__(self) -> None:
        # A NaN or zero focal length would give NaN rays (an empty mask) or a singular K later.
        if not (self.width >= 1 and self.height >= 1):
            raise ValueError(f"Intrinsics: the image must be at least 1x1 pixels, got "
                             f"{self.width}x{self.height}")
        for name in ("fx", "fy"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"Intrinsics: {name} must be a finite positive focal length in "
                                 f"pixels, got {value}")
        for name in ("cx", "cy"):
            if not np.isfinite(float(getattr(self, name))):
                raise ValueError(f"Intrinsics: {name} must be a finite principal point in "
                                 f"pixels, got {getattr(self, name)}")

    @classmethod
    def realsense_d435(cls) -> Intrinsics:
        """The D435 colour camera at 640x480 (fx = fy = 615, centred principal point)."""
        return cls(D435_WIDTH, D435_HEIGHT, D435_FOCAL, D435_FOCAL, D435_WIDTH / 2, D435_HEIGHT / 2)

    @classmethod
    def square(cls, size: int) -> Intrinsics:
        """A square image of ``size`` pixels: the centre 480x480 crop of the D435, resized.

        This is how the training images are made: the same field of view as the real sensor's
        vertical field (about 42.6 degrees), square like the paper's network input.
        """
        d = cls.realsense_d435()
        crop = Intrinsics(d.height, d.height, d.fx, d.fy, d.height / 2, d.height / 2)
        return crop.resized(size, size)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Intrinsics:
        return cls(int(data["width"]), int(data["height"]), float(data["fx"]), float(data["fy"]),
                   float(data["cx"]), float(data["cy"]))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def resized(self, width: int, height: int) -> Intrinsics:
        """The same camera with its image resampled to ``width`` x ``height`` pixels."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 calibration matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def half_fov(self) -> tuple[float, float]:
        """Half field of view (x, y) in radians."""
        return (float(np.arctan(self.width / (2 * self.fx))),
                float(np.arctan(self.height / (2 * self.fy))))

    def ray_directions(self, supersample: int = 1) -> NDArray[np.float64]:
        """Unit ray directions in the camera frame, shape (H*s, W*s, 3), for every (sub)pixel."""
        s = supersample
        u = (np.arange(self.width * s) + 0.5) / s
        v = (np.arange(self.height * s) + 0.5) / s
        uu, vv = np.meshgrid(u, v)
        d = np.stack([(uu - self.cx) / self.fx, (vv - self.cy) / self.fy, np.ones_like(uu)], -1)
        unit: NDArray[np.float64] = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return unit


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """Camera-to-world pose(s) at ``eye`` whose optical axis (+z) points at ``target``.

    eye, target: (3,) or (V, 3). up: world up (default +z); image rows (+y) point away from it.
    When the view direction is parallel to ``up`` (a camera straight above), world +x is used
    as the image's down direction's complement so that the pose stays well defined.
    Returns (4, 4) or (V, 4, 4).
    """
    eye = np.asarray(eye, dtype=float)
    single = eye.ndim == 1
    eye = np.atleast_2d(eye)
    target = np.broadcast_to(np.asarray(target, dtype=float), eye.shape)
    up_vec = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=float)
    z = target - eye
    norm = np.linalg.norm(z, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("look_at: eye and target coincide; the viewing direction is undefined")
    z = z / norm
    x = np.cross(z, up_vec)
    degenerate = np.linalg.norm(x, axis=1) < 1e-8
    if np.any(degenerate):
        x[degenerate] = np.cross(z[degenerate], np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    poses = np.tile(np.eye(4), (len(eye), 1, 1))
    poses[:, :3, 0], poses[:, :3, 1], poses[:, :3, 2], poses[:, :3, 3] = x, y, z, eye
    return poses[0] if single else poses


def invert_rigid(transform: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) (..., 4, 4): ``[R^T, -R^T t; 0 0 0 1]``.

    The one rigid inverse of the project (captures, robot and planning call it): exact in R^T,
    unlike a general ``np.linalg.inv``, and batched. The last row is taken to be 0 0 0 1.
    """
    r = transform[..., :3, :3]
    t = transform[..., :3, 3:]
    out = np.zeros_like(transform)
    rt = np.swapaxes(r, -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3:] = -rt @ t
    out[..., 3, 3] = 1.0
    return out


def world_to_camera(camera_to_world: np.ndarray) -> np.ndarray:
    """Invert rigid pose(s): (..., 4, 4) camera_to_world -> world_to_camera."""
    return invert_rigid(camera_to_world)


def camera_centers(camera_to_world: np.ndarray) -> np.ndarray:
    """Camera centres in the world frame: (V, 4, 4) -> (V, 3)."""
    return np.asarray(camera_to_world)[..., :3, 3]


def rotate_vectors(vectors: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``vectors @ rotation.T`` for (N, 3) vectors and a (3, 3) matrix.

    Written as three broadcast multiply-adds: a BLAS matmul with an inner size of 3 was measured
    10x slower here (49 ms vs 5 ms for 65k vectors) than this.
    """
    v = np.asarray(vectors, dtype=float)
    out: np.ndarray = (v[:, :1] * rotation[:, 0] + v[:, 1:2] * rotation[:, 1]
                       + v[:, 2:3] * rotation[:, 2])
    return out


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points."""
    out: np.ndarray = rotate_vectors(points, transform[:3, :3]) + transform[:3, 3]
    return out


def _pinhole(x: np.ndarray, y: np.ndarray, z: np.ndarray, intrinsics: Intrinsics
             ) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame coordinates (any shape) -> (uv (..., 2) pixels, z-depth): the one pinhole
    model every projection of the project goes through."""
    safe = np.where(np.abs(z) < 1e-12, 1e-12, z)
    uv = np.stack([intrinsics.fx * x / safe + intrinsics.cx,
                   intrinsics.fy * y / safe + intrinsics.cy], axis=-1)
    return uv, z


def project(points_world: np.ndarray, camera_to_world: np.ndarray,
            intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, 3) world points into one camera (4, 4); :class:`Cameras` for many.

    Returns (uv (N, 2) in pixels, depth (N,) = camera-frame z in metres). Points behind the
    camera get depth <= 0; their uv is not meaningful.
    """
    p_cam = transform_points(world_to_camera(camera_to_world), np.asarray(points_world, float))
    return _pinhole(p_cam[:, 0], p_cam[:, 1], p_cam[:, 2], intrinsics)


def in_image(uv: np.ndarray, depth: np.ndarray, intrinsics: Intrinsics) -> NDArray[np.bool_]:
    """Boolean (...,): in front of the camera and inside the image bounds; uv (..., 2)."""
    inside: NDArray[np.bool_] = ((depth > 0) & (uv[..., 0] >= 0)
                                 & (uv[..., 0] < intrinsics.width)
                                 & (uv[..., 1] >= 0) & (uv[..., 1] < intrinsics.height))
    return inside


def as_poses(camera_to_world: np.ndarray) -> NDArray[np.float64]:
    """(4, 4) or (V, 4, 4) poses as a float64 (V, 4, 4) array (ValueError otherwise)."""
    poses = np.asarray(camera_to_world, dtype=np.float64)
    if poses.shape == (4, 4):
        poses = poses[None]
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"camera_to_world must be (4, 4) or (V, 4, 4) poses, got {poses.shape}")
    return poses


@dataclass(frozen=True)
class Cameras:
    """V cameras sharing one intrinsics: the batched projection (visibility, carving, hulls)."""

    intrinsics: Intrinsics
    camera_to_world: np.ndarray
    """(V, 4, 4) poses; a single (4, 4) pose is taken as V = 1."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "camera_to_world", as_poses(self.camera_to_world))

    def __len__(self) -> int:
        return len(self.camera_to_world)

    @property
    def centers(self) -> np.ndarray:
        """(V, 3) camera centres, world frame."""
        return camera_centers(self.camera_to_world)

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points into every camera: (uv (V, N, 2) pixels, depth (V, N))."""
        w2c = world_to_camera(self.camera_to_world)
        p_cam = np.matmul(w2c[:, :3, :3], np.asarray(points_world, float).T) + w2c[:, :3, 3:]
        return _pinhole(p_cam[:, 0], p_cam[:, 1], p_cam[:, 2], self.intrinsics)

    def sees(self, points_world: np.ndarray) -> NDArray[np.bool_]:
        """(V, N) bool: each point is in front of each camera and projects inside its image."""
        uv, z = self.project(points_world)
        return in_image(uv, z, self.intrinsics)


def unproject(uv: np.ndarray, depth: np.ndarray, camera_to_world: np.ndarray,
              intrinsics: Intrinsics) -> np.ndarray:
    """Inverse of :func:`project`: (N, 2) pixels and (N,) z-depths -> (N, 3) world points."""
    x = (uv[:, 0] - intrinsics.cx) / intrinsics.fx * depth
    y = (uv[:, 1] - intrinsics.cy) / intrinsics.fy * depth
    return transform_points(camera_to_world, np.stack([x, y, depth], axis=1))


def backproject_depth(depth: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
                      mask: np.ndarray | None = None) -> np.ndarray:
    """World points (M, 3) of every pixel with a finite depth > 0 (and inside ``mask`` if given).

    depth: (H, W) z-depth in metres, 0 where nothing was hit; NaN or inf readings are skipped.
    """
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    uv = np.stack([u + 0.5, v + 0.5], axis=1).astype(float)
    return unproject(uv, depth[v, u].astype(float), camera_to_world, intrinsics)


def depth_in_metres(pixels: np.ndarray) -> NDArray[np.float32]:
    """A one-channel depth image as float32 metres: integers are millimetres (16UC1), floats
    metres (32FC1); NaN, inf and values <= 0 (no reading) become 0, the project's "no depth"."""
    depth = (pixels.astype(np.float32) / 1000.0 if np.issubdtype(pixels.dtype, np.integer)
             else pixels.astype(np.float32))
    return np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)
