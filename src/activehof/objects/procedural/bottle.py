"""Bottles and jars: closed solids of revolution with a neck and a cap.

The outline in (r, z) runs from the base up the body, through a rounded shoulder to the neck
and the cap, and is revolved (a superellipse section for "square" bottles). Types: wine (tall,
long neck), water (ribbed body, short neck, screw cap), jar (wide mouth, lid) and square. The
wide variety stretches each type's height and diameter ranges by a fifth either way.
"""

from __future__ import annotations

import numpy as np

from activehof.objects import textures as tx
from activehof.objects.procedural import lathe, sdf
from activehof.objects.procedural.params import Choice, Range, pick, uniform, widened

TYPES = ("wine", "water", "jar", "square")
HEIGHT = Range(0.08, 0.36, "height in metres (default: drawn per type)")
DIAMETER = Range(0.04, 0.15, "body diameter in metres (default: drawn per type)")
PARAMS = {
    "type": Choice(TYPES, "kind of bottle"),
    "height": HEIGHT,
    "diameter": DIAMETER,
    "pattern": Choice(tx.PATTERNS, "pattern on the label"),
}
# (height range, diameter range, neck radius / body radius, shoulder start, neck start, cap)
SHAPES = {"wine": ((0.26, 0.33), (0.07, 0.085), 0.3, 0.58, 0.75, 0.1),
          "water": ((0.18, 0.28), (0.055, 0.075), 0.4, 0.62, 0.86, 0.05),
          "jar": ((0.10, 0.17), (0.08, 0.13), 0.82, 0.8, 0.88, 0.12),
          "square": ((0.15, 0.24), (0.05, 0.08), 0.35, 0.7, 0.86, 0.07)}


def outline(kind: str, height: float, radius: float, rng: np.random.Generator) -> np.ndarray:
    """The right half of the bottle's silhouette (M, 2) in (r, z), from base to top."""
    _, _, neck, shoulder, neck_start, _ = SHAPES[kind]
    z = np.linspace(0.0, height, 90)
    t = z / height
    blend = sdf.smoothstep(shoulder, neck_start, t)
    r = radius * (1 - blend) + neck * radius * blend
    r = np.where(t < 0.03, radius * (0.92 + 0.08 * np.sqrt(np.clip(t / 0.03, 0, 1))), r)
    if kind == "water":  # a few grooves round the body
        grooves = np.sin(np.pi * t * rng.integers(5, 9) / shoulder) ** 8
        r = r - 0.05 * radius * grooves * (t < shoulder) * (t > 0.08)
    if kind != "jar":  # a lip ring under the cap
        r = r + 0.18 * neck * radius * np.exp(-(((t - (1 - SHAPES[kind][5]) + 0.02) / 0.01) ** 2))
    r = r * (1 - 0.6 * sdf.smoothstep(0.985, 1.0, t) ** 2)  # round the top edge
    return np.stack([r, z], -1)


def build(rng: np.random.Generator, given: dict, wide: bool = False) -> tuple:
    """A bottle mesh, its vertex colours (V, 3) in [0, 1] and its metadata."""
    kind = pick(rng, TYPES, given, "type")
    (h0, h1), (d0, d1), neck, shoulder, _, cap = SHAPES[kind]
    if wide:
        (h0, h1), (d0, d1) = (widened((h0, h1), (HEIGHT.lo, HEIGHT.hi)),
                              widened((d0, d1), (DIAMETER.lo, DIAMETER.hi)))
    height = uniform(rng, h0, h1, given, "height")
    diameter = uniform(rng, d0, d1, given, "diameter")
    pattern = pick(rng, tx.PATTERNS, given, "pattern")
    radius = diameter / 2
    line = outline(kind, height, radius, rng)
    voxel = sdf.voxel_for_faces(lathe.profile_area(line) + np.pi * radius**2, 22000)
    table = lathe.solid_table(line, voxel / 3)
    squareness = 4.0 if kind == "square" else 2.0

    def field(x, y, z):
        return sdf.revolve(table, x, y, z, squareness)

    lo, hi = np.array([-radius, -radius, 0.0]) * 1.02, np.array([radius, radius, height]) * 1.02
    mesh = sdf.mesh_from_sdf(field, lo, hi, voxel)
    v = np.asarray(mesh.vertices)
    t = v[:, 2] / height
    body = tx.random_color(rng, str(rng.choice(["glass", "bright", "neutral"])))
    colors = np.tile(body, (len(v), 1))
    label = (t > rng.uniform(0.12, 0.25)) & (t < shoulder * rng.uniform(0.75, 0.95))
    facing = np.array([np.cos(a := rng.uniform(-2.0, -0.5)), np.sin(a), 0.0])
    colors[label] = tx.decorate(v[label], mesh.vertex_normals[label], rng,
                                tx.random_color(rng, str(rng.choice(["neutral", "bright",
                                                                     "pastel"]))),
                                pattern, 0.5 * height, facing * radius + [0, 0, 0.35 * height],
                                facing, 0.6 * radius)
    colors[t > 1 - cap] = tx.random_color(rng, str(rng.choice(["bright", "metal", "dark"])))
    meta = {"type": kind, "height": height, "diameter": diameter, "pattern": pattern}
    return mesh, colors, meta
