"""Object segmentation from depth alone: fit the table plane by RANSAC, remove it, keep the largest
connected cluster of what stands above it (the paper's Experiment 5: "the object is segmented by
subtracting the table plane from the depth image").

Works in the camera frame, so it needs no calibration beyond the intrinsics; a camera pose, when
given, only adds the prior that the table's normal points roughly along world +z.

Shapes: H/W image rows/columns; M back-projected points (M, 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.measure import ransac

from activehof.geometry.camera import Intrinsics


@dataclass(frozen=True)
class SegmentationConfig:
    """Settings of the table-plane segmentation."""

    plane_threshold: float = 0.004
    """Points within this distance of the plane (metres) belong to the table: above the D435's
    noise (sigma ~0.4 mm at 0.5 m, 1 mm depth unit); the object's lowest 4 mm go with it."""
    max_tilt_deg: float = 25.0
    """With a camera pose: the table's normal must be within this angle of world +z."""
    ransac_trials: int = 200
    """RANSAC hypotheses."""
    fit_points: int = 4000
    """Points sampled for RANSAC (all points are classified against the final plane)."""
    max_depth: float = 2.0
    """Readings farther than this (metres) are ignored (the far background of a real room)."""
    min_pixels: int = 20
    """Smallest object cluster (pixels); fewer means nothing stands on the table in view."""
    seed: int = 0
    """Seed of RANSAC's sampling (results are reproducible)."""

    def __post_init__(self) -> None:
        if self.plane_threshold <= 0 or self.max_depth <= 0:
            raise ValueError("plane_threshold and max_depth must be positive metres")
        if not 0 < self.max_tilt_deg <= 90:
            raise ValueError(f"max_tilt_deg must be in (0, 90], got {self.max_tilt_deg}")


class PlaneModel:
    """A plane n . x + d = 0 (unit n) for :func:`skimage.measure.ransac`."""

    def __init__(self, normal: np.ndarray | None = None, offset: float = 0.0):
        self.normal = None if normal is None else np.asarray(normal, float)
        self.offset = float(offset)

    def __bool__(self) -> bool:
        return self.normal is not None

    @classmethod
    def from_estimate(cls, points: np.ndarray) -> PlaneModel:
        """Least-squares plane through points (M >= 3, 3); falsy when they are collinear."""
        model = cls()
        model.estimate(points)
        return model

    def estimate(self, points: np.ndarray) -> bool:
        """Fit in place (the API of scikit-image < 0.26); True on success."""
        centroid = points.mean(axis=0)
        _, s, vt = np.linalg.svd(points - centroid, full_matrices=False)
        if len(s) < 2 or s[1] < 1e-9 * max(1.0, s[0]):
            self.normal = None
            return False
        self.normal = vt[-1]
        self.offset = -float(self.normal @ centroid)
        return True

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distances (M,) of points to the plane."""
        return np.abs(self.signed_distance(points))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (M,) along the normal."""
        return points @ self.normal + self.offset


@dataclass
class Segmentation:
    """Result of :func:`segment_table_object`."""

    mask: np.ndarray
    """(H, W) bool: the object."""
    plane_normal: np.ndarray
    """(3,) unit table normal in the camera frame, pointing towards the camera."""
    plane_offset: float
    """d of the table plane n . x + d = 0 (camera frame, metres): the camera's height above it."""
    table: np.ndarray
    """(H, W) bool: pixels on the table plane."""


