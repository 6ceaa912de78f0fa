"""Mugs: a revolved vessel with an open cavity and a handle at +x.

Body profiles: cylinder, tapered (narrower at the rim), barrel (bulging) and conical (flaring
to the rim). The wall (= rim thickness) is the profile curve thickened (``lathe``). The
handle is a tube around a curve in the x-z plane: a loop (half ellipse), a D (squircle) or an
angular one (straight segments), with a round or flattened cross-section, clipped so that it
never enters the cavity. The wide variety adds shallow (5 cm) to deep (18 cm) mugs and mugs
with no handle or a second one at -x.
"""

from __future__ import annotations

import numpy as np

from activehof.objects import textures as tx
from activehof.objects.procedural import lathe, sdf
from activehof.objects.procedural.params import Choice, Range, pick, uniform

PROFILES = ("cylinder", "tapered", "barrel", "conical")
HANDLES = ("loop", "d", "angular")
PARAMS = {
    "profile": Choice(PROFILES, "body profile"),
    "handle": Choice(HANDLES, "handle shape"),
    "height": Range(0.05, 0.18, "height in metres (standard variety: 0.07 to 0.14)"),
    "diameter": Range(0.05, 0.13, "body diameter at mid height in metres (standard: to 0.11)"),
    "wall": Range(0.003, 0.009, "wall and rim thickness in metres (at least ~2 voxels)"),
    "pattern": Choice(tx.PATTERNS, "glaze pattern"),
    "handles": Choice(("none", "one", "two"), "how many handles (standard variety: one; wide: "
                      "drawn, the second at -x)"),
}
HANDLE_COUNTS = {"none": 0, "one": 1, "two": 2}


def body_radius(profile: str, radius: float, height: float):
    """r(z) of the outer body: a function of z arrays, ``radius`` at mid height."""
    shapes = {"cylinder": lambda t: np.ones_like(t),
              "tapered": lambda t: 1.08 - 0.16 * t,
              "barrel": lambda t: 0.86 + 0.16 * np.sin(np.pi * t),
              "conical": lambda t: 0.8 + 0.4 * t}
    shape = shapes[profile]
    return lambda z: radius * shape(np.clip(np.asarray(z) / height, 0.0, 1.0))


def handle_curve(style: str, x_top: float, x_bottom: float, z_top: float, z_bottom: float,
                 reach: float) -> np.ndarray:
    """The handle's centre line (M, 2) in (x, z), from the top attachment to the bottom one."""
    theta = np.linspace(0.0, np.pi, 33)
    x_base = x_top + (x_bottom - x_top) * theta / np.pi
    zm, hh = 0.5 * (z_top + z_bottom), 0.5 * (z_top - z_bottom)
    if style == "loop":
        return np.stack([x_base + reach * np.sin(theta), zm + hh * np.cos(theta)], -1)
    if style == "d":  # a squircle half: flat top, straight outer side, flat bottom
        s, c = np.sin(theta), np.cos(theta)
        return np.stack([x_base + reach * np.abs(s) ** 0.35,
                         zm + hh * np.sign(c) * np.abs(c) ** 0.35], -1)
    if style == "angular":
        return np.array([[x_top, z_top], [x_top + reach, z_top + 0.1 * hh],
                         [x_top + 0.85 * reach, z_bottom + 0.2 * hh], [x_bottom, z_bottom]])
    raise ValueError(f"unknown handle {style!r}; use one of {HANDLES}")


def handle_sdf(curve: np.ndarray, radius: float, flatten: float):
    """SDF of a tube around ``curve`` (x, z) at y = 0; ``flatten`` >= 1 widens it along y."""
    def field(x, y, z):
        d = sdf.polyline_distance(x, z, curve)
        return np.sqrt(d * d + (y / flatten) ** 2) - radius
    return field


# (height range, largest diameter at height h) per variety
HEIGHTS = {False: (0.07, 0.14), True: (0.05, 0.18)}


def _largest_diameter(height: float, wide: bool) -> float:
    return min(0.13, 0.6 * height + 0.05) if wide else min(0.11, 0.55 * height + 0.045)


