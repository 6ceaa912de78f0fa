"""Honest ground-truth coverage: the fraction of the object's externally visible surface seen.

Surface points are sampled uniformly by area on the true mesh. A point is *externally visible*
when at least one view of a dense reference set on W (512 Fibonacci views by default) sees it by
exact ray casting; points no camera of W can see (the base on the table, deep concavities) are
left out, as the paper's problem statement assumes. The coverage of a set of views is the
fraction of the externally visible points that at least one of them sees (exact ray casting,
inside the image).

Shapes: N sampled points, E externally visible ones, V views.
"""

from __future__ import annotations

import numpy as np
import trimesh

from activehof.geometry.camera import Intrinsics
from activehof.geometry.raycast import MeshRaycaster
from activehof.geometry.viewspace import ViewSpace
from activehof.geometry.visibility import exact_visibility
from activehof.objects.mesh import sample_surface
from activehof.planning.base import check_candidates


class GroundTruth:
    """True surface coverage of views of one mesh seen from one view space."""

    def __init__(self, mesh: trimesh.Trimesh, viewspace: ViewSpace, intrinsics: Intrinsics,
                 n_points: int = 8192, n_reference: int = 512, seed: int = 0):
        if n_points < 1 or n_reference < 1:
            raise ValueError(f"need n_points >= 1 and n_reference >= 1, got {n_points}, "
                             f"{n_reference}")
        self.mesh, self.viewspace, self.intrinsics = mesh, viewspace, intrinsics
        self.raycaster = MeshRaycaster(mesh)
        self.all_points, _ = sample_surface(mesh, n_points, seed=seed)
        reference = viewspace.poses(viewspace.fibonacci(n_reference))
        seen = exact_visibility(self.raycaster, self.all_points, reference, intrinsics).any(0)
        if not seen.any():
            raise ValueError("no surface point of the mesh is visible from the view space: the "
                             "object lies outside W's cameras' views (check the view-space "
                             "centre and radius)")
        self.external = seen
        """(N,) bool: the sampled point is visible from some reference view."""
        self.points = self.all_points[seen]
        """(E, 3) externally visible surface points: what coverage is measured on."""

    @property
    def external_fraction(self) -> float:
        """Share of the sampled surface that is externally visible from W."""
        return float(self.external.mean())

    def visibility(self, camera_to_world: np.ndarray) -> np.ndarray:
        """(V, E) bool: exact visibility of the externally visible points from poses (V, 4, 4)."""
        poses = np.asarray(camera_to_world, dtype=np.float64).reshape(-1, 4, 4)
        return exact_visibility(self.raycaster, self.points, poses, self.intrinsics)

    def coverage(self, camera_to_world: np.ndarray) -> float:
        """Fraction in [0, 1] of externally visible points seen by at least one pose (V, 4, 4)."""
        return float(self.visibility(camera_to_world).any(axis=0).mean())

    def coverage_curve(self, camera_to_world: np.ndarray) -> np.ndarray:
        """(V,) coverage after the first 1, 2, ..., V poses."""
        vis = self.visibility(camera_to_world)
        curve: np.ndarray = np.logical_or.accumulate(vis, axis=0).mean(axis=1)
        return curve

    def max_coverage(self, candidates: np.ndarray, first: np.ndarray | None = None) -> float:
        """Coverage of all candidate poses (n, 4, 4) together (plus ``first``): the most any
        planner restricted to them can reach."""
        poses = check_candidates(candidates)
        if first is not None:
            poses = np.concatenate([np.asarray(first, float).reshape(1, 4, 4), poses])
        return self.coverage(poses)
