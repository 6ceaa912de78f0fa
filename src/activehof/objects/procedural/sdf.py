"""Signed distance primitives, smooth booleans and marching-cubes extraction.

Every SDF here is a plain function of broadcastable coordinate arrays ``x, y, z`` (negative
inside, metres). The grid is passed as ``x`` (nx, 1, 1), ``y`` (1, ny, 1), ``z`` (1, 1, nz), so a
term that depends on fewer axes (an extrusion's 2D outline, a lofted profile along x) is computed
on its small slice and broadcast only when it meets the other axes; the same functions evaluate
(N,) point arrays for labelling mesh vertices. Values away from the surface are bounds rather
than exact distances (scaled ellipses, bent slabs): marching cubes needs the sign and a smooth
function near the zero level, not a true metric far from it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh
from scipy.ndimage import map_coordinates
from skimage.measure import marching_cubes

SDF = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


# ---- booleans -------------------------------------------------------------------------------

def smooth_union(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two SDFs; ``k`` (m) is the blend radius (0 = sharp)."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def smooth_subtract(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """``a`` minus ``b`` with a fillet of radius ``k`` along the cut edge."""
    return -smooth_union(-a, b, k)


def smooth_intersect(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Smooth maximum: the common part of ``a`` and ``b`` with rounded edges."""
    return -smooth_union(-a, -b, k)


def smoothstep(e0: float, e1: float, t: np.ndarray) -> np.ndarray:
    """Hermite step from 0 at ``e0`` to 1 at ``e1`` (either order)."""
    s = np.clip((t - e0) / (e1 - e0), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


# ---- primitives -----------------------------------------------------------------------------

def capsule(x, y, z, a, b, radius: float) -> np.ndarray:
    """SDF of a capsule: the segment ``a``-``b`` (3,) thickened by ``radius``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    px, py, pz = x - a[0], y - a[1], z - a[2]
    t = np.clip((px * ab[0] + py * ab[1] + pz * ab[2]) / float(ab @ ab), 0.0, 1.0)
    return np.sqrt((px - t * ab[0]) ** 2 + (py - t * ab[1]) ** 2 + (pz - t * ab[2]) ** 2) - radius


def round_cone(x, y, z, a, b, ra: float, rb: float) -> np.ndarray:
    """Exact SDF of a cone with rounded ends: spheres of radius ``ra`` at ``a`` and ``rb`` at ``b``.

    ``a``, ``b`` are (3,) points; with z = 0 and a[2] = b[2] = 0 it is the 2D tapered capsule.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = b - a
    h = float(np.linalg.norm(axis))
    e = axis / h
    px, py, pz = x - a[0], y - a[1], z - a[2]
    along = px * e[0] + py * e[1] + pz * e[2]
    across = np.sqrt(np.maximum(px * px + py * py + pz * pz - along * along, 0.0))
    sb = (ra - rb) / h
    ca = np.sqrt(max(1.0 - sb * sb, 0.0))
    k = -sb * across + ca * along
    return np.where(k < 0, np.sqrt(across**2 + along**2) - ra,
                    np.where(k > ca * h, np.sqrt(across**2 + (along - h) ** 2) - rb,
                             ca * across + sb * along - ra))


def ellipsoid(x, y, z, center, radii) -> np.ndarray:
    """SDF bound of an axis-aligned ellipsoid with semi-axes ``radii`` (3,) at ``center`` (3,).

    The first-order bound k0 (k0 - 1) / k1 (k0 = |p / r|, k1 = |p / r^2|): exact on the
    surface and for spheres, smooth near the zero level, which is what marching cubes needs.
    """
    qx, qy, qz = (x - center[0]) / radii[0], (y - center[1]) / radii[1], (z - center[2]) / radii[2]
    k0 = np.sqrt(qx * qx + qy * qy + qz * qz)
    k1 = np.sqrt((qx / radii[0]) ** 2 + (qy / radii[1]) ** 2 + (qz / radii[2]) ** 2)
    # the bound is 0 / 0 at the centre, the deepest point: give it the depth of a sphere there
    deep = k1 < 1e-12
    return np.where(deep, -float(np.min(radii)), k0 * (k0 - 1.0) / np.where(deep, 1.0, k1))


def tube(x, y, z, centers: np.ndarray, radii: np.ndarray, blend: float = 0.0) -> np.ndarray:
    """A tapered tube along the polyline ``centers`` (M, 3) with radius ``radii`` (M,) at each
    vertex: round cones between consecutive vertices, smoothly joined (``blend``, m)."""
    out = None
    for a, b, ra, rb in zip(centers[:-1], centers[1:], radii[:-1], radii[1:], strict=True):
        piece = round_cone(x, y, z, a, b, float(ra), float(rb))
        out = piece if out is None else smooth_union(out, piece, blend)
    if out is None:
        raise ValueError("a tube needs at least two centre points")
    return out


def rotated(field: SDF, rotation: np.ndarray) -> SDF:
    """``field`` turned by the rotation matrix ``rotation`` (3, 3) about the origin: the
    turned solid's SDF at p is the original's at rotation^T p."""
    r = np.asarray(rotation, float)

    def turned(x, y, z):
        return field(r[0, 0] * x + r[1, 0] * y + r[2, 0] * z,
                     r[0, 1] * x + r[1, 1] * y + r[2, 1] * z,
                     r[0, 2] * x + r[1, 2] * y + r[2, 2] * z)

    return turned


def rounded_box(x, y, z, center, half_size, radius: float) -> np.ndarray:
    """Exact SDF of a box of half extents ``half_size`` (3,) with edges rounded by ``radius``."""
    qx = np.abs(x - center[0]) - (half_size[0] - radius)
    qy = np.abs(y - center[1]) - (half_size[1] - radius)
    qz = np.abs(z - center[2]) - (half_size[2] - radius)
    outside = np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2 + np.maximum(qz, 0) ** 2)
    inside = np.minimum(np.maximum(qx, np.maximum(qy, qz)), 0.0)
    return outside + inside - radius


