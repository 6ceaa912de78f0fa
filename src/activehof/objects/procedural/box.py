"""Boxes and cans: rounded cuboids, drink/food cans and gable-top cartons.

A cuboid is an exact rounded-box SDF; a can is a revolved outline with a bevelled base, a rim
bead and a recessed lid; a carton is a box whose top is cut into a gable roof with a sealed fin.
The wide variety adds flat boxes, squat and tall cans, and a shoebox-style lid (a slab that
overhangs the box by a few millimetres) on two in five cuboids.
"""

from __future__ import annotations

import numpy as np

from activehof.objects import textures as tx
from activehof.objects.procedural import lathe, sdf
from activehof.objects.procedural.params import Choice, Range, pick, uniform, wide_only_flag

TYPES = ("cuboid", "can", "carton")
PARAMS = {
    "type": Choice(TYPES, "kind of box"),
    "height": Range(0.02, 0.30, "height in metres (default: drawn per type)"),
    "width": Range(0.04, 0.25, "width (x) in metres, the diameter of a can"),
    "pattern": Choice(tx.PATTERNS, "printed pattern"),
    "lid": Choice(("yes", "no"), "an overhanging lid on a cuboid (standard variety: no; wide: "
                  "drawn)"),
}
HEIGHTS = {"cuboid": (0.05, 0.26), "can": (0.07, 0.17), "carton": (0.15, 0.28)}
WIDTHS = {"cuboid": (0.06, 0.22), "can": (0.05, 0.1), "carton": (0.06, 0.1)}
WIDE_HEIGHTS = {"cuboid": (0.02, 0.28), "can": (0.04, 0.2), "carton": (0.12, 0.3)}
WIDE_WIDTHS = {"cuboid": (0.04, 0.25), "can": (0.05, 0.12), "carton": (0.05, 0.11)}


def build(rng: np.random.Generator, given: dict, wide: bool = False) -> tuple:
    """A box mesh, its vertex colours (V, 3) in [0, 1] and its metadata."""
    kind = pick(rng, TYPES, given, "type")
    height = uniform(rng, *(WIDE_HEIGHTS if wide else HEIGHTS)[kind], given, "height")
    width = uniform(rng, *(WIDE_WIDTHS if wide else WIDTHS)[kind], given, "width")
    pattern = pick(rng, tx.PATTERNS, given, "pattern")
    depth = width * rng.uniform(0.2 if wide else 0.35, 1.0) if kind == "cuboid" else width
    if given.get("lid") == "yes" and kind != "cuboid":
        raise ValueError(f"lid='yes' applies to type='cuboid', not {kind!r}")
    has_lid = wide_only_flag(rng, wide and kind == "cuboid", 0.4, given, "lid")
    # the lid's height and overhang (m)
    lid = (float(rng.uniform(0.15, 0.3)) * height, float(rng.uniform(0.002, 0.004))) if (
        has_lid) else None
    if kind == "can":
        field, lo, hi, voxel = _can(height, width / 2)
    else:
        roof = 0.16 * height if kind == "carton" else 0.0
        body = height - roof
        half = np.array([width / 2, depth / 2, body / 2])
        area = 2 * (width * depth + width * height + depth * height)
        voxel = sdf.voxel_for_faces(area, 16000)
        corner = min(0.004, 0.3 * float(half.min())) if kind == "carton" else min(
            rng.uniform(0.002, 0.008), 0.3 * float(half.min()))

        def field(x, y, z):
            out = sdf.rounded_box(x, y, z, (0, 0, body / 2), half, corner)
            if lid is not None:
                lid_h, over = lid
                slab = half + [over, over, 0.0]
                slab[2] = lid_h / 2
                out = np.minimum(out, sdf.rounded_box(x, y, z, (0, 0, body - lid_h / 2), slab,
                                                      corner))
            if roof > 0:
                tall = sdf.rounded_box(x, y, z, (0, 0, height / 2), half * [1, 1, height / body],
                                       corner)
                gable = np.abs(x) * roof / half[0] + (z - height) + 0.0  # <= 0 under the roof
                fin = sdf.rounded_box(x, y, z, (0, 0, height + 0.008), (0.003, half[1], 0.012),
                                      0.001)
                out = np.minimum(np.maximum(tall, gable * 0.7), fin)
            return out

        grow = lid[1] if lid is not None else 0.0
        lo = -half * [1, 1, 0] - [grow, grow, 0.0] - 0.002
        hi = np.array([half[0] + grow, half[1] + grow,
                       height + 0.025 * (kind == "carton")]) + 0.002
    mesh = sdf.mesh_from_sdf(field, lo, hi, voxel)
    colors = _paint(mesh, rng, pattern, kind, height)
    if lid is not None and rng.random() < 0.5:  # a lid of another colour
        colors[np.asarray(mesh.vertices)[:, 2] > height - lid[0] - 0.5 * voxel] = \
            tx.random_color(rng, str(rng.choice(["bright", "neutral", "dark", "cardboard"])))
    meta = {"type": kind, "height": height, "width": width, "pattern": pattern}
    if wide or "lid" in given:
        meta["lid"] = "yes" if lid is not None else "no"
    return mesh, colors, meta


def _can(height: float, radius: float):
    """A can: bevelled base, straight body, rim bead and a recessed lid."""
    r = radius
    line = np.array([[0.85 * r, 0.0], [r, 0.01], [r, height - 0.012], [0.9 * r, height - 0.003],
                     [0.9 * r, height], [0.84 * r, height], [0.82 * r, height - 0.004],
                     [0.0, height - 0.004]])
    voxel = sdf.voxel_for_faces(lathe.profile_area(line) + np.pi * r**2, 14000)
    table = lathe.solid_table(line, voxel / 3)

    def field(x, y, z):
        return sdf.revolve(table, x, y, z)

    return field, np.array([-r, -r, 0.0]) * 1.02, np.array([r * 1.02, r * 1.02, height]), voxel


def _paint(mesh, rng: np.random.Generator, pattern: str, kind: str, height: float) -> np.ndarray:
    """Printed sides with a logo on the front (-y), plain metal ends for a can."""
    v = np.asarray(mesh.vertices)
    normals = np.asarray(mesh.vertex_normals)
    family = "cardboard" if kind == "cuboid" and rng.random() < 0.4 else str(
        rng.choice(["bright", "pastel", "neutral", "dark"]))
    base = tx.random_color(rng, family)
    lo, hi = mesh.bounds
    facing = np.array([0.0, -1.0, 0.0]) if kind != "can" else np.array(
        [np.cos(a := rng.uniform(-2.0, -0.5)), np.sin(a), 0.0])
    centre = np.array([0.0, lo[1] if kind != "can" else 0.0, 0.5 * height])
    if kind == "can":
        centre[:2] = facing[:2] * hi[0]
    colors = tx.decorate(v, normals, rng, base, pattern, 0.5 * height, centre, facing,
                         0.3 * min(hi[0] - lo[0], height))
    if kind == "can":  # aluminium ends
        metal = tx.random_color(rng, "metal")
        colors[(v[:, 2] < 0.012) | (v[:, 2] > height - 0.013)] = metal
    return colors
