"""The splat kernel of the fast visibility: every point into a small depth buffer per view.

:func:`splat` moves points and cameras to a frame centred on the points and runs one compiled
(numba, float32) kernel, parallel over the views; :class:`FastVisibilityConfig` holds its
settings. :func:`~activehof.geometry.visibility.fast.fast_visibility` and the orientation vote
(:mod:`activehof.geometry.visibility.orientation`) call it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from activehof.geometry.camera import world_to_camera


@dataclass(frozen=True)
class FastVisibilityConfig:
    """Settings of :func:`fast_visibility`; lengths are in units of the point spacing s."""

    pixel: float = 0.6
    """Depth-buffer pixel size at the view's mean depth, in units of s (sets the resolution)."""
    radius: int = 1
    """Splat radius in pixels: each point covers a (2 radius + 1)^2 square of the buffer."""
    depth_tol: float = 1.0
    """Depth tolerance behind the front surface, in units of s."""
    slope: float = 1.0
    """Extra tolerance per unit tan(angle between normal and ray) times the splat half-width:
    a surface seen at a grazing angle recedes across one splat, so its own points lie deeper
    than the splat's minimum depth."""
    max_tol: float = 8.0
    """Upper bound on the total depth tolerance, in units of s."""
    orient: bool = True
    """Cull back faces, with normals oriented by :func:`orient_normals`."""
    orient_confidence: float = 0.5
    """Cull only points whose vote is at least this one-sided (|mean sign| in [0, 1])."""
    max_resolution: int = 256
    """Largest buffer side in pixels (caps memory: side^2 float32 per view and thread)."""


