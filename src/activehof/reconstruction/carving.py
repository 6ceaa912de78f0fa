"""Space carving: which voxels an RGB-D observation shows to be empty, and solids from points.

A voxel centre that projects into an image is *free* in that image when

* it falls outside the object mask (grown by a pixel margin, so a slightly eroded mask does not
  carve the true surface) on a pixel with no reading, or whose reading lies behind the centre
  (the ray passed it and hit the table or the background; a reading in front is something the
  mask left out, a gripper or another object, which may hide the object: unknown), or
* it falls inside the mask but more than a tolerance in front of every object reading within
  that margin (the rays to the surface passed through it).

Centres outside the image, behind the camera or on object pixels with no reading near stay
unknown. This is the silhouette + depth
form of Kutulakos and Seitz's space carving, applied per voxel centre, which is cheaper than
marching every pixel's ray (docs/planning.md, "Active-HOF with depth").

Which of the images' contents carve is a strategy, a :class:`Carver`: :class:`DepthCarver`
(the rules above, and the measured points complete the shape) or :class:`SilhouetteCarver` (the
masks alone, the depth never read: a centre projecting off the grown mask is free, every centre
in the image is judged; the RGB-only hull of ``active-hof-hull``).

Shapes: N voxel centres, (H, W) images, (D, D, D) grids.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from activehof.capture.sensor import Observation
from activehof.geometry.camera import backproject_depth, in_image, project

_SIX_NEIGHBOURS = ndimage.generate_binary_structure(3, 1)


def observed_free(centers: np.ndarray, observation: Observation, tolerance: float,
                  mask_margin: int = 1) -> NDArray[np.bool_]:
    """(N,) bool: centres (N, 3) that ``observation`` shows to be empty space.

    tolerance: metres in front of the measured depth within which a centre is not carved (the
    voxel may hold the surface); mask_margin: pixels the mask is grown by before carving.
    """
    return _free_and_seen(centers, observation, tolerance, mask_margin)[0]


def _free_and_seen(centers: np.ndarray, observation: Observation, tolerance: float,
                   mask_margin: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(free, seen): the centres the observation shows to be empty, and those it can judge:
    they project into the image, in front of the camera, and not behind a measured surface
    (a voxel hidden there says nothing about whether it is empty, so it does not vote)."""
    if tolerance < 0:
        raise ValueError(f"carving tolerance must be >= 0 metres, got {tolerance}")
    if mask_margin < 0:
        raise ValueError(f"mask margin must be >= 0 pixels, got {mask_margin}")
    uv, z = project(centers, observation.camera_to_world, observation.intrinsics)
    inside = in_image(uv, z, observation.intrinsics)
    # A pixel's depth is the surface at its centre; a point elsewhere in the pixel (a rim, a
    # grazing wall) can lie far in front of it. So a point is free only if it lies in front of
    # the nearest object reading within the margin, and off the mask grown by the margin.
    mask = observation.mask
    readings = np.where(mask & (observation.depth > 0), observation.depth, np.inf)
    if mask_margin:
        size = 2 * mask_margin + 1
        mask = ndimage.binary_dilation(mask, np.ones((size, size), bool))
        readings = ndimage.minimum_filter(readings, size=size)
    free = np.zeros(len(centers), dtype=bool)
    idx = np.flatnonzero(inside)
    u = uv[idx, 0].astype(np.int64)
    v = uv[idx, 1].astype(np.int64)
    nearest = readings[v, u]
    raw = observation.depth[v, u]
    no_reading = ~np.isfinite(raw) | (raw <= 0)
    off_object = ~mask[v, u] & (no_reading | (z[idx] < raw - tolerance))
    free[idx] = off_object | (np.isfinite(nearest) & (z[idx] < nearest - tolerance))
    seen = inside.copy()
    seen[idx] = free[idx] | ~(np.isfinite(nearest) & (z[idx] > nearest + tolerance))
    return free, seen


