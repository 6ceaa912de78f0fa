"""The sensor interface: anything that can take a picture from a pose.

A simulated camera (:class:`activehof.capture.SimulatedCamera`) is one Sensor; a real robot with
a wrist camera is another (docs/robot.md). Planners only ever see :class:`Observation` objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from activehof.geometry.camera import Intrinsics


@dataclass
class Observation:
    """One RGB-D image of the object and where it was taken.

    rgb: (H, W, 3) uint8. mask: (H, W) bool, True on the object. depth: (H, W) float32 z-depth
    in metres, 0 where nothing was hit (or the sensor gave no reading). camera_to_world: (4, 4).
    """

    rgb: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    intrinsics: Intrinsics
    camera_to_world: np.ndarray

    def __post_init__(self) -> None:
        for name in ("rgb", "mask", "depth", "camera_to_world"):
            if not isinstance(getattr(self, name), np.ndarray):
                raise ValueError(f"Observation.{name} must be a numpy array, got "
                                 f"{type(getattr(self, name)).__name__}")
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3 or self.rgb.dtype != np.uint8:
            raise ValueError(f"Observation.rgb must be (H, W, 3) uint8, got {self.rgb.shape} "
                             f"{self.rgb.dtype}")
        h, w = self.rgb.shape[:2]
        if h == 0 or w == 0:
            raise ValueError(f"Observation.rgb is empty ({w}x{h} pixels)")
        if self.mask.shape != (h, w) or self.depth.shape != (h, w):
            raise ValueError("Observation mask and depth must match the image size "
                             f"{(h, w)}, got {self.mask.shape} and {self.depth.shape}")
        if self.mask.dtype != np.bool_:
            raise ValueError(f"Observation.mask must be bool (True on the object), got "
                             f"{self.mask.dtype}; convert it, e.g. mask > 0")
        if not np.issubdtype(self.depth.dtype, np.floating):
            raise ValueError(f"Observation.depth must be float metres, got {self.depth.dtype}; "
                             "convert millimetre images with depth / 1000.0")
        if (self.intrinsics.height, self.intrinsics.width) != (h, w):
            raise ValueError(f"intrinsics are for {self.intrinsics.width}x"
                             f"{self.intrinsics.height} but the image is {w}x{h}")
        pose = self.camera_to_world
        if (pose.shape != (4, 4) or not np.issubdtype(pose.dtype, np.number)
                or not np.all(np.isfinite(pose))):
            raise ValueError("Observation.camera_to_world must be a finite 4x4 matrix")
        rot = pose[:3, :3].astype(np.float64)
        if (not np.allclose(pose[3], [0, 0, 0, 1]) or not np.allclose(rot.T @ rot, np.eye(3),
                                                                        atol=1e-4)
                or np.linalg.det(rot) < 0):
            raise ValueError("Observation.camera_to_world must be a rigid transform (a rotation "
                             "and a translation, last row 0 0 0 1); see docs/conventions.md")

    @property
    def masked_rgb(self) -> np.ndarray:
        """RGB with the background set to black: the network's input, (H, W, 3) uint8."""
        return np.where(self.mask[..., None], self.rgb, 0).astype(np.uint8)

    @property
    def mask_fraction(self) -> float:
        return float(self.mask.mean())


class EmptyMaskError(ValueError):
    """An observation whose object mask is empty: the object is not in view."""


def require_object_in_view(obs: Observation) -> None:
    """Raise :class:`EmptyMaskError` with advice if the object is not in the image."""
    if not obs.mask.any():
        raise EmptyMaskError("the object mask is empty: the object is outside the camera's view "
                             "(check the pose, the view-space centre and radius, or the "
                             "segmentation)")


@runtime_checkable
class Sensor(Protocol):
    """Anything that returns an :class:`Observation` for a camera_to_world pose (4, 4)."""

    intrinsics: Intrinsics

    def capture(self, camera_to_world: np.ndarray) -> Observation: ...


@runtime_checkable
class Reseedable(Protocol):
    """A sensor whose noise restarts from a seed (so that an episode depends on its seed only)."""

    def reseed(self, seed: int) -> None: ...
