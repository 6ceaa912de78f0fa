"""Planning among the views of a real capture (``activehof replay``).

The candidates are the captured poses and "taking a view" returns the captured frame, so any
planner can be evaluated offline on photographs. Ground truth: the visual hull of the import
(its marching-cubes surface; the externally visible part of it is X, as for meshes). Depth,
which photographs lack, is rendered from the hull for the planners that need it
(``info-gain``, ``active-hof-depth``), and flagged so in the summary.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import trimesh

from activehof.capture.camera_sim import SimulatedCamera
from activehof.capture.sensor import Observation
from activehof.captures.formats import CaptureError, check_pose
from activehof.captures.plausibility import THRESHOLDS
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace
from activehof.io import atomic_write_json
from activehof.objects.mesh import MIN_EXTENT_M, sample_surface
from activehof.planning.episode import EpisodeRecord
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.scene import PlanningScene
from activehof.schema import Node, load_npz


@dataclass
class CapturedViews:
    """An imported capture (``activehof import``'s folder) in memory."""

    rgb: np.ndarray
    """(V, H, W, 3) uint8."""
    mask: np.ndarray
    """(V, H, W) bool."""
    camera_to_world: np.ndarray
    """(V, 4, 4)."""
    intrinsics: Intrinsics
    """The one camera of every view (replay needs one)."""
    hull: np.ndarray
    """(M, 3) visual-hull voxel centres."""
    voxel_m: float
    """Hull voxel edge."""

    @classmethod
    def load(cls, folder: str | Path) -> CapturedViews:
        """Read ``activehof import``'s folder, checking every array against the others and
        ``hull.ply`` against ``capture.json``; anything missing, damaged or inconsistent
        raises :class:`CaptureError` naming the file and the field."""
        folder = Path(folder)
        if not (folder / "views.npz").is_file() or not (folder / "capture.json").is_file():
            raise CaptureError(f"{folder} is not an imported capture (no views.npz and "
                               "capture.json); make one with `activehof import`")
        fix = "rerun the `activehof import` that made the capture"
        hull_info = Node.load_json(folder / "capture.json", CaptureError, fix).field("hull")
        voxel_m = hull_info.field("voxel_m").number(positive=True)
        voxels = hull_info.field("voxels").integer(minimum=1)
        npz = folder / "views.npz"
        z = load_npz(npz, ("rgb", "mask", "camera_to_world", "intrinsics"), CaptureError, fix)
        rgb, mask, poses, intr = z["rgb"], z["mask"], z["camera_to_world"], z["intrinsics"]
        n = len(rgb) if rgb.ndim else 0
        for name, array, shape in (("rgb", rgb, (n, *rgb.shape[1:3], 3)),
                                   ("mask", mask, rgb.shape[:3]),
                                   ("camera_to_world", poses, (n, 4, 4)),
                                   ("intrinsics", intr, (n, 6))):
            if rgb.ndim != 4 or array.shape != shape:
                raise CaptureError(f"{npz}: {name} has the shape {array.shape}; the {n} views "
                                   f"of rgb {rgb.shape} need {shape}; {fix}")
        if n == 0:
            raise CaptureError(f"{npz} holds no views; {fix}")
        if rgb.dtype != np.uint8 or not np.issubdtype(intr.dtype, np.number):
            raise CaptureError(f"{npz}: rgb must be uint8 and intrinsics numbers, got "
                               f"{rgb.dtype} and {intr.dtype}; {fix}")
        for i, pose in enumerate(poses):
            check_pose(pose.astype(np.float64), f"camera_to_world of view {i} in {npz}")
        if not np.all(np.isfinite(intr)) or not np.allclose(intr, intr[0]):
            raise CaptureError(f"{folder}: replay needs one camera for every view, but the "
                               "intrinsics differ between views (or are not finite)")
        w, h, fx, fy, cx, cy = (float(v) for v in intr[0])
        if (w, h) != (rgb.shape[2], rgb.shape[1]) or fx <= 0 or fy <= 0:
            raise CaptureError(f"{npz}: the intrinsics {intr[0].tolist()} do not fit the "
                               f"{rgb.shape[2]}x{rgb.shape[1]} images; {fix}")
        hull = _load_hull(folder / "hull.ply", voxels, voxel_m, fix)
        return cls(rgb, mask.astype(bool), poses.astype(np.float64),
                   Intrinsics(int(w), int(h), fx, fy, cx, cy), hull, voxel_m)

    def hull_mesh(self) -> trimesh.Trimesh:
        """The hull's surface: marching cubes on its voxels (a voxel of padding around)."""
        from skimage.measure import marching_cubes

        lo = self.hull.min(0) - 1.5 * self.voxel_m
        ijk = np.round((self.hull - lo) / self.voxel_m - 0.5).astype(int)
        grid = np.zeros(ijk.max(0) + 3, dtype=np.float32)
        grid[tuple(ijk.T)] = 1.0
        verts, faces, _, _ = marching_cubes(grid, 0.5)
        mesh = trimesh.Trimesh(lo + (verts + 0.5) * self.voxel_m, faces[:, ::-1], process=True)
        mesh.fix_normals()
        return mesh


def _load_hull(path: Path, voxels: int, voxel_m: float, fix: str) -> np.ndarray:
    """The (M, 3) voxel centres of ``hull.ply``, which must hold the ``voxels`` points that
    capture.json records and be large enough to be a ground truth (at least
    ``min_hull_voxels`` voxels, a tabletop object's size)."""
    if not path.is_file():
        raise CaptureError(f"{path} is missing; {fix}")
    try:
        # hull.ply is the point cloud `activehof import` writes (trimesh.load says Geometry)
        points = np.asarray(cast(trimesh.PointCloud, trimesh.load(path, file_type="ply")
                                 ).vertices, dtype=np.float64)
    except Exception as exc:  # trimesh raises many kinds for a damaged file
        raise CaptureError(f"{path} is not a readable point cloud ({type(exc).__name__}: "
                           f"{exc}); {fix}") from None
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise CaptureError(f"{path} does not hold finite 3D points; {fix}")
    if len(points) != voxels:
        raise CaptureError(f"{path} holds {len(points)} point(s) but capture.json records a "
                           f"hull of {voxels} voxels: one of them was replaced or damaged; {fix}")
    size = float(np.ptp(points, axis=0).max()) + voxel_m
    if len(points) < THRESHOLDS.min_hull_voxels or size < MIN_EXTENT_M:
        raise CaptureError(f"{path} is a hull of {len(points)} voxel(s), {size * 1e3:.3g} mm "
                           f"across: too small to be a ground truth (at least "
                           f"{THRESHOLDS.min_hull_voxels} voxels and {MIN_EXTENT_M * 1e3:g} mm); "
                           f"{fix}")
    return points


class CapturedViewsSensor:
    """A :class:`~activehof.capture.sensor.Sensor` that returns the captured frame of a pose.

    The pose must be one of the captured ones, exactly (the candidates are exactly those, so
    each is looked up by its value, not searched for); depth is rendered from ``depth_mesh``
    when given (photographs have none), else zero (no reading).
    """

    def __init__(self, views: CapturedViews, depth_mesh: trimesh.Trimesh | None = None):
        self.views = views
        self.intrinsics = views.intrinsics
        self._depth = None if depth_mesh is None else SimulatedCamera(depth_mesh, views.intrinsics)
        self._index: dict[bytes, int] = {}
        for i, pose in enumerate(views.camera_to_world):
            self._index.setdefault(_key(pose), i)  # a pose captured twice: its first frame

    def index_of(self, pose: np.ndarray) -> int:
        """The captured view whose camera_to_world is ``pose`` (4, 4)."""
        i = self._index.get(_key(pose))
        if i is None:
            raise ValueError("the replay sensor can only return captured views; plan among the "
                             "captured poses (episode_views(..., candidate_poses=...))")
        return i

    def capture(self, camera_to_world: np.ndarray) -> Observation:
        i = self.index_of(camera_to_world)
        h, w = self.views.mask.shape[1:]
        depth = (np.zeros((h, w), np.float32) if self._depth is None
                 else self._depth.capture(self.views.camera_to_world[i]).depth)
        return Observation(self.views.rgb[i], self.views.mask[i], depth, self.intrinsics,
                           self.views.camera_to_world[i].copy())


def _key(pose: np.ndarray) -> bytes:
    """A pose's exact value as a dictionary key."""
    return np.ascontiguousarray(pose, dtype=np.float64).tobytes()


def replay_scene(views: CapturedViews, rendered_depth: bool, gt_points: int = 8192,
                 seed: int = 0) -> PlanningScene:
    """A planning scene of the capture: its hull as the mesh, a view space through the
    captured cameras (for the ground truth's reference views), the replay sensor."""
    mesh = views.hull_mesh()
    bad = np.flatnonzero(~np.isfinite(views.camera_to_world).reshape(len(views.camera_to_world),
                                                                      -1).all(1))
    if len(bad):  # else reported, misleadingly, as the view space's radius
        raise ValueError(f"the capture's camera_to_world of view(s) {bad[:5].tolist()} is not "
                         "finite (NaN or inf); re-import the capture with activehof import")
    centres = views.camera_to_world[:, :3, 3]
    centre = mesh.bounds.mean(0)
    radius = float(np.median(np.linalg.norm(centres - centre, axis=1)))
    elevation = np.degrees(np.arcsin(np.clip((centres[:, 2] - centre[2]) / radius, -1, 1)))
    viewspace = ViewSpace((float(centre[0]), float(centre[1]), float(centre[2])), radius,
                          min_elevation_deg=float(max(-89.0, elevation.min())),
                          max_elevation_deg=float(min(89.9, max(elevation.max(),
                                                                 elevation.min() + 1))),
                          ground_z=float(mesh.bounds[0, 2]))
    sensor = CapturedViewsSensor(views, mesh if rendered_depth else None)
    truth = GroundTruth(mesh, viewspace, views.intrinsics, gt_points, 512, seed)
    return PlanningScene(mesh, views.intrinsics, viewspace, sensor, truth)


def reconstruction_report(record: EpisodeRecord, points: np.ndarray, hull: trimesh.Trimesh,
                          out: Path, n_reference: int = 8192, seed: int = 0) -> dict:
    """Compare a reconstruction from the replayed real frames with the visual hull.

    Writes ``OUT/reconstruction.json`` (the metrics of ``activehof eval``: IoU of 32^3 voxels,
    Chamfer-L1/L2, F-score@1 %, against ``n_reference`` points sampled on the hull) and
    ``OUT/reconstruction.png`` (the masked frames fed in beside the predicted and the hull's
    points). Returns the metrics with the number of frames.
    """
    from activehof.model.evaluate import reconstruction_metrics
    from activehof.viz.recon import ReconstructionRow, reconstruction_figure

    reference = sample_surface(hull, n_reference, seed=seed)[0]
    metrics = {"frames": record.views, **reconstruction_metrics(points, reference)}
    atomic_write_json(out / "reconstruction.json", metrics)
    images = [obs.masked_rgb for obs in record.observations[:6]]  # the first six frames fed in
    note = (f"{record.views} real frames: IoU {metrics['iou']:.3f}, "
            f"F@1% {metrics['fscore']:.3f}, Chamfer-L1 {1e3 * metrics['chamfer_l1']:.1f} mm")
    reconstruction_figure([ReconstructionRow(record.planner, images, points, reference, note,
                                             "visual hull")], out / "reconstruction.png")
    return metrics