def _silhouette_free_and_seen(centers: np.ndarray, observation: Observation,
                              mask_margin: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(free, seen) from the mask alone: a centre in front of the camera and in the image is
    judged, and free when it projects off the mask grown by ``mask_margin`` pixels."""
    if mask_margin < 0:
        raise ValueError(f"mask margin must be >= 0 pixels, got {mask_margin}")
    uv, z = project(centers, observation.camera_to_world, observation.intrinsics)
    inside = in_image(uv, z, observation.intrinsics)
    mask = observation.mask
    if mask_margin:
        size = 2 * mask_margin + 1
        mask = ndimage.binary_dilation(mask, np.ones((size, size), bool))
    free = np.zeros(len(centers), dtype=bool)
    idx = np.flatnonzero(inside)
    free[idx] = ~mask[uv[idx, 1].astype(np.int64), uv[idx, 0].astype(np.int64)]
    return free, inside.copy()


class Carver(Protocol):
    """What of an image carves a shape, and what it adds: a strategy of
    :func:`carve` and :func:`activehof.reconstruction.depth_fusion.fuse_depth`."""

    reads_depth: ClassVar[bool]
    """Whether it reads the depth images (else the masks alone)."""
    oversample: ClassVar[int]
    """Predicted points drawn per reconstruction point, so that enough survive the carving
    (:func:`activehof.reconstruction.depth_fusion.predicted_draws`)."""
    nothing_left: ClassVar[str]
    """Why nothing may be left after carving (the end of an error message)."""

    def free_and_seen(self, centers: np.ndarray, observation: Observation, tolerance: float,
                      mask_margin: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """(N,) bool each: the centres (N, 3) the observation shows to be empty, and those
        it can judge (the others do not vote)."""
        ...

    def measured(self, observations: Sequence[Observation]) -> np.ndarray:
        """(M, 3) world points the images measured on the object (added to the shape)."""
        ...


SILHOUETTE_OVERSAMPLE = 2
"""Predicted points drawn per reconstruction point when the masks alone carve
(:class:`SilhouetteCarver`): carving drops some, and redrawing the survivors with replacement
would leave fewer distinct points than asked (2x raised IoU at k = 4 from 0.566 to 0.594,
docs/model.md). With depth the measured points make up for them, and drawing more predicted
ones only dilutes the measurements (IoU 0.691 -> 0.686 at k = 4)."""


@dataclass(frozen=True)
class DepthCarver:
    """Carve with the masks and the depth readings (the module docstring's rules); the
    measured object points complete the shape (Active-HOF with depth)."""

    reads_depth: ClassVar[bool] = True
    oversample: ClassVar[int] = 1
    nothing_left: ClassVar[str] = ("the images carve away the whole prediction and measured no "
                                   "object point (check masks and poses)")

    def free_and_seen(self, centers: np.ndarray, observation: Observation, tolerance: float,
                      mask_margin: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        return _free_and_seen(centers, observation, tolerance, mask_margin)

    def measured(self, observations: Sequence[Observation]) -> np.ndarray:
        return measured_points(observations)


@dataclass(frozen=True)
class SilhouetteCarver:
    """Carve with the masks alone, the depth never read: the visual hull of the masked RGB
    images (Active-HOF hull); nothing is measured, so nothing is added."""

    reads_depth: ClassVar[bool] = False
    oversample: ClassVar[int] = SILHOUETTE_OVERSAMPLE
    nothing_left: ClassVar[str] = (
        "the masks carve away the whole prediction, which lies outside what they show (check "
        "masks and poses; with masks that miss parts of the object, raise the carve fraction)")

    def free_and_seen(self, centers: np.ndarray, observation: Observation, tolerance: float,
                      mask_margin: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        return _silhouette_free_and_seen(centers, observation, mask_margin)

    def measured(self, observations: Sequence[Observation]) -> np.ndarray:
        return np.empty((0, 3))


@dataclass(frozen=True)
class NoCarver:
    """Carve nothing and add nothing: the prediction alone, filled into a closed mesh
    (``active-hof-mesh``, which ray-casts the prediction as a surface)."""

    reads_depth: ClassVar[bool] = False
    oversample: ClassVar[int] = 1
    nothing_left: ClassVar[str] = "the prediction has no surface to mesh"

    def free_and_seen(self, centers: np.ndarray, observation: Observation, tolerance: float,
                      mask_margin: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        nothing = np.zeros(len(centers), dtype=bool)
        return nothing, nothing.copy()

    def measured(self, observations: Sequence[Observation]) -> np.ndarray:
        return np.empty((0, 3))


def measured_points(observations: Sequence[Observation]) -> np.ndarray:
    """World points (M, 3) of every object pixel with a depth reading, over all observations."""
    clouds = [backproject_depth(o.depth, o.camera_to_world, o.intrinsics, o.mask)
              for o in observations]
    return np.concatenate(clouds) if clouds else np.empty((0, 3))


def carve(points: np.ndarray, observations: Sequence[Observation], tolerance: float,
          mask_margin: int = 1, carve_fraction: float = 0.0,
          carver: Carver | None = None) -> NDArray[np.bool_]:
    """(N,) bool: the points (N, 3) that the observations do not show to be empty (the ones
    kept). A point is carved when more than ``carve_fraction`` of the observations that see it
    show it empty: 0 = any single one (exact masks); more tolerates masks that miss parts of
    the object (shadows in real photographs, docs/captures.md). carver: what of each image
    carves (default :class:`DepthCarver`: masks and depth)."""
    check_carve_fraction(carve_fraction)
    carver = carver or DepthCarver()
    free_votes = np.zeros(len(points), dtype=np.int64)
    seen = np.zeros(len(points), dtype=np.int64)
    active = np.arange(len(points))
    for observation in observations:
        free, judged = carver.free_and_seen(points[active], observation, tolerance,
                                            mask_margin)
        free_votes[active] += free
        seen[active] += judged
        if carve_fraction == 0:  # one vote carves for good: later images skip those points
            active = active[~free]
    return kept_by_votes(free_votes, seen, carve_fraction)


def check_carve_fraction(carve_fraction: float) -> float:
    """``carve_fraction`` if it is a share in [0, 1), else a ValueError that says so."""
    if not 0.0 <= carve_fraction < 1.0:
        raise ValueError(f"carve fraction must be in [0, 1), got {carve_fraction}")
    return carve_fraction


def kept_by_votes(free_votes: np.ndarray, seen: np.ndarray, carve_fraction: float
                  ) -> NDArray[np.bool_]:
    """Kept: no more than ``carve_fraction`` of the ``seen`` images voted empty (a small slack,
    so that 29 votes of 100 are not carved at 0.29 by a rounding of 0.29 * 100)."""
    return free_votes <= carve_fraction * seen + 1e-9


def solid_from_surface(occupied: np.ndarray, closing: int = 1) -> NDArray[np.bool_]:
    """The solid (D, D, D) bool enclosed by a voxelized surface (D, D, D) bool.

    Small gaps between sampled surface points are closed first (a dilation by ``closing``
    voxels, filling, then the matching erosion), so a sparsely sampled closed surface still
    encloses its inside. An open surface encloses nothing and comes back (closed) as a shell.
    """
    occupied = np.asarray(occupied, dtype=bool)
    if occupied.ndim != 3:
        raise ValueError(f"occupancy must be a 3-D grid, got shape {occupied.shape}")
    pad = closing + 1
    grown = np.pad(occupied, pad)
    if closing:
        grown = ndimage.binary_dilation(grown, _SIX_NEIGHBOURS, iterations=closing)
    filled = ndimage.binary_fill_holes(grown)
    if closing:
        filled = ndimage.binary_erosion(filled, _SIX_NEIGHBOURS, iterations=closing,
                                        border_value=0)
    solid: NDArray[np.bool_] = filled[pad:-pad, pad:-pad, pad:-pad] | occupied
    return solid
