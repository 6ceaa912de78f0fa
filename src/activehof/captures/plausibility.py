"""Is an imported capture believable? The checks ``activehof import`` makes before it writes.

A capture can be read without error and still be wrong: masks that keep the whole image (a
threshold below the background), too few views, some cameras with another focal length,
intrinsics for another image size, poses in metres read as millimetres. Each such capture
shows in a figure the import computes anyway — the masks' share of the image, each view's mask
against the hull's silhouette (IoU), the hull's size — and the thresholds below say when that
figure is implausible. Measured (docs/captures.md): the Middlebury temple gives a mean IoU of
0.909 and a worst view of 0.685, the tests' rendered box 0.75-0.86 (worst view 0.52-0.80,
coarser hulls lower); every other view with a focal length 2x off 0.56-0.60.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from activehof.captures.formats import CaptureError
from activehof.geometry.camera import Intrinsics
from activehof.objects.mesh import MAX_EXTENT_M, MIN_EXTENT_M

OVERRIDE = "--accept-implausible (import_capture(..., accept_implausible=True))"


@dataclass(frozen=True)
class Thresholds:
    """Where a capture's figures stop being plausible."""

    min_views: int = 4
    """A visual hull from fewer views is far larger than its object."""
    max_principal_offset: float = 0.25
    """The principal point's distance from the image centre, as a share of the image's width
    (height); a real camera's is a few per cent, intrinsics of an image twice the size 50 %."""
    max_mask_share: float = 0.9
    """The masks' mean share of their images: above it the background was not separated."""
    min_mean_iou: float = 0.7
    """The mean IoU of the masks and the hull's silhouettes (the temple: 0.909)."""
    bad_view_iou: float = 0.5
    """A view whose mask matches the hull worse than this disagrees with the others (the
    temple's worst: 0.685) ..."""
    max_bad_views: float = 0.1
    """... and more than this share of such views is a capture with two kinds of camera."""
    min_hull_voxels: int = 27
    """A hull of fewer voxels (a 3 x 3 x 3 block) is no shape to plan or measure on; the
    coarsest import (``--hull-resolution 8``) gives an object hundreds."""


THRESHOLDS = Thresholds()


class ImplausibleCaptureError(CaptureError):
    """A capture that reads but whose figures say it is wrong; the message gives the figure,
    the likely cause and the override."""


def _views(indices: list[int]) -> str:
    shown = ", ".join(map(str, indices[:5]))
    return shown + (f" and {len(indices) - 5} more" if len(indices) > 5 else "")


def camera_problems(intrinsics: list[Intrinsics], t: Thresholds = THRESHOLDS) -> list[str]:
    """Problems seen in the cameras alone (before any image is read)."""
    problems = []
    if len(intrinsics) < t.min_views:
        problems.append(f"only {len(intrinsics)} view(s): a visual hull needs at least "
                        f"{t.min_views} views around the object (with fewer it is far larger "
                        "than the object)")
    offsets = [max(abs(k.cx - k.width / 2) / k.width, abs(k.cy - k.height / 2) / k.height)
               for k in intrinsics]
    off = [i for i, o in enumerate(offsets) if o > t.max_principal_offset]
    if off:
        k = intrinsics[off[0]]
        problems.append(f"the principal point of view(s) {_views(off)} lies {offsets[off[0]]:.0%} "
                        f"of the image from its centre ({k.cx:g}, {k.cy:g} in a {k.width}x"
                        f"{k.height} image; at most {t.max_principal_offset:.0%}): the "
                        "intrinsics are for another image size (resized images?)")
    return problems


def mask_problems(masks: list[np.ndarray], t: Thresholds = THRESHOLDS) -> list[str]:
    """Problems seen in the masks: ones that keep (nearly) the whole image."""
    if not masks:
        return ["there are no masks"]
    share = float(np.mean([m.mean() for m in masks]))
    if share > t.max_mask_share:
        return [f"the masks cover {share:.1%} of the images on average (at most "
                f"{t.max_mask_share:.0%}): the background was not separated (a --threshold "
                "below the background's brightness, or a background that is not dark: give "
                "masks with --masks)"]
    return []


def hull_problems(ious: list[float], extent_m: np.ndarray, unit_m: float, voxels: int,
                  t: Thresholds = THRESHOLDS) -> list[str]:
    """Problems seen in the hull: its size, and how well it explains each mask."""
    problems = []
    if voxels < t.min_hull_voxels:
        problems.append(f"the visual hull has only {voxels} voxel(s) (at least "
                        f"{t.min_hull_voxels}): the masks and the poses barely agree anywhere")
    size = float(np.max(extent_m))
    if not MIN_EXTENT_M <= size <= MAX_EXTENT_M:
        problems.append(f"the object is {size * 1e3:.3g} mm across (a tabletop object is "
                        f"{MIN_EXTENT_M * 1e3:g} mm to {MAX_EXTENT_M:g} m): the poses are not in "
                        f"the units the format says ({unit_m:g} m per unit"
                        + ("; BOP scenes are in millimetres, is this one in metres?)"
                           if unit_m == 0.001 else ")"))
    mean = float(np.mean(ious))
    if mean < t.min_mean_iou:
        problems.append(f"the masks match the visual hull's silhouettes with a mean IoU of "
                        f"{mean:.2f} (at least {t.min_mean_iou} expected): the masks and the "
                        "cameras disagree (wrong focal lengths or image size, too few views, "
                        "or masks that miss the object)")
    bad = [i for i, v in enumerate(ious) if v < t.bad_view_iou]
    if len(bad) > t.max_bad_views * len(ious):
        problems.append(f"{len(bad)} of {len(ious)} views (views {_views(bad)}) match the hull "
                        f"with an IoU below {t.bad_view_iou} (worst {min(ious):.2f}): their "
                        "cameras disagree with the others' (another focal length or pose?)")
    return problems


def refuse_or_warn(problems: list[str], source: str, accept: bool) -> list[str]:
    """Raise :class:`ImplausibleCaptureError` for ``problems`` unless ``accept``; returns the
    warnings to record (``problems`` when accepted)."""
    if problems and not accept:
        raise ImplausibleCaptureError(f"{source} does not look like a usable capture: "
                                      + "; and ".join(problems)
                                      + f". Nothing was written; fix the capture, or pass "
                                        f"{OVERRIDE} to import it anyway")
    return problems
