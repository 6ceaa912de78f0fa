"""Cups and glasses without a handle: tumblers, paper cups and stemmed (wine) glasses.

All are revolved vessels (``lathe``): a tumbler is a tapered shell on a thick glass base, a paper
cup a strongly tapered shell with a rolled rim bead, a stemmed glass a tulip-shaped bowl on a
stem and a round foot. The wide variety draws shorter and taller cups and closes a third of the
tumblers and paper cups with a takeaway lid (the cup is then a closed solid: its inside can never
be seen).
"""

from __future__ import annotations

import numpy as np

from activehof.objects import textures as tx
from activehof.objects.procedural import lathe, sdf
from activehof.objects.procedural.mug import paint_vessel
from activehof.objects.procedural.params import Choice, Range, pick, uniform, wide_only_flag

TYPES = ("tumbler", "paper", "stemmed")
PARAMS = {
    "type": Choice(TYPES, "kind of cup or glass"),
    "height": Range(0.05, 0.25, "height in metres (default: drawn per type)"),
    "diameter": Range(0.05, 0.10, "rim diameter in metres"),
    "pattern": Choice(tx.PATTERNS, "pattern on the outside"),
    "lid": Choice(("yes", "no"), "a takeaway lid on a tumbler or paper cup (standard variety: "
                  "no; wide: drawn)"),
}
HEIGHTS = {"tumbler": (0.08, 0.15), "paper": (0.08, 0.14), "stemmed": (0.15, 0.22)}
WIDE_HEIGHTS = {"tumbler": (0.05, 0.18), "paper": (0.06, 0.18), "stemmed": (0.12, 0.25)}


def build(rng: np.random.Generator, given: dict, wide: bool = False) -> tuple:
    """A cup mesh, its vertex colours (V, 3) in [0, 1] and its metadata."""
    kind = pick(rng, TYPES, given, "type")
    height = uniform(rng, *(WIDE_HEIGHTS if wide else HEIGHTS)[kind], given, "height")
    diameter = uniform(rng, 0.06, 0.09, given, "diameter")
    pattern = pick(rng, tx.PATTERNS, given, "pattern")
    if given.get("lid") == "yes" and kind == "stemmed":
        raise ValueError("lid='yes' applies to type='tumbler' or 'paper', not 'stemmed'")
    rim = diameter / 2
    lid = False
    if kind == "stemmed":
        field, outline, voxel, wall, inside = _stemmed(rng, height, rim)
    else:
        taper = rng.uniform(0.72, 0.9) if kind == "tumbler" else rng.uniform(0.6, 0.72)
        base = rng.uniform(0.008, 0.016) if kind == "tumbler" else 0.0
        radius = lambda z: rim * (taper + (1 - taper) * np.clip(z / height, 0, 1))  # noqa: E731
        outline = lathe.wall_profile(radius, height, fillet=0.1 * rim, z0=base)
        voxel, wall = lathe.vessel_voxel(outline, 0.003)
        shell = lathe.shell_table(outline, wall, voxel / 3)
        bead = 0.0025 if kind == "paper" else 0.0
        lid = wide_only_flag(rng, wide, 0.35, given, "lid")

        def field(x, y, z):
            r = np.sqrt(x * x + y * y)
            out = shell(r, z)
            if lid:  # a closed solid: the filled inside under a snap-on lid with a raised rim
                out = np.minimum(out, np.maximum(np.maximum(r - radius(z), -z), z - height))
                out = np.minimum(out, sdf.extrude(r - rim - wall, z, height - 0.004,
                                                  height + 0.002, radius=0.0015))
                out = sdf.smooth_union(out, sdf.extrude(np.abs(r - 0.75 * rim) - 0.004, z,
                                                        height, height + 0.007, radius=0.002),
                                       0.002)
            if base > 0:  # the thick bottom of a tumbler
                out = np.minimum(out, sdf.extrude(r - radius(z), z, 0.0, base, radius=0.002))
            if bead > 0:  # the rolled rim of a paper cup
                out = np.minimum(out, np.hypot(r - rim - 0.5 * wall, z - height) - bead)
            return out

        def inside(x, y, z):
            return np.maximum(np.sqrt(x * x + y * y) - radius(z) + 0.5 * wall,
                              base + 0.5 * wall - z)
    top = float(outline[:, 1].max()) + (0.008 if lid else 0.0)
    r_max = float(outline[:, 0].max()) + wall + 0.004
    lo, hi = np.array([-r_max, -r_max, -wall]), np.array([r_max, r_max, top + wall + 0.004])
    mesh = sdf.mesh_from_sdf(field, lo, hi, voxel)
    family = "glass" if kind != "paper" else str(rng.choice(["neutral", "bright", "pastel"]))
    colors = paint_vessel(mesh, rng, pattern, inside, voxel, family=family)
    if kind == "paper" and rng.random() < 0.6:  # a cardboard sleeve
        v = np.asarray(mesh.vertices)
        sleeve = (v[:, 2] > 0.3 * height) & (v[:, 2] < 0.7 * height)
        sleeve &= inside(v[:, 0], v[:, 1], v[:, 2]) > 0.5 * voxel
        colors[sleeve] = tx.random_color(rng, "cardboard")
    if lid:  # plastic lid
        colors[np.asarray(mesh.vertices)[:, 2] > height - 0.0045] = tx.random_color(
            rng, str(rng.choice(["neutral", "dark"])))
    meta = {"type": kind, "height": height, "diameter": diameter, "pattern": pattern}
    if wide or "lid" in given:
        meta["lid"] = "yes" if lid else "no"
    return mesh, colors, meta


def _stemmed(rng: np.random.Generator, height: float, rim: float):
    """A wine glass: a tulip bowl shell on a stem and a foot; returns the pieces of build."""
    stem = height * rng.uniform(0.35, 0.5)
    bowl_h = height - stem
    widest = rim * rng.uniform(1.1, 1.35)
    t = np.linspace(0.0, 1.0, 40)
    r = np.where(t < 0.55, widest * np.sin(0.5 * np.pi * np.minimum(t / 0.55, 1.0)),
                 widest - (widest - rim) * ((t - 0.55) / 0.45) ** 2)
    outline = np.stack([r, stem + bowl_h * t], -1)
    foot_r = rim * rng.uniform(0.8, 1.05)
    voxel, wall = lathe.vessel_voxel(outline, 0.003, extra_area=2 * np.pi * foot_r**2)
    shell = lathe.shell_table(outline, wall, voxel / 3)
    stem_r = max(0.0035, 1.4 * voxel)
    radius = lambda z: np.interp(z, outline[:, 1], outline[:, 0])  # noqa: E731

    def field(x, y, z):
        rr = np.sqrt(x * x + y * y)
        foot = sdf.extrude(rr - foot_r, z, 0.0, max(0.004, 2.2 * voxel), radius=0.0015)
        post = sdf.capsule(x, y, z, (0, 0, 0.002), (0, 0, stem), stem_r)
        return sdf.smooth_union(sdf.smooth_union(shell(rr, z), post, 0.006), foot, 0.006)

    def inside(x, y, z):
        return np.maximum(np.sqrt(x * x + y * y) - radius(z) + 0.5 * wall,
                          stem + 0.5 * wall - z)

    return field, outline, voxel, wall, inside
