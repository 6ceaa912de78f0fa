"""The visual hull of a capture: the voxels whose centre projects inside every view's mask.

Space carving on a cube around the object centre (``resolution`` voxels per edge). A voxel
that projects outside an image is not carved by that view (parts of an object can leave the
frame), but it must lie inside at least ``min_seen`` of the images; it is carved when more
than ``carve_fraction`` of those images show background there (masks of real photographs miss
shadowed parts in a few views: on the temple, any single view carving took 3 cm off the roof,
docs/captures.md); and only the largest
connected part is kept, so that corners of the cube that few cameras see do not survive as
floating blobs. Used to place the resting plane of an imported capture (the hull's lowest
point) and as the reference shape of real captures.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from activehof.geometry.camera import Intrinsics, in_image, project
from activehof.geometry.voxels import VoxelGrid
from activehof.reconstruction.carving import kept_by_votes

CARVE_FRACTION = 0.1
"""The importer's ``carve_fraction``: measured on the temple (docs/captures.md), 0 lost 3 cm of
its roof to masks that miss its shadowed top in some views; 0.1 gives the README's box within
1 cm and a mask/hull IoU of 0.90."""


def visual_hull(masks: list[np.ndarray], intrinsics: list[Intrinsics],
                camera_to_world: np.ndarray, grid: VoxelGrid, min_seen: float = 0.2,
                carve_fraction: float = 0.0) -> np.ndarray:
    """(M, 3) centres of the hull's voxels of ``grid``; ``min_seen``: the share of the images
    a voxel must project into; ``carve_fraction``: a voxel is carved when more than this share
    of the images it projects into show background there (0: any one image, the classic hull;
    more tolerates masks that miss parts of the object in a few views)."""
    centres = grid.centers()
    carved = np.zeros(len(centres), dtype=np.int32)
    seen = np.zeros(len(centres), dtype=np.int32)
    for mask, k, pose in zip(masks, intrinsics, camera_to_world, strict=True):
        uv, depth = project(centres, pose, k)
        inside = in_image(uv, depth, k)
        seen += inside
        idx = np.flatnonzero(inside)
        px = uv[idx].astype(np.int64)
        carved[idx[~mask[px[:, 1], px[:, 0]]]] += 1
    keep = (kept_by_votes(carved, seen, carve_fraction)
            & (seen >= min_seen * len(masks))).reshape(grid.dims)
    labels, count = ndimage.label(keep, structure=np.ones((3, 3, 3)))
    if count > 1:
        sizes = ndimage.sum_labels(keep, labels, index=np.arange(1, count + 1))
        keep = labels == 1 + int(np.argmax(sizes))
    return centres[keep.ravel()]


def carve_hull(masks: list[np.ndarray], intrinsics: list[Intrinsics],
               camera_to_world: np.ndarray, centre: np.ndarray, resolution: int,
               carve_fraction: float = 0.0) -> tuple[np.ndarray, VoxelGrid]:
    """The hull in two passes: 32^3 on a cube half as wide as the cameras are far from
    ``centre`` (any tabletop object in view fits), then ``resolution`` voxels per edge on a
    cube around what survived (``carve_fraction``: see :func:`visual_hull`). Returns (voxel
    centres, the fine grid)."""
    distance = float(np.median(np.linalg.norm(camera_to_world[:, :3, 3] - centre, axis=1)))
    coarse = VoxelGrid.cube(centre, distance, 32)
    rough = visual_hull(masks, intrinsics, camera_to_world, coarse,
                        carve_fraction=carve_fraction)
    if len(rough) == 0:
        return rough, coarse
    lo = rough.min(0) - coarse.voxel_size
    hi = rough.max(0) + coarse.voxel_size
    fine = VoxelGrid.cube((lo + hi) / 2, float((hi - lo).max()), resolution)
    return visual_hull(masks, intrinsics, camera_to_world, fine,
                       carve_fraction=carve_fraction), fine
