"""Appearance for procedural objects: colour palettes and surface patterns as vertex colours.

Procedural meshes come from marching cubes and have no UVs, so every pattern is a function of
the vertex position (and normal) in the object frame: solid colours with a faint mottle,
two-tone splits, stripes, 3D value noise, and logos (simple shapes) stamped by projection onto a
plane. Colours are floats in [0, 1] until :func:`to_rgba8` packs them for ``ColorVisuals``.
Every random choice comes from the ``numpy.random.Generator`` passed in, so a seed fixes the
look.
"""

from __future__ import annotations

import colorsys

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import map_coordinates

PATTERNS = ("solid", "two_tone", "stripes", "noise", "logo")
LOGO_SHAPES = ("circle", "ring", "star", "triangle", "square", "chevron", "swoosh")

# (hue range in degrees, saturation range, value range) per colour family.
FAMILIES: dict[str, list[tuple[tuple[float, float], tuple[float, float], tuple[float, float]]]] = {
    "bright": [((0, 360), (0.55, 0.95), (0.55, 0.95))],
    "pastel": [((0, 360), (0.15, 0.4), (0.8, 0.97))],
    "dark": [((0, 360), (0.3, 0.8), (0.12, 0.35))],
    "neutral": [((0, 360), (0.0, 0.08), (0.15, 0.95)), ((30, 50), (0.05, 0.2), (0.75, 0.95))],
    "leather": [((15, 35), (0.45, 0.85), (0.18, 0.6)), ((0, 10), (0.5, 0.8), (0.2, 0.4)),
                ((0, 360), (0.0, 0.1), (0.05, 0.18))],
    "sole": [((0, 360), (0.0, 0.05), (0.85, 0.97)), ((28, 38), (0.45, 0.7), (0.45, 0.7)),
             ((0, 360), (0.0, 0.05), (0.06, 0.2)), ((20, 30), (0.5, 0.8), (0.15, 0.3))],
    "glass": [((0, 360), (0.05, 0.35), (0.75, 0.95)), ((90, 160), (0.3, 0.7), (0.3, 0.6)),
              ((20, 40), (0.6, 0.9), (0.3, 0.55))],
    "metal": [((0, 360), (0.0, 0.06), (0.55, 0.85)), ((40, 50), (0.4, 0.6), (0.6, 0.85))],
    "cardboard": [((25, 38), (0.35, 0.6), (0.5, 0.8)), ((0, 360), (0.0, 0.05), (0.85, 0.97))],
}


def random_color(rng: np.random.Generator, family: str = "bright") -> np.ndarray:
    """One RGB colour (3,) in [0, 1] drawn from a named family in :data:`FAMILIES`."""
    if family not in FAMILIES:
        raise ValueError(f"unknown colour family {family!r}; use one of {sorted(FAMILIES)}")
    ranges = FAMILIES[family]
    (h0, h1), (s0, s1), (v0, v1) = ranges[rng.integers(len(ranges))]
    h, s, v = rng.uniform(h0, h1), rng.uniform(s0, s1), rng.uniform(v0, v1)
    return np.array(colorsys.hsv_to_rgb((h % 360.0) / 360.0, s, v))


def contrasting_color(rng: np.random.Generator, base: np.ndarray) -> np.ndarray:
    """A colour that stands out against ``base`` (3,): darker/lighter or another hue."""
    for _ in range(16):
        c = random_color(rng, rng.choice(["bright", "neutral", "dark", "pastel"]))
        if np.abs(c - base).sum() > 0.6:
            return c
    return 1.0 - base


def value_noise(points: np.ndarray, scale: float, rng: np.random.Generator,
                octaves: int = 3) -> np.ndarray:
    """Smooth 3D value noise in [0, 1] at ``points`` (N, 3); ``scale`` is the feature size (m)."""
    points = np.asarray(points, float)
    lo = points.min(0)
    out = np.zeros(len(points))
    weight, total = 1.0, 0.0
    for octave in range(octaves):
        cell = scale / 2**octave
        coords = ((points - lo) / cell).T
        shape = np.ceil(coords.max(1)).astype(int) + 2
        lattice = rng.random(tuple(shape))
        out += weight * map_coordinates(lattice, coords, order=3, mode="nearest")
        total += weight
        weight *= 0.5
    out /= total
    # cubic interpolation of uniform noise concentrates around 0.5: stretch it back to [0, 1]
    return np.clip((out - 0.5) * 2.5 + 0.5, 0.0, 1.0)


def logo_mask(uv: np.ndarray, shape: str) -> np.ndarray:
    """Which 2D points ``uv`` (N, 2), in logo units (the logo spans [-1, 1]^2), are inside."""
    u, v = uv[:, 0], uv[:, 1]
    r = np.hypot(u, v)
    if shape == "circle":
        return r < 1.0
    if shape == "ring":
        return (r < 1.0) & (r > 0.6)
    if shape == "square":
        return (np.abs(u) < 0.85) & (np.abs(v) < 0.85)
    if shape == "triangle":
        return (v > -0.75) & (v < 1.0 - 1.75 * np.abs(u) * 1.15)
    if shape == "star":
        angle = np.arctan2(v, u) + np.pi / 2
        spike = np.abs(((angle / (2 * np.pi / 5)) % 1.0) - 0.5) * 2  # 0 at a point, 1 between
        return r < 1.0 - 0.55 * spike
    if shape == "chevron":
        return np.abs(v - (0.9 * np.abs(u) - 0.45)) < 0.3
    if shape == "swoosh":  # a crescent sweeping up towards +u
        centre = np.hypot(u + 0.2, v - 1.5)
        return (centre > 1.5) & (centre < 2.1) & (np.abs(u) < 1.0) & (v < 0.6 + 0.6 * u)
    raise ValueError(f"unknown logo shape {shape!r}; use one of {LOGO_SHAPES}")


