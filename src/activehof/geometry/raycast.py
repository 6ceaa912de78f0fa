"""Ray casting against a triangle mesh with Intel Embree (the `embreex` binding).

Build the :class:`MeshRaycaster` once per mesh and cast many rays per call: the scene's BVH is
the expensive part. Embree through embreex was measured faster here than Open3D's
RaycastingScene (1.7 vs 2.3 ms for 16k rays on a 16k-face scan) and installs with pip alone.

Embree finds *which* triangle each ray hits; the hit itself (distance, barycentrics) is then
recomputed in float64 from that triangle. Embree works in float32 with a code path chosen by the
CPU (AVX2, AVX-512), so its distances differ between machines by a float32 ulp, and a depth
image, a carved voxel or a planner's choice downstream followed that ulp (the golden planning
episodes differed between an Intel and an AMD machine, issue 31). The float64 hit on the same
triangle agrees across machines to ~1e-16 (``benchmarks/determinism.py`` measures both).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numba
import numpy as np
import trimesh
from numpy.typing import NDArray


def _embree() -> tuple[ModuleType, Any]:
    """embreex's scene module and its TriangleMesh class (embreex has no type information)."""
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as exc:
        raise ImportError(f"the Embree ray caster could not be loaded ({exc}); install it with "
                          "`pip install embreex`") from exc
    return rtcore_scene, TriangleMesh


@dataclass
class RayHits:
    """Result of casting R rays. Missed rays have t = inf and triangle = -1."""

    t: np.ndarray
    """(R,) distance along each (unit) ray direction, inf for a miss."""
    triangle: np.ndarray
    """(R,) int64 index of the hit face, -1 for a miss."""
    barycentric: np.ndarray
    """(R, 3) barycentric coordinates of the hit in its face (w0, w1, w2)."""
    normal: np.ndarray
    """(R, 3) unit geometric normal of the hit face (as stored, not flipped to the ray)."""

    @property
    def hit(self) -> NDArray[np.bool_]:
        return self.triangle >= 0


class MeshRaycaster:
    """A ray-casting scene for one triangle mesh."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        rtcore_scene, triangle_mesh = _embree()
        self.mesh = mesh
        # Embree works in float32: rays are cast in a frame centred on the mesh, so that an
        # object far from the world origin (1 km: float32 steps of 0.06 mm) is hit as exactly
        # as one at the origin. Hit distances and barycentrics do not depend on the frame.
        self._offset = np.asarray(mesh.bounds, dtype=np.float64).mean(axis=0)
        self._scene = rtcore_scene.EmbreeScene()
        local = np.asarray(mesh.vertices, np.float64) - self._offset
        # Indexed (vertices + faces): the same float32 corners as a triangle soup, built in
        # about half the time (20-26 against 45 ms for 20k faces), which a belief rebuilt after
        # every image pays each step.
        triangle_mesh(self._scene, np.ascontiguousarray(local, np.float32),
                      np.ascontiguousarray(mesh.faces, np.int32))
        corners = local[mesh.faces]
        self._face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
        self._corner0 = corners[:, 0]
        self._edge1, self._edge2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]

    def _run(self, local: np.ndarray, directions: np.ndarray, output: int
             ) -> dict[str, np.ndarray]:
        """Embree's raw result for rays from ``local`` (R, 3) origins in the mesh-centred frame:
        with output=1 float32 "u", "v", "tfar", "Ng" and int32 "primID", "geomID" arrays, one
        entry per ray."""
        o = np.ascontiguousarray(local, np.float32)
        d = np.ascontiguousarray(np.asarray(directions, np.float32).reshape(-1, 3))
        result: dict[str, np.ndarray] = self._scene.run(o, d, output=output)
        return result

    def _hits(self, origins: np.ndarray, directions: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(triangle (R,) int64, -1 for a miss; t, u, v (R,) float64): Embree's triangles with
        the hit recomputed in float64 on each (see the module docstring)."""
        local = np.asarray(origins, np.float64).reshape(-1, 3) - self._offset
        out = self._run(local, directions, output=1)
        tri = out["primID"].astype(np.int64)
        tri[tri < 0] = -1
        t = np.full(len(tri), np.inf)
        u, v = out["u"].astype(np.float64), out["v"].astype(np.float64)
        _refine_hits(tri, np.ascontiguousarray(local),
                     np.ascontiguousarray(np.asarray(directions, np.float64).reshape(-1, 3)),
                     self._corner0, self._edge1, self._edge2, out["tfar"], t, u, v)
        return tri, t, u, v

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> RayHits:
        """Cast rays (R, 3) origins along (R, 3) unit directions; returns the first hits."""
        tri, t, u, v = self._hits(origins, directions)
        miss = tri < 0
        bary = np.stack([1.0 - u - v, u, v], axis=1)
        normal = np.zeros((len(tri), 3))
        normal[~miss] = self._face_normals[tri[~miss]]
        return RayHits(t=t, triangle=tri, barycentric=bary, normal=normal)

    def first_hit_distance(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(R,) distance to the first hit (inf for a miss); cheaper than :meth:`cast`."""
        return self._hits(origins, directions)[1]


# Compiled without fast-math on purpose: every operation is IEEE float64 in a fixed order, so
# the hit is the same on every CPU (the same sums in numpy, with its fancy indexing, took 1.3x
# the ray casting itself on 2M rays). Serial: a parallel numba kernel starts GNU OpenMP, after
# which forking the process pools of data build and the experiments aborts; one pass is a few
# percent of the ray casting anyway.
@numba.njit(cache=True)
def _refine_hits(tri: np.ndarray, o: np.ndarray, d: np.ndarray, corner0: np.ndarray,
                 edge1: np.ndarray, edge2: np.ndarray, tfar: np.ndarray, t: np.ndarray,
                 u: np.ndarray, v: np.ndarray) -> None:
    """The float64 hit (t, u, v) of each ray on the triangle Embree found (Moller-Trumbore);
    misses (tri < 0) are left as given, a (numerically) degenerate face keeps Embree's t."""
    for r in range(len(tri)):
        f = tri[r]
        if f < 0:
            continue
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        ax, ay, az = edge1[f, 0], edge1[f, 1], edge1[f, 2]
        bx, by, bz = edge2[f, 0], edge2[f, 1], edge2[f, 2]
        sx, sy, sz = o[r, 0] - corner0[f, 0], o[r, 1] - corner0[f, 1], o[r, 2] - corner0[f, 2]
        px, py, pz = dy * bz - dz * by, dz * bx - dx * bz, dx * by - dy * bx
        qx, qy, qz = sy * az - sz * ay, sz * ax - sx * az, sx * ay - sy * ax
        det = ax * px + ay * py + az * pz
        if abs(det) <= 1e-300:
            t[r] = tfar[r]
            continue
        t[r] = (bx * qx + by * qy + bz * qz) / det
        u[r] = (sx * px + sy * py + sz * pz) / det
        v[r] = (dx * qx + dy * qy + dz * qz) / det
