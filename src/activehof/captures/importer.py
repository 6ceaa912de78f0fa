"""``activehof import``: a posed capture -> the project's observation folder.

OUT/ receives ``views.npz`` (rgb (V, H, W, 3) uint8, mask (V, H, W) bool, camera_to_world
(V, 4, 4), intrinsics (V, 6): width, height, fx, fy, cx, cy), ``rgb_KKK.png`` and
``mask_KKK.png``, ``hull.ply`` (the visual hull's voxel centres), ``capture.json`` (source,
format, alignment, each view's roll to upright, mask settings and quality, hull resolution),
``contact-sheet.png`` (images beside their masks) and ``poses.png`` (the cameras around the
hull). Everything is written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from activehof.captures.formats import CaptureError, RawCapture, read_capture, rigid
from activehof.captures.frame import align, roll_to_upright, roll_view
from activehof.captures.hull import CARVE_FRACTION, carve_hull
from activehof.captures.masks import BackgroundMaskConfig, dark_background_mask
from activehof.captures.plausibility import (
    camera_problems,
    hull_problems,
    mask_problems,
    refuse_or_warn,
)
from activehof.geometry.camera import Intrinsics, in_image, project
from activehof.io import atomic_save_png, atomic_savez, atomic_write_bytes, atomic_write_json


def _load_rgb(path: Path) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except OSError as exc:
        raise CaptureError(f"{path} is not a readable image ({exc})") from None


def _load_mask(folder: Path, image: Path, shape: tuple[int, int]) -> np.ndarray:
    found = sorted(folder.glob(image.stem + ".*"))
    if not found:
        raise CaptureError(f"no mask for {image.name} in {folder} (expected {image.stem}.png)")
    mask = _load_rgb(found[0]).max(axis=2) > 127
    if mask.shape != shape:
        raise CaptureError(f"mask {found[0]} is {mask.shape[::-1]}, its image {shape[::-1]}")
    return mask


def hull_iou(hull: np.ndarray, voxel: float, mask: np.ndarray, k: Intrinsics,
             pose: np.ndarray) -> float:
    """IoU of a mask and the hull's silhouette (every voxel drawn as a disk of its size)."""
    from scipy import ndimage

    uv, depth = project(hull, pose, k)
    ok = in_image(uv, depth, k)
    px = uv[ok].astype(int)
    proj = np.zeros(mask.shape, dtype=bool)
    proj[px[:, 1], px[:, 0]] = True
    radius = int(np.ceil(0.71 * k.fx * voxel / np.median(depth[ok]))) if ok.any() else 0
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    proj = ndimage.binary_dilation(proj, structure=xx ** 2 + yy ** 2 <= radius ** 2)
    union = (proj | mask).sum()
    return float((proj & mask).sum() / union) if union else 0.0


