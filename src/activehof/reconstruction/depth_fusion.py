"""The learned shape corrected by the depth images taken so far (Active-HOF with depth).

Multi-HOF predicts a closed surface from the masked RGB images. On hollow objects (cups, mugs,
bowls, shoes) that surface is a blob with a lid where the opening is: Algorithm 1 then believes
the object covered after a few views and never plans a view into the cavity. The robot's camera
also measures depth, so the prediction is corrected with it:

1. the predicted surface is voxelized and filled into a solid S;
2. every voxel that an image shows to be empty is carved from S
   (:mod:`activehof.reconstruction.carving`);
3. every voxel holding a measured surface point is added: B = (S minus free) plus observed,
   with enclosed pockets filled (no camera outside could see them);
4. the surface of B is extracted as a mesh (marching cubes).

Where the images saw the surface, the belief is the measured surface. Where they did not, it is
the prediction, and where carving opened the predicted solid (a cavity seen through its
opening), it is the wall of what is still unexplained: exactly the part a next view into the
opening would reveal. The greedy coverage planner then runs unchanged on points sampled from
this mesh, with exact ray casting against it as the visibility (a point-set visibility cannot
tell which inner points a narrow opening lets a camera see; docs/planning.md).

Steps 2 and 3 read the images through the config's carver
(:class:`~activehof.reconstruction.carving.DepthCarver`, or
:class:`~activehof.reconstruction.carving.SilhouetteCarver` for the RGB-only hull: the masks
carve, nothing is measured, so step 3 adds nothing).

Shapes: N points, K observations, (D, D, D) belief grid.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage
from skimage.measure import marching_cubes

from activehof.capture.sensor import Observation
from activehof.geometry.voxels import VoxelGrid, occupancy
from activehof.reconstruction.carving import (
    Carver,
    DepthCarver,
    NoCarver,
    SilhouetteCarver,
    carve,
    check_carve_fraction,
    solid_from_surface,
)


@dataclass(frozen=True)
class DepthFusionConfig:
    """Settings of the depth-corrected shape."""

    resolution: int = 48
    """Voxels per edge of the belief grid (the cube around the predicted and measured points).
    Finer than the coverage grid, so a thin wall's two faces are distinct voxels."""
    tolerance_voxels: float = 1.5
    """A voxel centre is carved only if it lies this many voxels in front of the measured depth."""
    mask_margin: int = 1
    """Pixels the object mask is grown by before silhouette carving."""
    closing: int = 1
    """Voxels of morphological closing when filling the predicted surface into a solid."""
    predicted_points: int = 16384
    """Points sampled from the predictor to voxelize: about one per face voxel of the belief
    grid (48^2 x 6 ~ 14k), so that the sampled surface is closed before filling."""
    floor: float | None = 0.0
    """Height of the table plane (docs/conventions.md: objects rest on z = 0): voxels whose
    centre lies below it are empty. None = no table."""
    carver: Carver = DepthCarver()
    """What of the images carves (:mod:`activehof.reconstruction.carving`): a
    :class:`DepthCarver` carves and completes with the depth readings; a
    :class:`SilhouetteCarver` carves with the masks alone, so the belief is the prediction inside
    the visual hull of the masked RGB images (``active-hof-hull``)."""
    carve_fraction: float = 0.0
    """A voxel is carved when more than this share of the images that see it show it empty:
    0 = any single image (exact masks, as simulated); more keeps what some masks miss
    (:func:`activehof.reconstruction.carving.carve`)."""

    def __post_init__(self) -> None:
        if self.resolution < 4:
            raise ValueError(f"belief grid needs >= 4 voxels per edge, got {self.resolution}")
        if self.tolerance_voxels < 0 or self.mask_margin < 0 or self.closing < 0:
            raise ValueError("depth-fusion tolerance, mask margin and closing must be >= 0")
        if self.predicted_points < 16:
            raise ValueError(f"predicted_points must be >= 16, got {self.predicted_points}")
        check_carve_fraction(self.carve_fraction)


def _belief_grid(predicted: np.ndarray, measured: np.ndarray, config: DepthFusionConfig
                 ) -> VoxelGrid:
    """The belief grid: a cube around the predicted and the measured points."""
    return VoxelGrid.bounding_cube(np.concatenate([predicted, measured]), config.resolution,
                                   pad=0.1)


