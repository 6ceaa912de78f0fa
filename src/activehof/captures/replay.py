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
from activehof.captures.formats import CaptureError
from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace
from activehof.io import atomic_write_json, read_json
from activehof.objects.mesh import sample_surface
from activehof.planning.episode import EpisodeRecord
from activehof.planning.ground_truth import GroundTruth
from activehof.planning.scene import PlanningScene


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
        folder = Path(folder)
        if not (folder / "views.npz").is_file() or not (folder / "capture.json").is_file():
            raise CaptureError(f"{folder} is not an imported capture (no views.npz and "
                               "capture.json); make one with `activehof import`")
        info = read_json(folder / "capture.json", "capture summary")
        with np.load(folder / "views.npz") as z:
            rgb, mask, poses, intr = (z["rgb"], z["mask"], z["camera_to_world"],
                                      z["intrinsics"])
        if not np.allclose(intr, intr[0]):
            raise CaptureError(f"{folder}: replay needs one camera for every view, but the "
                               "intrinsics differ between views")
        w, h, fx, fy, cx, cy = intr[0]
        # hull.ply is the point cloud `activehof import` writes (trimesh.load says Geometry)
        hull = np.asarray(cast(trimesh.PointCloud, trimesh.load(folder / "hull.ply")).vertices)
        return cls(rgb, mask.astype(bool), poses, Intrinsics(int(w), int(h), fx, fy, cx, cy),
                   hull, float(info["hull"]["voxel_m"]))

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


class CapturedViewsSensor:
    """A :class:`~activehof.capture.sensor.Sensor` that returns the captured frame of a pose.

    The pose must be one of the captured ones (the candidates are exactly those); depth is
    rendered from ``depth_mesh`` when given (photographs have none), else zero (no reading).
    """

    def __init__(self, views: CapturedViews, depth_mesh: trimesh.Trimesh | None = None):
        self.views = views
        self.intrinsics = views.intrinsics
        self._depth = None if depth_mesh is None else SimulatedCamera(depth_mesh, views.intrinsics)

    def index_of(self, pose: np.ndarray) -> int:
        d = np.abs(self.views.camera_to_world - np.asarray(pose)[None]).reshape(len(
            self.views.camera_to_world), -1).max(1)
        i = int(np.argmin(d))
        if d[i] > 1e-6:
            raise ValueError("the replay sensor can only return captured views; the pose is "
                             f"{d[i]:.3g} away from the nearest one")
        return i

    def capture(self, camera_to_world: np.ndarray) -> Observation:
        i = self.index_of(camera_to_world)
        h, w = self.views.mask.shape[1:]
        depth = (np.zeros((h, w), np.float32) if self._depth is None
                 else self._depth.capture(self.views.camera_to_world[i]).depth)
        return Observation(self.views.rgb[i], self.views.mask[i], depth, self.intrinsics,
                           self.views.camera_to_world[i].copy())


def replay_scene(views: CapturedViews, rendered_depth: bool, gt_points: int = 8192,
                 seed: int = 0) -> PlanningScene:
    """A planning scene of the capture: its hull as the mesh, a view space through the
    captured cameras (for the ground truth's reference views), the replay sensor."""
    mesh = views.hull_mesh()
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
