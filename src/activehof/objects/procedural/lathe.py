"""Solids of revolution about z from a 2D profile in (r, z): vessels (shells) and solids.

A vessel (mug, cup, bowl) is the profile curve from the axis along the base and up the wall to
the rim, thickened by the wall thickness: the polyline distance minus half the thickness, so
the wall is equally thick everywhere and the rim comes out round. A solid (bottle, can) is a
closed polygon over r >= 0. Both are sampled on a fine (r, z) table and revolved.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from activehof.objects.procedural import sdf


def wall_profile(radius: Callable[[np.ndarray], np.ndarray], height: float, fillet: float,
                 z0: float = 0.0, samples: int = 48) -> np.ndarray:
    """The profile (M, 2) of a vessel: from the axis at ``z0`` out along the base, round a
    corner of radius ``fillet`` and up the wall ``r = radius(z)`` to the rim at ``height``."""
    r0 = float(radius(np.array(z0 + fillet)))
    base = np.stack([np.linspace(0.0, r0 - fillet, 6), np.full(6, z0)], -1)
    angle = np.linspace(-np.pi / 2, 0.0, 8)[1:]
    corner = np.stack([r0 - fillet + fillet * np.cos(angle), z0 + fillet + fillet * np.sin(angle)],
                      -1)
    z = np.linspace(z0 + fillet, height, samples)[1:]
    wall = np.stack([radius(z), z], -1)
    return np.concatenate([base, corner, wall])


def shell_table(profile: np.ndarray, thickness: float, step: float) -> sdf.Table2D:
    """(r, z) table of the SDF of ``profile`` (M, 2) thickened to ``thickness``."""
    margin = thickness + 4 * step
    lo = (-step, profile[:, 1].min() - margin)
    hi = (profile[:, 0].max() + margin, profile[:, 1].max() + margin)
    return sdf.Table2D(lambda r, z: sdf.polyline_distance(r, z, profile) - thickness / 2,
                       lo, hi, step)


def solid_table(outline: np.ndarray, step: float) -> sdf.Table2D:
    """(r, z) table of the solid bounded by ``outline`` (M, 2), r >= 0, from the axis at the
    bottom round to the axis at the top (closed across the axis)."""
    # close the polygon beyond the axis so that points on the axis are not on an edge
    poly = np.concatenate([[[-4 * step, outline[0, 1]]], outline, [[-4 * step, outline[-1, 1]]]])
    lo = (-step, outline[:, 1].min() - 4 * step)
    hi = (outline[:, 0].max() + 4 * step, outline[:, 1].max() + 4 * step)
    return sdf.Table2D(lambda r, z: sdf.polygon_sdf(r, z, poly), lo, hi, step)


def profile_area(profile: np.ndarray) -> float:
    """Area (m^2) of the surface swept by revolving the polyline ``profile`` (M, 2) about z."""
    seg = np.diff(profile, axis=0)
    mid_r = 0.5 * (profile[1:, 0] + profile[:-1, 0])
    return float(np.sum(2 * np.pi * np.abs(mid_r) * np.hypot(seg[:, 0], seg[:, 1])))


def vessel_voxel(profile: np.ndarray, wall: float, extra_area: float = 0.0,
                 faces: int = 24000) -> tuple[float, float]:
    """Voxel size for a shell of ``profile`` (inside and outside, plus ``extra_area``) near
    ``faces`` triangles, and the wall thickness grown to at least 2.2 voxels (a thinner wall
    breaks into holes). Returns (voxel, wall) in metres."""
    voxel = sdf.voxel_for_faces(2 * profile_area(profile) + extra_area, faces)
    return voxel, max(wall, 2.2 * voxel)