def fuse_depth(predicted: np.ndarray, observations: Sequence[Observation],
               config: DepthFusionConfig | None = None) -> trimesh.Trimesh:
    """The surface (a closed mesh, world frame) of the predicted solid carved and completed by
    the images, as ``config.carver`` reads them: what Active-HOF with depth (a
    :class:`DepthCarver`) and Active-HOF hull (a :class:`SilhouetteCarver`) plan on.

    predicted: (n, 3) world points of the predicted surface; observations: the images so far.
    Without any depth reading a depth carver carves by the silhouettes alone.
    """
    config = config or DepthFusionConfig()
    predicted = np.asarray(predicted, dtype=np.float64)
    measured = config.carver.measured(observations)
    grid = _belief_grid(predicted, measured, config)
    solid = solid_from_surface(occupancy(predicted, grid), config.closing).reshape(-1)
    centers = grid.centers()
    if config.floor is not None:
        solid &= centers[:, 2] >= config.floor
    inside = np.flatnonzero(solid)
    solid[inside] = carve(centers[inside], observations,
                          config.tolerance_voxels * grid.voxel_size, config.mask_margin,
                          config.carve_fraction, config.carver)
    belief = ndimage.binary_fill_holes(solid.reshape(grid.dims) | occupancy(measured, grid))
    if not belief.any():
        raise ValueError(f"depth fusion left no surface: {config.carver.nothing_left}")
    # Padding closes the surface where the belief touches the grid's edge.
    verts, faces, _, _ = marching_cubes(np.pad(belief, 1).astype(np.float32), level=0.5,
                                        spacing=(grid.voxel_size,) * 3)
    # Padded index i + 1 is voxel i, whose centre is origin + (i + 0.5) * voxel_size.
    verts += np.asarray(grid.origin) - 0.5 * grid.voxel_size
    # skimage winds the faces inwards for a solid marked 1; flip them so normals point outwards.
    return trimesh.Trimesh(verts, faces[:, ::-1], process=False)


SILHOUETTES = DepthFusionConfig(carver=SilhouetteCarver())
"""The prediction carved by the masks alone, the depth never read (``active-hof-hull``,
``eval recon --hull``)."""

MESHED = DepthFusionConfig(carver=NoCarver())
"""The prediction filled into a closed mesh, nothing carved (``active-hof-mesh``)."""


def predicted_draws(n: int, config: DepthFusionConfig) -> int:
    """How many predicted points to give :func:`fuse_points` for an n-point reconstruction."""
    return n * config.carver.oversample


def fuse_points(predicted: np.ndarray, observations: Sequence[Observation], n: int,
                seed: int = 0, config: DepthFusionConfig | None = None) -> np.ndarray:
    """A reconstruction (n, 3) from the prediction and the depth: the measured surface points
    plus the predicted points no image shows to be empty, n of them drawn at random (seeded).

    predicted: draw :func:`predicted_draws` of them, so that enough survive the carving.
    Unlike :func:`fuse_depth` nothing is voxelized, so measured surface keeps its precision;
    where no image looked, the prediction stands (docs/model.md, ``eval recon --depth``). The
    measured points are not thinned: one per voxel (96^3 or 192^3) measured slightly worse.
    """
    config = config or DepthFusionConfig()
    if n < 1:
        raise ValueError(f"n must be a positive number of points, got {n}")
    predicted = np.asarray(predicted, dtype=np.float64)
    measured = config.carver.measured(observations)
    tolerance = config.tolerance_voxels * _belief_grid(predicted, measured, config).voxel_size
    kept = predicted[carve(predicted, observations, tolerance, config.mask_margin,
                           config.carve_fraction, config.carver)]
    if config.floor is not None:
        kept = kept[kept[:, 2] >= config.floor]
    points = np.concatenate([kept, measured])
    if len(points) == 0:
        raise ValueError(f"depth fusion left no points: {config.carver.nothing_left}")
    rng = np.random.default_rng(seed)
    return points[rng.choice(len(points), n, replace=len(points) < n)]
