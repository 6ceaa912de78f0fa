"""Toys and figurines: bath ducks, four-legged animals and teddy figures.

Bodies and heads of ellipsoids with small parts in a smooth union: a duck's head sits on an
egg-shaped body with a flat beak and a raised tail; an animal's body rests on four legs with a
head on a neck, ears and a tail; a figure sits with its head on a round body, arms to the sides,
ears and feet in front. The wide variety grows each size range by a fifth either way.
"""

from __future__ import annotations

import numpy as np

from activehof.objects import textures as tx
from activehof.objects.procedural import sdf
from activehof.objects.procedural.parts import Assembly, Paint, Part

FINISHES = ("solid", "two_tone", "noise", "stripes")
SIZES = {"duck": (0.07, 0.14), "animal": (0.09, 0.18), "figure": (0.08, 0.18)}
TYPES = tuple(SIZES)


def _paints(rng: np.random.Generator, kind: str, pattern: str) -> tuple[Paint, Paint]:
    """A body in bright, pastel or leather colours and a contrasting accent."""
    body = Paint(tx.random_color(rng, str(rng.choice(["bright", "pastel", "leather"]))),
                 pattern)
    return body, Paint(tx.contrasting_color(rng, body.color))


def _sphere(center, radius: float) -> sdf.SDF:
    return _ellipsoid(center, np.full(3, radius))


def _ellipsoid(center, radii) -> sdf.SDF:
    return lambda x, y, z: sdf.ellipsoid(x, y, z, center, radii)


def _cone(a, b, ra: float, rb: float) -> sdf.SDF:
    return lambda x, y, z: sdf.round_cone(x, y, z, a, b, ra, rb)


def _duck(rng, size: float, body: Paint, accent: Paint) -> tuple[list[Part], float]:
    """An egg body along x, a head above its front, a flat beak and a raised tail."""
    a = 0.38 * size
    radii = np.array([a, a * rng.uniform(0.7, 0.85), a * rng.uniform(0.55, 0.7)])
    center = np.array([0.0, 0.0, radii[2]])
    head_r = a * rng.uniform(0.42, 0.55)
    head = np.array([a * rng.uniform(0.35, 0.55), 0.0, 2 * radii[2] + 0.6 * head_r])
    beak_root = head + [0.7 * head_r, 0.0, -0.15 * head_r]
    beak_tip = beak_root + [head_r * rng.uniform(0.6, 0.9), 0.0, -0.05 * head_r]
    tail = center + [-1.05 * a, 0.0, radii[2] * rng.uniform(0.6, 1.0)]
    return [
        Part(lambda x, y, z: sdf.ellipsoid(x, y, z, center, radii), body),
        Part(_sphere(head, head_r), body),
        Part(lambda x, y, z: sdf.round_cone(x, y, z, center - [0.5 * a, 0, -0.2 * radii[2]],
                                            tail, 0.45 * radii[2], 0.12 * radii[2]), body),
        Part(lambda x, y, z: sdf.ellipsoid(x, y, z, 0.5 * (beak_root + beak_tip),
                                           [0.55 * np.linalg.norm(beak_tip - beak_root),
                                            0.45 * head_r, 0.16 * head_r]), accent),
    ], 0.01 * size  # fillets of a hundredth of the size


def _animal(rng, size: float, body: Paint, accent: Paint) -> tuple[list[Part], float]:
    """A body on four legs, a head on a neck at +x with ears and a snout, a tail at -x."""
    a = 0.3 * size
    radii = np.array([a, a * rng.uniform(0.45, 0.6), a * rng.uniform(0.45, 0.6)])
    leg_len = radii[2] * rng.uniform(0.7, 1.5)
    leg_r = radii[1] * rng.uniform(0.25, 0.35)
    center = np.array([0.0, 0.0, leg_len + radii[2]])
    head_r = radii[2] * rng.uniform(0.65, 0.9)
    head = center + [a * rng.uniform(0.95, 1.2), 0.0, radii[2] * rng.uniform(0.7, 1.3)]
    snout = head + [head_r * rng.uniform(0.8, 1.3), 0.0, -0.3 * head_r]
    tail_end = center + [-a * 1.5, 0.0, radii[2] * rng.uniform(-0.6, 0.8)]
    parts = [
        Part(lambda x, y, z: sdf.ellipsoid(x, y, z, center, radii), body),
        Part(_sphere(head, head_r), body),
        Part(lambda x, y, z: sdf.round_cone(x, y, z, center + [0.6 * a, 0, 0.2 * radii[2]],
                                            head, 0.6 * radii[2], 0.6 * head_r), body),
        Part(lambda x, y, z: sdf.round_cone(x, y, z, head, snout, 0.55 * head_r,
                                            0.35 * head_r), accent),
        Part(lambda x, y, z: sdf.round_cone(x, y, z, center - [0.8 * a, 0, 0], tail_end,
                                            0.25 * leg_r + 0.002, 0.2 * leg_r + 0.002), body),
    ]
    for side in (-1.0, 1.0):
        ear = head + [-0.2 * head_r, side * 0.6 * head_r, 0.8 * head_r]
        parts.append(Part(_sphere(ear, 0.35 * head_r), accent))
        for end in (-1.0, 1.0):
            hip = center + [end * 0.6 * a, side * 0.5 * radii[1], 0.0]
            foot = hip * [1, 1, 0] + [0.0, 0.0, leg_r]
            parts.append(Part(_cone(hip, foot, leg_r, 0.85 * leg_r), body))
    return parts, 0.01 * size


def _figure(rng, size: float, body: Paint, accent: Paint) -> tuple[list[Part], float]:
    """A seated figure ``size`` tall: a round body, a head with ears, arms and feet."""
    body_r = 0.27 * size
    head_r = body_r * rng.uniform(0.7, 0.85)
    center = np.array([0.0, 0.0, body_r])
    head = np.array([0.0, 0.0, size - head_r])
    squash = np.array([rng.uniform(0.85, 1.0), 1.0, rng.uniform(1.0, 1.15)]) * body_r
    arm_r = body_r * rng.uniform(0.25, 0.33)
    foot_r = body_r * rng.uniform(0.3, 0.4)
    parts = [
        Part(lambda x, y, z: sdf.ellipsoid(x, y, z, center, squash), body),
        Part(_sphere(head, head_r), body),
        Part(_sphere(head + [0.85 * head_r, 0.0, -0.25 * head_r], 0.4 * head_r), accent),
    ]
    spread = rng.uniform(0.3, 0.9)  # how far the arms reach out from the body
    for side in (-1.0, 1.0):
        ear = head + [0.0, side * 0.75 * head_r, 0.7 * head_r]
        shoulder = center + [0.0, side * 0.8 * body_r, 0.6 * body_r]
        hand = center + [0.5 * body_r, side * (1.0 + spread) * body_r, 0.0]
        foot = np.array([0.8 * body_r, side * 0.55 * body_r, foot_r])
        parts += [Part(_sphere(ear, 0.35 * head_r), body),
                  Part(_cone(shoulder, hand, arm_r, 0.9 * arm_r), body),
                  Part(_ellipsoid(foot, [1.3 * foot_r, foot_r, foot_r]), accent)]
    return parts, 0.01 * size


TOYS = Assembly(SIZES, (0.05, 0.24), "size", FINISHES, _paints,
                {"duck": _duck, "animal": _animal, "figure": _figure}, reach=1.2)
PARAMS = TOYS.params("kind of toy",
                     "length (duck, animal) or height (figure) in metres", "finish of the body")
build = TOYS.build
