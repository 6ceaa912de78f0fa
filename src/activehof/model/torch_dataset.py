"""k-view training samples from an activehof dataset, held in memory as network-size images.

Every object's views are cropped to the network's field of view and resized once at load time
(:func:`to_network_images`, the same function the :class:`~activehof.model.predictor.Predictor`
applies to observations). :class:`KViewSampler` then draws batches of (k random views, their
poses, surface points) with optional augmentation, as a pure function of a numpy Generator so
that a training step is reproducible from its seed alone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from activehof.data.store import Dataset
from activehof.geometry.camera import Intrinsics
from activehof.model.config import ModelConfig, TrainConfig
from activehof.model.network import sample_unit_ball
from activehof.model.photo_augment import real_photo_augment

MAX_POINTS_KEPT = 8192  # ground-truth points kept per object in memory
TRIM_EVERY = 64  # objects loaded between returns of freed heap memory to the system


def release_freed_memory() -> None:
    """Hand freed heap pages back to the operating system (glibc's ``malloc_trim``).

    Loading an object allocates ~4 MB of temporaries (the full-size views) between the small
    arrays that are kept; glibc keeps the freed pages mapped, so a 5000-object dataset held
    21 GB instead of 2 GB (``benchmarks/load_memory.py``). A no-op where there is no glibc.
    """
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.cache
def _malloc_trim():
    """glibc's ``malloc_trim``, looked up once (``find_library`` runs ldconfig), or None."""
    try:
        return ctypes.CDLL(ctypes.util.find_library("c")).malloc_trim
    except (OSError, AttributeError, TypeError):  # not glibc (macOS, Windows, musl)
        return None


def field_of_view_deg(intrinsics: Intrinsics) -> tuple[float, float]:
    """Full (horizontal, vertical) field of view of a camera, degrees."""
    return (math.degrees(2 * math.atan(intrinsics.width / (2 * intrinsics.fx))),
            math.degrees(2 * math.atan(intrinsics.height / (2 * intrinsics.fy))))


def crop_box(intrinsics: Intrinsics, fov_x_deg: float, fov_y_deg: float
             ) -> tuple[int, int, int, int]:
    """(left, top, width, height) in pixels of the part of an image that the network sees.

    The box is centred on the principal point and spans the network's field of view; it may
    extend past the image (that part is padded with black, like the masked background).
    """
    hw = intrinsics.fx * math.tan(math.radians(fov_x_deg) / 2)
    hh = intrinsics.fy * math.tan(math.radians(fov_y_deg) / 2)
    left, top = round(intrinsics.cx - hw), round(intrinsics.cy - hh)
    width = max(1, round(intrinsics.cx + hw) - left)
    return left, top, width, max(1, round(intrinsics.cy + hh) - top)


def to_network_images(masked_rgb: np.ndarray, intrinsics: Intrinsics,
                      config: ModelConfig) -> torch.Tensor:
    """Masked RGB images (V, H, W, 3) uint8 -> network inputs (V, 3, S, S) uint8.

    Crops the network's field of view (``config.fov_*_deg``) around the principal point and
    resizes it (bilinear, antialiased) to ``config.image_size``.
    """
    if masked_rgb.ndim != 4 or masked_rgb.shape[-1] != 3 or masked_rgb.dtype != np.uint8:
        raise ValueError(f"expected (V, H, W, 3) uint8 images, got {masked_rgb.shape} "
                         f"{masked_rgb.dtype}")
    if (masked_rgb.shape[1], masked_rgb.shape[2]) != (intrinsics.height, intrinsics.width):
        raise ValueError(f"images are {masked_rgb.shape[2]}x{masked_rgb.shape[1]} but the "
                         f"intrinsics are for {intrinsics.width}x{intrinsics.height}")
    if config.fov_x_deg <= 0 or config.fov_y_deg <= 0:
        raise ValueError("the model config has no field of view (fov_x_deg/fov_y_deg); "
                         "it is set from the training dataset's intrinsics")
    left, top, w, h = crop_box(intrinsics, config.fov_x_deg, config.fov_y_deg)
    img = torch.from_numpy(np.ascontiguousarray(masked_rgb)).permute(0, 3, 1, 2).float()
    pad = (max(0, -left), max(0, left + w - intrinsics.width),
           max(0, -top), max(0, top + h - intrinsics.height))
    img = F.pad(img, pad)
    x0, y0 = left + pad[0], top + pad[2]
    img = img[:, :, y0:y0 + h, x0:x0 + w]
    s = config.image_size
    if (h, w) != (s, s):
        img = F.interpolate(img, size=(s, s), mode="bilinear", align_corners=False,
                            antialias=True)
    return img.round().clamp(0, 255).to(torch.uint8)


@dataclass
class ObjectSamples:
    """One object in memory: network images of all its views, poses, surface points."""

    object_id: str
    images: torch.Tensor
    """(V, 3, S, S) uint8, masked."""
    camera_to_world: np.ndarray
    """(V, 4, 4) float64."""
    points: np.ndarray
    """(M, 3) float32 surface points, world frame, metres."""


def load_objects(dataset: Dataset, ids: list[str], config: ModelConfig,
                 progress: bool = True) -> list[ObjectSamples]:
    """Load and preprocess the given objects of a dataset."""
    out = []
    intr = dataset.intrinsics
    for i, oid in enumerate(tqdm(ids, desc="loading objects", disable=not progress,
                                 leave=False)):
        if i % TRIM_EVERY == 0:
            release_freed_memory()
        views = dataset.views(oid)
        masked = np.where(views.mask[..., None], views.rgb, 0).astype(np.uint8)
        points, _ = dataset.points(oid)
        if len(points) > MAX_POINTS_KEPT:
            keep = np.random.default_rng(0).choice(len(points), MAX_POINTS_KEPT, replace=False)
            points = points[keep]
        out.append(ObjectSamples(oid, to_network_images(masked, intr, config),
                                 views.camera_to_world, points.astype(np.float32)))
    release_freed_memory()
    return out


@dataclass
class Batch:
    images: torch.Tensor
    """(B, K, 3, S, S) float in [0, 1]; padding views are zero."""
    camera_to_world: torch.Tensor
    """(B, K, 4, 4) float32; padding views are identity."""
    valid: torch.Tensor
    """(B, K) bool."""
    target: torch.Tensor
    """(B, M, 3) float32 ground-truth surface points, world frame, metres."""
    x: torch.Tensor
    """(B, N, 3) float32 unit-ball samples."""

    def to(self, device: torch.device | str) -> Batch:
        return Batch(*(getattr(self, f).to(device) for f in
                       ("images", "camera_to_world", "valid", "target", "x")))


def yaw_matrix4(angle: float) -> np.ndarray:
    """4x4 rotation about world +z."""
    c, s = math.cos(angle), math.sin(angle)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    return m


class KViewSampler:
    """Draws batches of k-view samples (k uniform in 1..max_views per sample)."""

    def __init__(self, objects: list[ObjectSamples], train: TrainConfig, model: ModelConfig,
                 augment: bool):
        if not objects:
            raise ValueError("no objects to sample from")
        self.objects = objects
        self.train = train
        self.augment = augment
        yaw = train.yaw_augment
        self.yaw_augment = augment and (model.mode == "pose-aware" if yaw is None else yaw)

    def batch(self, indices: list[int] | np.ndarray, rng: np.random.Generator,
              k: int | None = None) -> Batch:
        """A batch of the given objects; ``k`` fixes the number of views (else random)."""
        t = self.train
        samples = []
        for i in indices:
            obj = self.objects[int(i)]
            n_views = len(obj.images)
            kk = min(n_views, k if k is not None else int(rng.integers(1, t.max_views + 1)))
            views = rng.choice(n_views, kk, replace=False)
            pts = obj.points[rng.choice(len(obj.points), t.n_target,
                                        replace=len(obj.points) < t.n_target)]
            poses = obj.camera_to_world[views]
            if self.yaw_augment:
                rot = yaw_matrix4(float(rng.uniform(0, 2 * math.pi)))
                poses = rot @ poses
                pts = pts @ rot[:3, :3].T.astype(np.float32)
            imgs = obj.images[torch.from_numpy(views)].float() / 255.0
            if self.augment:
                imgs = self._augment(imgs, rng)
            samples.append((imgs, poses, pts))
        kmax = max(len(s[0]) for s in samples)
        b, s = len(samples), samples[0][0].shape[-1]
        images = torch.zeros(b, kmax, 3, s, s)
        c2w = torch.eye(4).repeat(b, kmax, 1, 1)
        valid = torch.zeros(b, kmax, dtype=torch.bool)
        for j, (imgs, poses, _) in enumerate(samples):
            images[j, :len(imgs)] = imgs
            c2w[j, :len(imgs)] = torch.from_numpy(poses).float()
            valid[j, :len(imgs)] = True
        target = torch.from_numpy(np.stack([p for _, _, p in samples]))
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        return Batch(images, c2w, valid, target, sample_unit_ball(b, t.n_points, gen))

    def _augment(self, imgs: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
        """Colour jitter and a small zoom/shift of (V, 3, S, S) images; background stays black."""
        t, v = self.train, len(imgs)
        mask = (imgs.sum(1, keepdim=True) > 0).float()
        if t.color_jitter > 0:
            j = t.color_jitter
            bright, contrast, sat = (torch.from_numpy(rng.uniform(1 - j, 1 + j, (3, v, 1, 1, 1)))
                                     .float())
            imgs = imgs * bright
            mean = (imgs * mask).sum((1, 2, 3), keepdim=True) / (3 * mask.sum((1, 2, 3),
                                                                              keepdim=True) + 1)
            imgs = (imgs - mean) * contrast + mean
            grey = imgs.mean(1, keepdim=True)
            imgs = ((imgs - grey) * sat + grey).clamp(0, 1) * mask
        if t.scale_jitter > 0 or t.shift_jitter > 0:
            zoom = rng.uniform(1 - t.scale_jitter, 1 + t.scale_jitter, v)
            shift = rng.uniform(-t.shift_jitter, t.shift_jitter, (v, 2)) * 2  # grid units
            theta = torch.zeros(v, 2, 3)
            theta[:, 0, 0] = theta[:, 1, 1] = torch.from_numpy(1 / zoom).float()
            theta[:, :, 2] = torch.from_numpy(shift).float()
            grid = F.affine_grid(theta, list(imgs.shape), align_corners=False)
            imgs = F.grid_sample(imgs, grid, mode="bilinear", padding_mode="zeros",
                                 align_corners=False)
        if t.real_augment > 0:  # toward real photographs (model/photo_augment.py)
            imgs = real_photo_augment(imgs, rng, t.real_augment)
        return imgs