def stamp_logo(points: np.ndarray, normals: np.ndarray, center: np.ndarray, u_axis: ArrayLike,
               facing: ArrayLike, size: float, shape: str) -> np.ndarray:
    """Mask (N,) of vertices covered by a logo projected along ``facing`` onto a plane.

    points/normals: (N, 3). ``center`` (3,) is the logo's middle, ``u_axis`` (3,) its
    horizontal direction and ``facing`` (3,) the outward direction it is projected along
    (only surfaces facing that way get it); ``size`` is its half width in metres.
    """
    face = np.asarray(facing, float) / np.linalg.norm(facing)
    u_dir = np.asarray(u_axis, float)
    u_dir = u_dir - face * (u_dir @ face)
    u_dir /= np.linalg.norm(u_dir)
    v_dir = np.cross(face, u_dir)
    rel = np.asarray(points, float) - center
    uv = np.stack([rel @ u_dir, rel @ v_dir], -1) / size
    return logo_mask(uv, shape) & (np.asarray(normals) @ face > 0.35)


def paint(points: np.ndarray, base: np.ndarray, rng: np.random.Generator, pattern: str,
          second: np.ndarray | None = None, scale: float = 0.05) -> np.ndarray:
    """Colours (N, 3) for ``points`` (N, 3) in one of :data:`PATTERNS` (logos excepted).

    ``base`` and ``second`` are RGB (3,); ``second`` defaults to a contrasting colour.
    ``scale`` (m) sets the stripe period and noise feature size. "logo" paints the base here;
    stamp the logo itself with :func:`stamp_logo` where the object has a place for it.
    """
    points = np.asarray(points, float)
    second = contrasting_color(rng, base) if second is None else second
    mottle = (value_noise(points, scale * 0.3, rng, octaves=2) - 0.5) * 0.06
    if pattern in ("solid", "logo"):
        mix = np.zeros(len(points))
    elif pattern == "two_tone":
        direction = rng.normal(size=3) * [0.3, 0.3, 1.0]
        direction /= np.linalg.norm(direction)
        proj = points @ direction
        cut = np.quantile(proj, rng.uniform(0.3, 0.7))
        mix = (proj > cut).astype(float)
    elif pattern == "stripes":
        direction = rng.normal(size=3) * ([0.2, 0.2, 1.0] if rng.random() < 0.6 else 1.0)
        direction /= np.linalg.norm(direction)
        period = scale * rng.uniform(0.25, 0.6)
        phase = (points @ direction) / period + rng.random()
        mix = ((phase % 1.0) < rng.uniform(0.3, 0.55)).astype(float)
    elif pattern == "noise":
        n = value_noise(points, scale * rng.uniform(0.3, 0.8), rng)
        mix = np.clip((n - 0.5) * rng.uniform(2.0, 6.0) + 0.5, 0.0, 1.0)
    else:
        raise ValueError(f"unknown pattern {pattern!r}; use one of {PATTERNS}")
    colors = base * (1 - mix[:, None]) + second * mix[:, None]
    return np.clip(colors + mottle[:, None], 0.0, 1.0)


def to_rgba8(colors: np.ndarray) -> np.ndarray:
    """RGB floats (N, 3) in [0, 1] to opaque uint8 RGBA (N, 4) for ``ColorVisuals``."""
    rgb = np.clip(np.round(np.asarray(colors, float) * 255), 0, 255).astype(np.uint8)
    return np.concatenate([rgb, np.full((len(rgb), 1), 255, np.uint8)], axis=1)


def decorate(points: np.ndarray, normals: np.ndarray, rng: np.random.Generator,
             base: np.ndarray, pattern: str, scale: float, logo_center: np.ndarray,
             logo_facing: np.ndarray, logo_size: float) -> np.ndarray:
    """:func:`paint` a body, then for ``pattern="logo"`` stamp a random logo shape on it.

    points/normals: (N, 3); the logo sits at ``logo_center`` (3,) facing ``logo_facing`` (3,),
    upright (its v axis along +z), ``logo_size`` metres in half width. Returns (N, 3) colours.
    """
    second = contrasting_color(rng, base)
    colors = paint(points, base, rng, pattern, second, scale)
    if pattern == "logo":
        facing = np.asarray(logo_facing, float)
        u_axis = np.cross([0.0, 0.0, 1.0], facing)
        mask = stamp_logo(points, normals, np.asarray(logo_center, float), u_axis, facing,
                          logo_size, str(rng.choice(LOGO_SHAPES)))
        colors[mask] = second
    return colors
