"""Handheld tools: power drills, trigger spray bottles and hammers.

Each is a body with a grip that sticks out of it, the shape the vessel and box classes never
make: a drill stands on its battery with a slanted grip under a horizontal motor housing and a
chuck in front; a spray bottle has a trigger head that overhangs its neck; a hammer lies on the
table, a round handle ending in a head across it with a tapered claw. The wide variety grows
each size range by a fifth either way.
"""

from __future__ import annotations

import numpy as np

from activehof.objects import textures as tx
from activehof.objects.procedural import sdf
from activehof.objects.procedural.parts import Assembly, Paint, Part

FINISHES = ("solid", "two_tone", "noise")
SIZES = {"drill": (0.16, 0.24), "spray": (0.17, 0.27), "hammer": (0.20, 0.30)}
TYPES = tuple(SIZES)
BLEND = 0.003  # m: the fillet between parts


def _paints(rng: np.random.Generator, kind: str, pattern: str) -> tuple[Paint, Paint]:
    """A bright body and a dark or neutral trim."""
    return (Paint(tx.random_color(rng, "bright"), pattern),
            Paint(tx.random_color(rng, str(rng.choice(["dark", "neutral"])))))


def _drill(rng, size: float, body: Paint, trim: Paint) -> tuple[list[Part], float]:
    """A motor housing along x at the top, a grip slanting down-back to a battery block, a
    chuck and a trigger in front; ``size`` is the length along x."""
    back, front = -0.5 * size, 0.5 * size
    housing = size * rng.uniform(0.13, 0.17)  # the housing's radius at the back
    height = size * rng.uniform(0.75, 0.95)  # the housing's axis above the table
    chuck_len = size * rng.uniform(0.14, 0.2)
    nose = front - chuck_len
    battery = np.array([size * rng.uniform(0.17, 0.22), size * rng.uniform(0.13, 0.17),
                        size * rng.uniform(0.08, 0.12)])  # half sizes
    battery_x = back + battery[0] + size * rng.uniform(0.0, 0.1)
    grip_radius = size * rng.uniform(0.065, 0.085)
    grip_low = np.array([battery_x, 0.0, 2 * battery[2]])
    grip_high = np.array([battery_x + size * rng.uniform(0.05, 0.12), 0.0, height - 0.5 * housing])
    trigger_at = grip_high + [grip_radius, 0.0, -0.6 * housing]
    chuck_radius = 0.6 * housing * rng.uniform(0.85, 1.0)
    return [
        Part(lambda x, y, z: sdf.round_cone(x, y, z, (back + housing, 0, height),
                                            (nose, 0, height), housing, 0.75 * housing), body),
        Part(lambda x, y, z: sdf.round_cone(x, y, z, grip_low, grip_high, 1.15 * grip_radius,
                                            grip_radius), body),
        Part(lambda x, y, z: sdf.rounded_box(x, y, z, (battery_x, 0, battery[2]), battery,
                                             0.25 * battery[2]), trim),
        Part(lambda x, y, z: sdf.round_cone(x, y, z, (nose, 0, height),
                                            (front - chuck_radius * 0.6, 0, height),
                                            chuck_radius, 0.7 * chuck_radius), trim),
        Part(lambda x, y, z: sdf.capsule(x, y, z, trigger_at, trigger_at + [0.3 * grip_radius,
                                                                            0, -0.5 * housing],
                                         0.35 * grip_radius), trim),
    ], BLEND


def _spray(rng, size: float, body: Paint, trim: Paint) -> tuple[list[Part], float]:
    """A flattened bottle, a shoulder to a neck, a trigger head overhanging it in +x with a
    nozzle, and a trigger under the head; ``size`` is the height."""
    radius = size * rng.uniform(0.17, 0.23)
    flat = rng.uniform(0.55, 1.0)  # depth / width of the bottle
    shoulder = size * rng.uniform(0.5, 0.62)
    neck_radius = radius * rng.uniform(0.3, 0.4)
    neck_top = size * rng.uniform(0.72, 0.78)
    head = np.array([size * rng.uniform(0.18, 0.24), neck_radius * 1.1, (size - neck_top) / 2])
    head_center = np.array([head[0] - 1.3 * neck_radius, 0.0, neck_top + head[2]])
    nozzle = head_center + [head[0], 0.0, 0.4 * head[2]]
    trigger_top = np.array([head_center[0] + 0.5 * head[0], 0.0, neck_top])

    def bottle(x, y, z):
        across = np.sqrt(x * x + (y / flat) ** 2) - radius
        return sdf.extrude(across, z, 0.0, shoulder, radius=0.25 * radius)

    return [
        Part(bottle, body),
        Part(lambda x, y, z: sdf.round_cone(x, y, z, (0, 0, shoulder - 0.3 * radius),
                                            (0, 0, neck_top), 0.8 * radius, neck_radius),
             body),
        Part(lambda x, y, z: sdf.rounded_box(x, y, z, head_center, head, 0.4 * head[1]), trim),
        Part(lambda x, y, z: sdf.round_cone(x, y, z, head_center, nozzle, 0.5 * head[1],
                                            0.3 * head[1]), trim),
        Part(lambda x, y, z: sdf.capsule(x, y, z, trigger_top,
                                         trigger_top + [0.25 * head[0], 0, -0.2 * size],
                                         0.35 * head[1]), trim),
    ], BLEND


def _hammer(rng, size: float, body: Paint, trim: Paint) -> tuple[list[Part], float]:
    """A handle along x lying on the table and a metal head across it at +x, one face
    round and the claw tapering; ``size`` is the length."""
    handle_radius = size * rng.uniform(0.04, 0.055)
    head_half = np.array([size * rng.uniform(0.04, 0.055), size * rng.uniform(0.07, 0.1),
                          handle_radius * rng.uniform(1.1, 1.4)])
    head_x = 0.5 * size - head_half[0]
    claw = size * rng.uniform(0.08, 0.14)
    metal = Paint(tx.random_color(rng, "metal"))
    return [
        Part(lambda x, y, z: sdf.round_cone(
            x, y, z, (-0.5 * size + handle_radius, 0, head_half[2]),
            (head_x, 0, head_half[2]), 1.2 * handle_radius, handle_radius), body),
        Part(lambda x, y, z: sdf.rounded_box(x, y, z, (head_x, 0, head_half[2]), head_half,
                                             0.3 * head_half[0]), metal),
        Part(lambda x, y, z: sdf.round_cone(
            x, y, z, (head_x, -head_half[1], head_half[2]),
            (head_x - 0.3 * claw, -head_half[1] - claw, head_half[2]), 0.9 * head_half[0],
            0.35 * head_half[0]), metal),
        Part(lambda x, y, z: sdf.round_cone(
            x, y, z, (-0.5 * size + handle_radius, 0, head_half[2]),
            (-0.2 * size, 0, head_half[2]), 1.25 * handle_radius, 1.2 * handle_radius), trim),
    ], BLEND


TOOLS = Assembly(SIZES, (0.1, 0.36), "size", FINISHES, _paints,
                 {"drill": _drill, "spray": _spray, "hammer": _hammer}, reach=0.8)
PARAMS = TOOLS.params("kind of tool", "metres: a drill's or hammer's length, a spray bottle's "
                      "height (default: drawn per type)",
                      "finish of the body")
build = TOOLS.build