def build(rng: np.random.Generator, given: dict, wide: bool = False) -> tuple:
    """A mug mesh, its vertex colours (V, 3) in [0, 1] and its metadata."""
    profile = pick(rng, PROFILES, given, "profile")
    handle = pick(rng, HANDLES, given, "handle")
    height = uniform(rng, *HEIGHTS[wide], given, "height")
    diameter = uniform(rng, 0.05 if wide else 0.06, _largest_diameter(height, wide), given,
                       "diameter")
    wall = uniform(rng, 0.004, 0.007, given, "wall")
    pattern = pick(rng, tx.PATTERNS, given, "pattern")
    tube = float(rng.uniform(0.0045, 0.0075))
    flatten = float(rng.uniform(1.0, 1.8))
    reach = float(rng.uniform(0.022, 0.034)) * (height / 0.1) ** 0.5

    radius = body_radius(profile, diameter / 2, height)
    outline = lathe.wall_profile(radius, height, fillet=0.08 * diameter)
    voxel, wall = lathe.vessel_voxel(outline, wall, extra_area=2 * np.pi * tube * 2.5 * height)
    body = lathe.shell_table(outline, wall, voxel / 3)
    z_top, z_bottom = height * rng.uniform(0.72, 0.84), height * rng.uniform(0.18, 0.3)
    curve = handle_curve(handle, float(radius(z_top)), float(radius(z_bottom)), z_top, z_bottom,
                         reach)
    # a second handle at -x (a soup mug) or none (a beaker); drawn only in the wide variety
    handles = int(rng.choice([0, 1, 1, 2])) if wide else 1
    handles = HANDLE_COUNTS[given["handles"]] if "handles" in given else handles
    one = handle_sdf(curve, tube, flatten)

    def grip(x, y, z):
        return one(x, y, z) if handles < 2 else np.minimum(one(x, y, z), one(-x, y, z))

    def inside(x, y, z):  # the open cavity (and everything above the base inside the wall)
        return np.maximum(np.sqrt(x * x + y * y) - radius(z) + 0.5 * wall, 0.5 * wall - z)

    def field(x, y, z):
        cup = sdf.revolve(body, x, y, z)
        if handles == 0:
            return cup
        return sdf.smooth_union(cup, np.maximum(grip(x, y, z), -inside(x, y, z)), 0.004)

    r_max = float(np.max(radius(np.linspace(0, height, 32))))
    # the bounds as the standard variety always had them, grown for a second handle
    x_hi = r_max + reach + 2 * tube + wall if handles else r_max + wall
    x_lo = -x_hi if handles == 2 else -r_max - wall
    lo = np.array([x_lo, -r_max - wall, -wall])
    hi = np.array([x_hi, r_max + wall, height + wall])
    mesh = sdf.mesh_from_sdf(field, lo, hi, voxel)
    colors = paint_vessel(mesh, rng, pattern, inside, voxel,
                          handle_field=grip if handles else None)
    meta = {"profile": profile, "handle": handle if handles else "none", "height": height,
            "diameter": diameter, "wall": wall, "pattern": pattern}
    if wide or "handles" in given:
        meta["handles"] = handles
    return mesh, colors, meta


def paint_vessel(mesh, rng: np.random.Generator, pattern: str, inside, voxel: float,
                 family: str | None = None, handle_field=None) -> np.ndarray:
    """Colours (V, 3): the body's pattern outside, a plain or matching glaze inside."""
    v = np.asarray(mesh.vertices)
    normals = np.asarray(mesh.vertex_normals)
    family = family or str(rng.choice(["bright", "pastel", "neutral", "dark"]))
    base = tx.random_color(rng, family)
    lo, hi = mesh.bounds
    height = hi[2] - lo[2]
    facing = np.array([np.cos(a := rng.uniform(-2.0, -0.5)), np.sin(a), 0.0])
    logo_at = np.array([0.0, 0.0, lo[2] + 0.5 * height]) + facing * 0.5 * (hi[0] - lo[0])
    colors = tx.decorate(v, normals, rng, base, pattern, 0.6 * height, logo_at, facing,
                         0.18 * height)
    lining = base if rng.random() < 0.35 else tx.random_color(rng, "neutral")
    colors[np.abs(inside(v[:, 0], v[:, 1], v[:, 2])) < 0.9 * voxel] = lining
    if handle_field is not None and rng.random() < 0.3:
        colors[handle_field(v[:, 0], v[:, 1], v[:, 2]) < voxel] = base
    return colors