def extrude(d2: np.ndarray, z: np.ndarray, z0, z1, radius: float = 0.0) -> np.ndarray:
    """SDF of a 2D region (SDF ``d2``) extruded between heights ``z0`` and ``z1``.

    ``z0``/``z1`` may vary over the plane (a bent slab); ``radius`` rounds the edges.
    """
    half = 0.5 * (np.asarray(z1) - np.asarray(z0))
    dz = np.abs(z - 0.5 * (np.asarray(z0) + np.asarray(z1))) - half
    a, b = d2 + radius, dz + radius
    outside = np.sqrt(np.maximum(a, 0) ** 2 + np.maximum(b, 0) ** 2)
    return outside + np.minimum(np.maximum(a, b), 0.0) - radius


# ---- 2D outlines ----------------------------------------------------------------------------

def polygon_sdf(px: np.ndarray, py: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Exact signed distance to a closed polygon ``poly`` (M, 2); negative inside.

    ``px``, ``py`` are broadcastable arrays of query coordinates; the result has their shape.
    """
    px, py = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float))
    dist2 = np.full(px.shape, np.inf)
    inside = np.zeros(px.shape, bool)
    for (ax, ay), (bx, by) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        ex, ey = bx - ax, by - ay
        wx, wy = px - ax, py - ay
        t = np.clip((wx * ex + wy * ey) / max(ex * ex + ey * ey, 1e-30), 0.0, 1.0)
        dist2 = np.minimum(dist2, (wx - t * ex) ** 2 + (wy - t * ey) ** 2)
        # even-odd crossing test of a ray towards +x
        crosses = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = ax + (py - ay) * ex / (by - ay)
        inside ^= crosses & (px < x_at)
    d = np.sqrt(dist2)
    return np.where(inside, -d, d)


def polyline_distance(px: np.ndarray, py: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Unsigned distance to an open polyline ``line`` (M, 2), shape of the broadcast queries."""
    px, py = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float))
    dist2 = np.full(px.shape, np.inf)
    for (ax, ay), (bx, by) in zip(line[:-1], line[1:], strict=True):
        ex, ey = bx - ax, by - ay
        wx, wy = px - ax, py - ay
        t = np.clip((wx * ex + wy * ey) / max(ex * ex + ey * ey, 1e-30), 0.0, 1.0)
        dist2 = np.minimum(dist2, (wx - t * ex) ** 2 + (wy - t * ey) ** 2)
    return np.sqrt(dist2)


class Table2D:
    """A 2D SDF sampled once on a fine grid and read back by bilinear interpolation.

    Revolved profiles are evaluated at every (r, z) of a 3D grid; sampling the exact polygon
    distance on a 2D table first makes that one interpolation per voxel instead of a loop over
    the polygon's edges per voxel.
    """

    def __init__(self, fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 lo: tuple[float, float], hi: tuple[float, float], step: float):
        self.lo = np.asarray(lo, float)
        self.step = float(step)
        n = np.ceil((np.asarray(hi, float) - self.lo) / step).astype(int) + 2
        a = self.lo[0] + step * np.arange(n[0])
        b = self.lo[1] + step * np.arange(n[1])
        self.values = fn(a[:, None], b[None, :])

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a, b = np.broadcast_arrays(a, b)
        coords = np.stack([(a.ravel() - self.lo[0]) / self.step,
                           (b.ravel() - self.lo[1]) / self.step])
        return map_coordinates(self.values, coords, order=1, mode="nearest").reshape(a.shape)


