"""Bowls: revolved shells, round, flared (conical) or deep, with or without a foot ring.

The wall follows r(z) = r_base + (r_rim - r_base) (z / h)^p from a flat base: p = 0.5 starts
horizontal (a round bowl), p = 1 is a cone, p = 0.3 rises steeply (a deep cereal bowl). The
wide variety reaches from deep plates (height 0.15 of the diameter) to deep bowls (0.6).
"""

from __future__ import annotations

import numpy as np

from activehof.objects import textures as tx
from activehof.objects.procedural import lathe, sdf
from activehof.objects.procedural.mug import paint_vessel
from activehof.objects.procedural.params import Choice, Range, pick, uniform

PROFILES = ("round", "flared", "deep")
EXPONENTS = {"round": 0.5, "flared": 1.0, "deep": 0.3}
PARAMS = {
    "profile": Choice(PROFILES, "wall profile"),
    "diameter": Range(0.08, 0.28, "rim diameter in metres"),
    "height": Range(0.02, 0.14, "height in metres (standard variety: 0.035 to 0.11)"),
    "foot": Choice(("yes", "no"), "a foot ring under the base"),
    "pattern": Choice(tx.PATTERNS, "glaze pattern"),
}


# per variety: diameter range, height / diameter range, height clip
SHAPES = {False: ((0.11, 0.24), (0.3, 0.45), (0.035, 0.11)),
          True: ((0.08, 0.28), (0.15, 0.6), (0.02, 0.14))}


def build(rng: np.random.Generator, given: dict, wide: bool = False) -> tuple:
    """A bowl mesh, its vertex colours (V, 3) in [0, 1] and its metadata."""
    diameters, ratios, heights = SHAPES[wide]
    profile = pick(rng, PROFILES, given, "profile")
    diameter = uniform(rng, *diameters, given, "diameter")
    ratio = float(rng.uniform(*ratios))  # height / diameter
    height = float(given.get("height", np.clip(ratio * diameter, *heights)))
    foot = pick(rng, ("yes", "no"), given, "foot")
    pattern = pick(rng, tx.PATTERNS, given, "pattern")
    rim = diameter / 2
    base = rim * rng.uniform(0.35, 0.55)
    p = EXPONENTS[profile]
    radius = lambda z: base + (rim - base) * np.clip(z / height, 0, 1) ** p  # noqa: E731
    outline = lathe.wall_profile(radius, height, fillet=0.0, samples=40)
    voxel, wall = lathe.vessel_voxel(outline, 0.005)
    shell = lathe.shell_table(outline, wall, voxel / 3)
    ring_r, ring_h = 0.8 * base, max(0.006, 2.2 * voxel)

    def field(x, y, z):
        r = np.sqrt(x * x + y * y)
        out = shell(r, z)
        if foot == "yes":
            ring = sdf.extrude(np.abs(r - ring_r) - 0.5 * wall, z, -ring_h, 0.0, radius=0.001)
            out = sdf.smooth_union(out, ring, 0.003)
        return out

    def inside(x, y, z):
        return np.maximum(np.sqrt(x * x + y * y) - radius(z) + 0.5 * wall, 0.5 * wall - z)

    r_max = rim + wall
    lo = np.array([-r_max, -r_max, -ring_h - wall])
    hi = np.array([r_max, r_max, height + wall])
    mesh = sdf.mesh_from_sdf(field, lo, hi, voxel)
    colors = paint_vessel(mesh, rng, pattern, inside, voxel)
    meta = {"profile": profile, "diameter": diameter, "height": height, "foot": foot,
            "pattern": pattern}
    return mesh, colors, meta
