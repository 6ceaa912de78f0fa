"""A simulated RGB-D camera that renders a textured mesh on the CPU by ray casting.

Why ray casting and not OpenGL: on a machine without a GPU, OpenGL runs on llvmpipe; Embree's
ray caster (through embreex, :mod:`activehof.geometry.raycast`) with a texture lookup renders
128^2 RGB + mask + depth images several times faster (benchmarks/capture.py measures both in
the same run).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import trimesh

from activehof.capture.appearance import SurfaceColors
from activehof.capture.noise import DepthNoise
from activehof.capture.sensor import Observation
from activehof.geometry.camera import Intrinsics, rotate_vectors
from activehof.geometry.raycast import MeshRaycaster
from activehof.objects.mesh import validate_mesh


@dataclass(frozen=True)
class Lighting:
    """Lambert + ambient shading with one directional light (world frame)."""

    direction: tuple[float, float, float] = (0.4, -0.3, 1.0)
    """Direction towards the light, world frame (normalised when used)."""
    ambient: float = 0.35
    """Ambient term, fraction of the surface colour."""
    diffuse: float = 0.75
    """Diffuse term multiplying max(0, n . l)."""
    headlight: float = 0.25
    """A second light at the camera, so faces turned away from the key light are not black."""

    @classmethod
    def random(cls, rng: np.random.Generator | int | None = None) -> Lighting:
        """A random light from the upper hemisphere with varied strength (for augmentation)."""
        rng = np.random.default_rng(rng)
        az, el = rng.uniform(-np.pi, np.pi), rng.uniform(np.radians(20), np.radians(85))
        d = (np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el))
        return cls(direction=(float(d[0]), float(d[1]), float(d[2])),
                   ambient=float(rng.uniform(0.25, 0.45)), diffuse=float(rng.uniform(0.55, 0.85)),
                   headlight=float(rng.uniform(0.1, 0.35)))


TABLE_HALF_SIZE = 2.0  # metres: the table reaches beyond every camera's view
TABLE_COLOR = np.array([0.55, 0.47, 0.38])


class SimulatedCamera:
    """A :class:`~activehof.capture.sensor.Sensor` that renders one mesh.

    mesh: the object (metres, world frame). intrinsics: the camera (default: a 128 px square crop
    of a RealSense D435). supersample: s x s rays per pixel, averaged (anti-aliasing). table: add
    the table plane z = 0 (seen around the object, not part of the mask). depth_noise: a
    :class:`DepthNoise` model, or None for exact depth. background: RGB in [0, 1] where rays miss.
    """

    def __init__(self, mesh: trimesh.Trimesh, intrinsics: Intrinsics | None = None,
                 lighting: Lighting | None = None, supersample: int = 1, table: bool = False,
                 depth_noise: DepthNoise | None = None, background=(0.0, 0.0, 0.0),
                 seed: int | None = 0):
        validate_mesh(mesh)
        if supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        self.intrinsics = intrinsics or Intrinsics.square(128)
        self.lighting = lighting or Lighting()
        self.supersample = int(supersample)
        self.depth_noise = depth_noise
        self.background = np.asarray(background, dtype=np.float64)
        self._rng = np.random.default_rng(seed)
        self._n_object_faces = len(mesh.faces)
        scene_mesh = mesh
        if table:
            # trimesh types concatenate() as returning any Geometry; of Trimeshes it is a Trimesh
            scene_mesh = cast(trimesh.Trimesh, trimesh.util.concatenate([
                trimesh.Trimesh(mesh.vertices, mesh.faces, process=False), _table_mesh()]))
        self._raycaster = MeshRaycaster(scene_mesh)
        self._colors = SurfaceColors(mesh)
        self._table = table
        self._dirs = self.intrinsics.ray_directions(self.supersample).reshape(-1, 3)
        self._center_dirs = (self._dirs if self.supersample == 1
                             else self.intrinsics.ray_directions(1).reshape(-1, 3))

    def reseed(self, seed: int | None) -> None:
        """Restart the random stream of the depth noise (an episode replays from its seed)."""
        self._rng = np.random.default_rng(seed)

    def capture(self, camera_to_world: np.ndarray) -> Observation:
        """Render RGB, object mask and z-depth from a camera_to_world pose (4, 4)."""
        pose = np.asarray(camera_to_world, dtype=np.float64)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ValueError("capture needs a finite 4x4 camera_to_world pose")
        k, s = self.intrinsics, self.supersample
        rot, origin = pose[:3, :3], pose[:3, 3]
        rgb, on_object, t = self._shade(origin, rotate_vectors(self._dirs, rot))
        if s > 1:
            rgb = rgb.reshape(k.height, s, k.width, s, 3).mean(axis=(1, 3))
            # Mask and depth are not averaged across a silhouette: both come from one ray through
            # each pixel centre, so that every masked pixel back-projects onto the object.
            centre = self._raycaster.cast(np.broadcast_to(origin, self._center_dirs.shape),
                                          rotate_vectors(self._center_dirs, rot))
            mask = (centre.hit & (centre.triangle < self._n_object_faces)).reshape(
                k.height, k.width)
            t = centre.t
        else:
            rgb = rgb.reshape(k.height, k.width, 3)
            mask = on_object.reshape(k.height, k.width)
        depth = np.where(np.isfinite(t), t * self._center_dirs[:, 2], 0.0)
        depth = depth.reshape(k.height, k.width).astype(np.float32)
        if self.depth_noise is not None:
            depth = self.depth_noise.apply(depth, self._rng)
        return Observation(rgb=np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8), mask=mask,
                           depth=depth, intrinsics=k, camera_to_world=pose)

    def _shade(self, origin: np.ndarray, dirs_world: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shaded colours (R, 3), object-hit flags (R,) and hit distances (R,) of world rays."""
        hits = self._raycaster.cast(np.broadcast_to(origin, dirs_world.shape), dirs_world)
        on_object = hits.hit & (hits.triangle < self._n_object_faces)
        on_table = hits.hit & ~on_object
        rgb = np.tile(self.background, (len(dirs_world), 1))
        normals = hits.normal
        # Two-sided shading: turn every normal towards the viewer.
        flip = np.einsum("rd,rd->r", normals, dirs_world) > 0
        normals = np.where(flip[:, None], -normals, normals)
        light = np.asarray(self.lighting.direction, float)
        light /= np.linalg.norm(light)
        lam = (self.lighting.ambient + self.lighting.diffuse * np.clip(normals @ light, 0, None)
               + self.lighting.headlight * np.clip(-np.einsum("rd,rd->r", normals, dirs_world),
                                                   0, None))
        if on_object.any():
            base = self._colors.lookup(hits.triangle[on_object], hits.barycentric[on_object])
            rgb[on_object] = base * lam[on_object, None]
        if on_table.any():
            points = origin + dirs_world[on_table] * hits.t[on_table, None]
            rgb[on_table] = _table_color(points) * lam[on_table, None]
        return rgb, on_object, hits.t


def _table_mesh() -> trimesh.Trimesh:
    h = TABLE_HALF_SIZE
    vertices = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    return trimesh.Trimesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]), process=False)


def _table_color(points: np.ndarray) -> np.ndarray:
    """A faint wood-like grain so the table is not a flat colour."""
    grain = 0.03 * np.sin(points[:, 0] * 40.0 + 2.0 * np.sin(points[:, 1] * 9.0))
    return np.clip(TABLE_COLOR[None, :] + grain[:, None], 0, 1)
