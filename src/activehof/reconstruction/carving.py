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

Shapes: N voxel centres, (H, W) images, (D, D, D) grids.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from activehof.capture.sensor import Observation
from activehof.geometry.camera import in_image, project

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


def carve(points: np.ndarray, observations: Sequence[Observation], tolerance: float,
          mask_margin: int = 1, carve_fraction: float = 0.0) -> NDArray[np.bool_]:
    """(N,) bool: the points (N, 3) that the observations do not show to be empty (the ones
    kept). A point is carved when more than ``carve_fraction`` of the observations that see it
    show it empty: 0 = any single one (exact masks); more tolerates masks that miss parts of
    the object (shadows in real photographs, docs/captures.md)."""
    check_carve_fraction(carve_fraction)
    free_votes = np.zeros(len(points), dtype=np.int64)
    seen = np.zeros(len(points), dtype=np.int64)
    active = np.arange(len(points))
    for observation in observations:
        free, judged = _free_and_seen(points[active], observation, tolerance, mask_margin)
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