def splat(p: np.ndarray, n: np.ndarray, poses: np.ndarray, window: np.ndarray, spacing: float,
          cfg: FastVisibilityConfig, cull: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's (visible (V, N) bool, cos(normal, ray) (V, N) float32, 0 where hidden).

    p, n: (N, 3) points and normals; poses: (V, 4, 4) camera_to_world; window: normalised image
    bounds (x0, x1, y0, y1), infinite for no border; spacing: the point spacing s in metres;
    cull: (N,) bool, hide the point when its normal faces away from the camera.
    """
    visible = np.empty((len(poses), len(p)), dtype=np.bool_)
    cos = np.empty((len(poses), len(p)), dtype=np.float32)
    f32 = np.float32
    # The kernel is float32: move points and cameras to a frame centred on the points first,
    # so that a scene far from the world origin is seen as exactly as one at the origin.
    origin = p.mean(axis=0)
    p = p - origin
    poses = poses.copy()
    poses[:, :3, 3] -= origin
    _splat_kernel(np.ascontiguousarray(p.T, f32), np.ascontiguousarray(n.T, f32), cull,
                  np.ascontiguousarray(world_to_camera(poses)[:, :3], f32),
                  np.ascontiguousarray(poses[:, :3, 3], f32), window, spacing, cfg.pixel,
                  cfg.radius, cfg.depth_tol, cfg.slope, cfg.max_tol, cfg.max_resolution,
                  visible, cos)
    return visible, cos


_FAR = np.float32(np.finfo(np.float32).max)


# No fast-math: with reassociation a sum (the mean depth) depends on the CPU's vector width and
# approximate reciprocals on its instruction set, so a point's pixel, and a choice, could follow
# the machine (issue 31). Strict IEEE float32 ran as fast here (benchmarks/visibility.py --quick:
# 56-65 ms against 60-70 ms with fast-math, 8192 points x 256 views).
@numba.njit(parallel=True, cache=True)
def _splat_kernel(p: np.ndarray, n: np.ndarray, cull: np.ndarray, w2c: np.ndarray,
                  centres: np.ndarray, window: np.ndarray, spacing: float, pixel: float,
                  radius: int, depth_tol: float, slope: float, max_tol: float,
                  max_resolution: int, visible: np.ndarray, cos: np.ndarray) -> None:
    """Fill visible (V, N) and cos(normal, ray) (V, N; 0 where not visible), one view per task.

    p, n: (3, N) float32; cull: (N,) bool, hide the point when its normal faces away from the
    camera; w2c: (V, 3, 4) float32; centres: (V, 3) float32; window: normalised image bounds
    (x0, x1, y0, y1).

    The loops are kept simple and branch-free where they can be, so that LLVM vectorises them;
    only the scatter-min and the gather are scalar.
    """
    f32 = np.float32
    n_points = p.shape[1]
    px, py, pz, nx, ny, nz = p[0], p[1], p[2], n[0], n[1], n[2]
    slope_width = f32(slope * (radius + 0.5) * pixel)
    d_tol, m_tol, s = f32(depth_tol), f32(max_tol), f32(spacing)
    x0, x1, y0, y1 = f32(window[0]), f32(window[1]), f32(window[2]), f32(window[3])
    eps, inf, one = f32(1e-9), f32(np.inf), f32(1.0)
    for v in numba.prange(len(w2c)):
        r00, r01, r02, r03 = w2c[v, 0, 0], w2c[v, 0, 1], w2c[v, 0, 2], w2c[v, 0, 3]
        r10, r11, r12, r13 = w2c[v, 1, 0], w2c[v, 1, 1], w2c[v, 1, 2], w2c[v, 1, 3]
        r20, r21, r22, r23 = w2c[v, 2, 0], w2c[v, 2, 1], w2c[v, 2, 2], w2c[v, 2, 3]
        xs = np.empty(n_points, np.float32)
        ys = np.empty(n_points, np.float32)
        depth = np.empty(n_points, np.float32)
        # 1. project
        for i in range(n_points):
            z = r20 * px[i] + r21 * py[i] + r22 * pz[i] + r23
            inv = one / max(z, eps)
            xs[i] = (r00 * px[i] + r01 * py[i] + r02 * pz[i] + r03) * inv
            ys[i] = (r10 * px[i] + r11 * py[i] + r12 * pz[i] + r13) * inv
            depth[i] = z
        # 2. points behind the camera or outside the image get depth inf: they neither see
        # nor occlude, and the buffer covers only the points' extent inside the image
        x_lo, x_hi, y_lo, y_hi = inf, -inf, inf, -inf
        depth_sum, count = f32(0.0), f32(0.0)
        for i in range(n_points):
            xn, yn, z = xs[i], ys[i], depth[i]
            ok = (z > eps) & (xn >= x0) & (xn < x1) & (yn >= y0) & (yn < y1)
            depth[i] = z if ok else inf
            x_lo = xn if ok & (xn < x_lo) else x_lo
            x_hi = xn if ok & (xn > x_hi) else x_hi
            y_lo = yn if ok & (yn < y_lo) else y_lo
            y_hi = yn if ok & (yn > y_hi) else y_hi
            depth_sum += z if ok else f32(0.0)
            count += one if ok else f32(0.0)
        if count == 0:
            visible[v] = False
            cos[v] = 0.0
            continue
        # 3. `pixel` spacings per pixel at the mean depth, at most max_resolution pixels
        # across, and a border of `radius` pixels for the min filter; scatter-min the depths
        # (float() and int() below are the promotions numba makes anyway, written out)
        extent = max(float(x_hi - x_lo), float(y_hi - y_lo), 1e-9)
        scale = max(float(depth_sum / count), 1e-9) / (pixel * spacing)
        side = int(min(extent * scale + 1.0, max_resolution))
        scale32 = f32(min(scale, (side - 1e-3) / extent))
        padded = side + 2 * radius
        buffer = np.full(padded * padded, _FAR, np.float32)
        pix = np.empty(n_points, np.int32)
        for i in range(n_points):
            u = min(max(int(np.int32((xs[i] - x_lo) * scale32)), 0), side - 1)
            w = min(max(int(np.int32((ys[i] - y_lo) * scale32)), 0), side - 1)
            pix[i] = (w + radius) * padded + u + radius
        for i in range(n_points):
            buffer[pix[i]] = min(buffer[pix[i]], depth[i])
        # 4. a 3x3 min filter `radius` times = splatting each point as a (2 radius + 1)^2
        # square; whole-row array expressions, which numba vectorises
        grid = buffer.reshape(padded, padded)
        for _ in range(radius):
            rows = grid.copy()
            rows[:, 1:-1] = np.minimum(np.minimum(grid[:, :-2], grid[:, 1:-1]), grid[:, 2:])
            grid[1:-1] = np.minimum(np.minimum(rows[:-2], rows[1:-1]), rows[2:])
        front = xs
        for i in range(n_points):
            front[i] = buffer[pix[i]]
        # 5. depth test with a tolerance that grows with tan(angle between normal and ray):
        # a surface seen at a grazing angle recedes by half the splat * tan across one splat
        c0, c1, c2 = centres[v, 0], centres[v, 1], centres[v, 2]
        vis_v, cos_v = visible[v], cos[v]
        for i in range(n_points):
            dx, dy, dz = px[i] - c0, py[i] - c1, pz[i] - c2
            c = -(nx[i] * dx + ny[i] * dy + nz[i] * dz) / np.sqrt(dx * dx + dy * dy + dz * dz)
            a = min(max(abs(c), f32(1e-3)), one)
            tol = min(d_tol + slope_width * np.sqrt(one - a * a) / a, m_tol)
            seen = (depth[i] <= front[i] + tol * s) & ~(cull[i] & (c < 0))
            vis_v[i] = seen
            cos_v[i] = c if seen else f32(0.0)