def revolve(table: Table2D, x, y, z, squareness: float = 2.0) -> np.ndarray:
    """A solid of revolution about the z axis from a profile SDF over (r, z).

    ``squareness`` > 2 replaces the circle by a superellipse |x|^p + |y|^p = r^p (a rounded
    square bottle or tin); 2 is an ordinary lathe.
    """
    if squareness == 2.0:
        r = np.sqrt(x * x + y * y)
    else:
        r = (np.abs(x) ** squareness + np.abs(y) ** squareness) ** (1.0 / squareness)
    return table(r, z)


# ---- extraction -----------------------------------------------------------------------------

# Marching cubes gives about this many triangles per square voxel of surface area.
FACES_PER_VOXEL_AREA = 2.8
GRID_PHASE = 0.3819660  # (3 - sqrt 5) / 2, of a voxel


def voxel_for_faces(area: float, faces: int = 24000) -> float:
    """The voxel size (m) at which a surface of ``area`` (m^2) gives about ``faces`` triangles."""
    return float(np.sqrt(FACES_PER_VOXEL_AREA * area / faces))


def grid_axes(lo, hi, voxel: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid coordinates with spacing ``voxel`` covering the box ``lo``-``hi`` (3,), padded by
    two voxels on every side: ``x`` (nx, 1, 1), ``y`` (1, ny, 1), ``z`` (1, 1, nz)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    # an odd fraction of a voxel off the box, so that grid planes miss the flat faces (z = 0,
    # box sides) that shapes put at round numbers: samples exactly on the surface make
    # marching cubes emit degenerate, non-manifold triangles
    start = lo - (2 + GRID_PHASE) * voxel
    axes = [start[i] + voxel * np.arange(int(np.ceil((hi[i] - lo[i]) / voxel)) + 6)
            for i in range(3)]
    return axes[0][:, None, None], axes[1][None, :, None], axes[2][None, None, :]


def mesh_from_sdf(sdf: SDF, lo, hi, voxel: float) -> trimesh.Trimesh:
    """Marching-cubes surface of ``sdf``'s zero level inside the box ``lo``-``hi`` (3,), metres,
    sampled every ``voxel`` metres.

    The box must contain the whole solid: the grid is padded so that the surface is closed.
    Returns a watertight mesh with outward normals (skimage's default "descent" winding is
    outward for a negative-inside field).
    """
    x, y, z = grid_axes(lo, hi, voxel)
    values = np.broadcast_to(sdf(x, y, z), (x.shape[0], y.shape[1], z.shape[2]))
    values = np.array(values, dtype=np.float32)
    # force the padding outside so that a solid touching the box is still closed
    values[[0, -1], :, :] = values[:, [0, -1], :] = values[:, :, [0, -1]] = voxel
    if values.min() >= 0:
        raise ValueError("the shape is empty: its SDF is positive everywhere in its box")
    # a sample (almost) on the surface puts several marching-cubes vertices (almost) on one
    # point; merged, they pinch the surface into non-manifold edges. Keep samples off it.
    eps = np.float32(1e-3 * voxel)
    near = np.abs(values) < eps
    values[near] = np.where(values[near] < 0, -eps, eps)
    verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=(voxel,) * 3)
    verts = verts.astype(np.float64) + [x.ravel()[0], y.ravel()[0], z.ravel()[0]]
    mesh = trimesh.Trimesh(verts, faces, process=True)  # merges duplicates, drops degenerates
    mesh.remove_unreferenced_vertices()
    mesh.metadata.clear()  # trimesh's bookkeeping; the caller writes the object's label
    return mesh


def mesh_of_faces(sdf: SDF, lo, hi, faces: int = 16000) -> tuple[trimesh.Trimesh, float]:
    """:func:`mesh_from_sdf` at the voxel that gives about ``faces`` triangles, found from the
    area of a coarse extraction first (for shapes whose area has no closed form). ``lo``-``hi``
    (3,) only has to contain the solid.

    Returns the mesh and the voxel size (m).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    step = float(np.max(hi - lo)) / 64
    coarse = mesh_from_sdf(sdf, lo, hi, step)
    voxel = voxel_for_faces(float(coarse.area), faces)
    # the fine grid spans only the coarse surface's box (plus three coarse voxels, for thin
    # parts the coarse grid under-samples), so a loose ``lo``-``hi`` costs one coarse pass,
    # not a fine grid of empty space
    tight_lo = np.maximum(lo, coarse.bounds[0] - 3 * step)
    tight_hi = np.minimum(hi, coarse.bounds[1] + 3 * step)
    return mesh_from_sdf(sdf, tight_lo, tight_hi, voxel), voxel


def place_upright(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Translate in place so that min z = 0 and the bounding-box centre is at x = y = 0."""
    lo, hi = mesh.bounds
    # set the vertices directly: trimesh skips transforms within 1e-8 of the identity
    mesh.vertices = mesh.vertices - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]
    return mesh