def camera_points(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Camera-frame points (H, W, 3) of a z-depth image (H, W); zero where depth is 0."""
    h, w = depth.shape
    u = (np.arange(w) + 0.5 - intrinsics.cx) / intrinsics.fx
    v = (np.arange(h) + 0.5 - intrinsics.cy) / intrinsics.fy
    uu, vv = np.meshgrid(u, v)
    d = depth.astype(np.float64)
    return np.stack([uu * d, vv * d, d], axis=-1)


def fit_table_plane(points: np.ndarray, config: SegmentationConfig | None = None,
                    up: np.ndarray | None = None) -> PlaneModel:
    """RANSAC plane through camera-frame points (M, 3), normal turned towards the camera.

    up: (3,) world +z in the camera frame; with it, planes tilted more than
    ``config.max_tilt_deg`` from it are rejected (a box's side is a plane, but not horizontal).
    """
    cfg = config or SegmentationConfig()
    if len(points) < 3:
        raise ValueError("fit_table_plane needs at least 3 depth readings; the depth image is "
                         "(nearly) empty: check the sensor or the max_depth setting")
    rng = np.random.default_rng(cfg.seed)
    sample = points if len(points) <= cfg.fit_points else points[
        rng.choice(len(points), cfg.fit_points, replace=False)]
    cos_tilt = math.cos(math.radians(cfg.max_tilt_deg))
    check = None
    if up is not None:
        up = np.asarray(up, float) / np.linalg.norm(up)

        def check(model: PlaneModel, *_: np.ndarray) -> bool:
            return abs(float(model.normal @ up)) >= cos_tilt

    model, inliers = ransac(sample, PlaneModel, min_samples=3,
                            residual_threshold=cfg.plane_threshold, is_model_valid=check,
                            max_trials=cfg.ransac_trials, rng=rng)
    if model is None or not model or inliers is None or inliers.sum() < 3:
        raise ValueError("no table plane found in the depth image: the table must fill a good "
                         "part of the view (move the camera back, or lower plane_threshold)")
    if model.offset < 0:  # the camera (the origin) must be on the positive side
        model.normal, model.offset = -model.normal, -model.offset
    return model


def segment_table_object(depth: np.ndarray, intrinsics: Intrinsics,
                         camera_to_world: np.ndarray | None = None,
                         config: SegmentationConfig | None = None) -> Segmentation:
    """Segment the object standing on the table from a z-depth image (H, W), 0 = no reading.

    Table = RANSAC plane inliers; candidates = readings more than ``plane_threshold`` above it;
    the object = the largest 8-connected candidate cluster, grown into neighbouring pixels
    without a reading (stereo loses silhouettes) and into its holes without a reading. An empty mask
    means no cluster of ``min_pixels`` was found.
    """
    cfg = config or SegmentationConfig()
    depth = np.asarray(depth)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth is {depth.shape} but the intrinsics are for "
                         f"{intrinsics.height}x{intrinsics.width}")
    pts = camera_points(depth, intrinsics)
    valid = (depth > 0) & (depth <= cfg.max_depth)
    up = None
    if camera_to_world is not None:
        up = np.asarray(camera_to_world, float)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    plane = fit_table_plane(pts[valid], cfg, up)
    if plane.normal is None:  # fit_table_plane raises rather than return an unfitted plane
        raise RuntimeError("fit_table_plane returned a plane without a normal")
    height = np.where(valid, plane.signed_distance(pts.reshape(-1, 3)).reshape(depth.shape), 0)
    table = valid & (np.abs(height) <= cfg.plane_threshold)
    above = valid & (height > cfg.plane_threshold)
    labels, n = ndimage.label(above, structure=np.ones((3, 3), bool))
    mask = np.zeros(depth.shape, bool)
    if n > 0:
        sizes = np.bincount(labels.ravel())[1:]
        best = int(np.argmax(sizes)) + 1
        if sizes[best - 1] >= cfg.min_pixels:
            mask = labels == best
            no_reading = depth <= 0
            # Grow only into pixels without a reading: a hole showing the table (a mug's
            # handle) stays a hole.
            mask |= ndimage.binary_dilation(mask, np.ones((3, 3), bool)) & no_reading
            mask |= ndimage.binary_fill_holes(mask) & no_reading
    return Segmentation(mask, plane.normal, plane.offset, table)


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two (H, W) bool masks; 1.0 when both are empty."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"mask_iou needs masks of one shape, got {a.shape} and {b.shape}")
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)