def import_capture(source: str | Path, fmt: str, out: str | Path, up: str | None = None,
                   masks: str | Path | None = None,
                   mask_config: BackgroundMaskConfig | None = None,
                   hull_resolution: int = 64, progress: bool = True,
                   carve_fraction: float = CARVE_FRACTION,
                   accept_implausible: bool = False) -> dict:
    """Import a capture (see the module docstring); returns the summary written as capture.json.

    masks: a folder of mask images named like the images, or None to segment a dark background.
    A capture whose figures are implausible (:mod:`activehof.captures.plausibility`: too few
    views, masks of the whole image, a poor mask/hull match, an object of absurd size) raises
    :class:`~activehof.captures.plausibility.ImplausibleCaptureError` before anything is
    written, unless ``accept_implausible``: then the problems are the summary's ``warnings``.
    """
    raw = read_capture(source, fmt)
    warnings = refuse_or_warn(camera_problems(raw.intrinsics), str(source), accept_implausible)
    poses = raw.camera_to_world.copy()
    poses[:, :3, 3] *= raw.unit_m
    alignment = align(poses, up)
    poses = alignment.transform @ poses
    # The hull is carved from the views as captured: a rolled image's corners come from outside
    # the original frame, and its mask there (background) would carve away whatever of the
    # object projects into them (the temple's roof lost 3 cm that way).
    captured_poses, intr = poses.copy(), list(raw.intrinsics)
    cfg = mask_config or BackgroundMaskConfig()
    images, mask_list, rolls, captured_masks = _upright_views(raw, poses, masks, cfg, progress)
    if len({im.shape for im in images}) != 1:
        raise CaptureError("the capture's images differ in size; resize them to one size first")
    warnings += refuse_or_warn(mask_problems(captured_masks), str(source), accept_implausible)
    hull, grid = carve_hull(captured_masks, intr, captured_poses, np.zeros(3), hull_resolution,
                            carve_fraction)
    if len(hull) == 0:
        raise CaptureError("the visual hull is empty: the masks and the poses disagree (check "
                           "--format, --up and the masks in contact-sheet.png)")
    lo, hi = hull.min(0) - grid.voxel_size / 2, hull.max(0) + grid.voxel_size / 2
    # Bounding-box centre to x = y = 0, the hull's lowest point to z = 0 (docs/conventions.md).
    shift = rigid(np.eye(3), [-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    poses = shift @ poses
    hull = hull + shift[:3, 3]
    ious = [hull_iou(hull, grid.voxel_size, m, k, p)
            for m, k, p in zip(captured_masks, intr, shift @ captured_poses, strict=True)]
    warnings += refuse_or_warn(hull_problems(ious, hi - lo, raw.unit_m, len(hull)), str(source),
                               accept_implausible)
    out = Path(out)
    for i, (rgb, mask) in enumerate(zip(images, mask_list, strict=True)):
        atomic_save_png(out / f"rgb_{i:03d}.png", rgb)
        atomic_save_png(out / f"mask_{i:03d}.png", mask.astype(np.uint8) * 255)
    atomic_savez(out / "views.npz", rgb=np.stack(images), mask=np.stack(mask_list),
                 camera_to_world=poses,
                 intrinsics=np.array([[k.width, k.height, k.fx, k.fy, k.cx, k.cy] for k in intr]))
    import trimesh

    atomic_write_bytes(out / "hull.ply", trimesh.PointCloud(hull).export(file_type="ply"))
    summary = {
        "source": str(source), "format": fmt, "views": len(images),
        "image_size": [images[0].shape[1], images[0].shape[0]],
        "up_in_source": alignment.up_file.tolist(), "up_given": up,
        "source_to_world": (shift @ alignment.transform).tolist(), "unit_m": raw.unit_m,
        "optical_axes_rms_m": alignment.centre_rms_m, "roll_to_upright_deg": rolls,
        "masks": str(masks) if masks is not None else {"dark_background": cfg.to_dict()},
        "hull": {"resolution": hull_resolution, "carve_fraction": carve_fraction,
                 "voxel_m": grid.voxel_size,
                 "voxels": len(hull), "extent_m": (hi - lo).tolist()},
        "mask_hull_iou": {"mean": float(np.mean(ious)), "min": float(np.min(ious)),
                          "per_view": ious},
        "camera_to_world": poses.tolist(), "out": str(out), "warnings": warnings,
    }
    atomic_write_json(out / "capture.json", summary)
    _figures(out, images, mask_list, poses, hull)
    return summary


def _upright_views(raw: RawCapture, poses: np.ndarray, masks: str | Path | None,
                   cfg: BackgroundMaskConfig, progress: bool
                   ) -> tuple[list[np.ndarray], list[np.ndarray], list[float], list[np.ndarray]]:
    """Every view's image and mask rolled upright (``poses`` rolled in place to match): the
    images, the masks, the rolls in degrees, and the masks as captured."""
    images, mask_list, rolls, captured_masks = [], [], [], []
    for i, path in enumerate(tqdm(raw.images, desc="images", disable=not progress, leave=False)):
        rgb = _load_rgb(path)
        k = raw.intrinsics[i]
        if rgb.shape[:2] != (k.height, k.width):
            raise CaptureError(f"{path} is {rgb.shape[1]}x{rgb.shape[0]} but its camera is "
                               f"{k.width}x{k.height}")
        mask = (_load_mask(Path(masks), path, rgb.shape[:2]) if masks is not None
                else dark_background_mask(rgb, cfg))
        captured_masks.append(np.ascontiguousarray(mask))
        angle = roll_to_upright(poses[i])
        if abs(angle) > np.radians(0.5):
            rgb, mask, poses[i] = roll_view(rgb, mask, poses[i], k, angle)
        rolls.append(float(np.degrees(angle)))
        images.append(rgb)
        mask_list.append(np.ascontiguousarray(mask))
    return images, mask_list, rolls, captured_masks


def _figures(out: Path, images: list, masks: list, poses: np.ndarray, hull: np.ndarray) -> None:
    from activehof.plotting import pyplot, save_figure
    from activehof.viz.sheets import contact_sheet

    picks = np.linspace(0, len(images) - 1, min(12, len(images))).astype(int)
    tiles, labels = [], []
    for i in picks:
        tiles += [images[i], np.where(masks[i][..., None], images[i], 0).astype(np.uint8)]
        labels += [f"view {i}", "masked"]
    atomic_save_png(out / "contact-sheet.png", contact_sheet(tiles, labels, columns=6))
    fig = pyplot().figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    c = poses[:, :3, 3]
    ax.scatter(*c.T, s=8, c="C0", label="cameras")
    ax.quiver(*c.T, *(poses[:, :3, 2] * 0.05).T, color="C0", linewidth=0.5)
    sub = hull[np.random.default_rng(0).choice(len(hull), min(3000, len(hull)), replace=False)]
    ax.scatter(*sub.T, s=1, c="C1", label="visual hull")
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="cameras (z up, metres)")
    ax.legend()
    save_figure(fig, out / "poses.png", dpi=110)
