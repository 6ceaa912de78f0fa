"""Moving an imported capture into the project's conventions (docs/conventions.md).

World z up, metres, the object centred at x = y = 0 and resting on z = 0; OpenCV camera axes;
``camera_to_world`` poses. The object centre is where the optical axes meet (least squares);
the up axis is given (``+y``, ``-z``, ...) or estimated from a hemisphere of cameras (their mean
direction from the centre); the resting plane comes from the visual hull's lowest point when
masks are at hand (:mod:`activehof.captures.hull`). Every view is rolled about its optical
axis until it is upright — image x horizontal, image rows pointing down the world, as for the
look-at cameras the network was trained on: a gantry's views can be rolled by any angle, and
half of them upside down — the image resampled and the pose rolled to match.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from activehof.captures.formats import CaptureError, rigid
from activehof.geometry.camera import Intrinsics

AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
        "+z": (0, 0, 1), "-z": (0, 0, -1)}


def optical_axes_centre(camera_to_world: np.ndarray) -> tuple[np.ndarray, float]:
    """The point nearest to every optical axis (least squares) and the axes' RMS distance
    from it; raises :class:`CaptureError` when the cameras do not look at a common point."""
    centres, axes = camera_to_world[:, :3, 3], camera_to_world[:, :3, 2]
    projector = np.eye(3)[None] - axes[:, :, None] * axes[:, None, :]  # (V, 3, 3)
    a, b = projector.sum(0), np.einsum("vij,vj->i", projector, centres)
    if np.linalg.cond(a) > 1e8:
        raise CaptureError("the cameras' optical axes are (nearly) parallel: they do not look "
                           "at a common point, so no object centre can be found")
    point = np.linalg.solve(a, b)
    offsets = np.einsum("vij,vj->vi", projector, point[None] - centres)
    rms = float(np.sqrt((offsets ** 2).sum(1).mean()))
    distance = float(np.median(np.linalg.norm(centres - point, axis=1)))
    if rms > 0.2 * distance:
        raise CaptureError(f"the cameras do not look at a common point: their optical axes pass "
                           f"{rms:.3g} units (RMS) from the nearest point, at {distance:.3g} "
                           "units from the cameras; is this an object-centred capture?")
    return point, rms


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-12:  # opposite: half a turn about any axis perpendicular to a
        perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        perp /= np.linalg.norm(perp)
        return 2 * np.outer(perp, perp) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def estimate_up(camera_to_world: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Up from a hemisphere of cameras: their mean direction from the object centre."""
    directions = camera_to_world[:, :3, 3] - centre
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    mean = directions.mean(0)
    if np.linalg.norm(mean) < 0.2:
        raise CaptureError("the cameras surround the object on all sides, so the up axis "
                           "cannot be told from them; give it with --up (e.g. --up +y)")
    return mean / np.linalg.norm(mean)


@dataclass
class Alignment:
    """world_project = transform @ world_file (in the file's units scaled to metres)."""

    transform: np.ndarray
    """(4, 4) rigid map from the file's world (already in metres) to the project's world."""
    up_file: np.ndarray
    """(3,) the up direction in the file's frame."""
    centre_rms_m: float
    """RMS distance of the optical axes from the object centre, metres."""


def align(camera_to_world_m: np.ndarray, up: str | None = None) -> Alignment:
    """The rigid transform that puts the object centre at the origin with ``up`` along +z
    (``up``: a key of :data:`AXES`, or None to estimate it from the cameras)."""
    centre, rms = optical_axes_centre(camera_to_world_m)
    if up is None:
        up_vec = estimate_up(camera_to_world_m, centre)
    elif up in AXES:
        up_vec = np.asarray(AXES[up], dtype=np.float64)
    else:
        raise CaptureError(f"unknown up axis {up!r}; use one of {', '.join(AXES)}")
    rot = rotation_between(up_vec, np.array([0.0, 0.0, 1.0]))
    return Alignment(rigid(rot, -rot @ centre), up_vec, rms)


def roll_to_upright(pose: np.ndarray) -> float:
    """The roll (radians, about the optical axis) that makes a view upright: image x
    horizontal and image rows pointing down the world, as for every look-at camera (0 for a
    camera looking straight up or down)."""
    x_c, y_c, z_c = pose[:3, 0], pose[:3, 1], pose[:3, 2]
    x_new = np.cross(z_c, [0.0, 0.0, 1.0])
    if np.linalg.norm(x_new) < 1e-6:
        return 0.0
    x_new /= np.linalg.norm(x_new)
    return float(np.arctan2(x_new @ y_c, x_new @ x_c))


def _roll_about_axis(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def roll_resample(image: np.ndarray, intrinsics: Intrinsics, angle: float,
                  resampling: int) -> np.ndarray:
    """``image`` (any PIL-readable array: uint8 RGB, mask, float32 depth) as a camera rolled
    by ``angle`` about its optical axis sees it, through the homography K Rz(angle) K^-1;
    corners that come from outside the old image are 0."""
    from PIL import Image

    k = intrinsics.matrix
    # PIL samples the input at A @ (x + 0.5, y + 0.5) - 0.5 of each output pixel (x, y):
    # pixel centres lie at +0.5 in this project's pixel coordinates.
    a = k @ _roll_about_axis(angle) @ np.linalg.inv(k)
    shift = np.array([[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1]])
    a = np.linalg.inv(shift) @ a @ shift
    size = (intrinsics.width, intrinsics.height)
    return np.asarray(Image.fromarray(image).transform(size, Image.Transform.AFFINE,
                                                       tuple(a[:2].ravel()), resampling))


def roll_view(image: np.ndarray, mask: np.ndarray, pose: np.ndarray, intrinsics: Intrinsics,
              angle: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll a view by ``angle`` about its optical axis: (image, mask, pose).

    The camera turns about its optical centre, so the intrinsics stay and the image is
    resampled (:func:`roll_resample`: bilinear for the image, nearest for the mask); corners
    that come from outside the old image are black (background).
    """
    from PIL import Image

    rolled = roll_resample(image, intrinsics, angle, Image.Resampling.BILINEAR)
    rolled_mask = roll_resample(mask.astype(np.uint8) * 255, intrinsics, angle,
                                Image.Resampling.NEAREST) > 127
    new_pose = pose.copy()
    new_pose[:3, :3] = pose[:3, :3] @ _roll_about_axis(angle)
    return rolled, rolled_mask, new_pose
