"""Fruit and vegetables: bananas, pears, round fruit and gourds.

Organic shapes with no axis of symmetry that a lathe would give: a banana is a tapered tube
along a circular arc, lying on the table with its bow turned partly up; a pear and a gourd are
two spheres along an axis joined by a neck (a gourd's are closer in size and further apart),
standing or lying; round fruit is an ellipsoid with a dimple and a stem (an apple, an orange, a
tomato). The wide variety grows each size range by a fifth either way.
"""

from __future__ import annotations

import colorsys

import numpy as np
from scipy.spatial.transform import Rotation

from activehof.objects.procedural import sdf
from activehof.objects.procedural.parts import Assembly, Paint, Part

SKINS = ("solid", "noise", "two_tone", "stripes")
LENGTHS = {"banana": (0.14, 0.22), "pear": (0.07, 0.13), "round": (0.05, 0.10),
           "gourd": (0.10, 0.22)}
TYPES = tuple(LENGTHS)
# hue range (degrees) of each type's skin: yellow to green bananas, green-yellow-red pears...
HUES = {"banana": (40, 85), "pear": (30, 100), "round": (-10, 60), "gourd": (20, 110)}


def _skin(rng: np.random.Generator, kind: str, pattern: str) -> Paint:
    """A skin colour of the type's hues; a pattern's second colour is a neighbouring hue,
    darker (ripe spots, stripes), not a contrasting paint."""
    hue, saturation, value = (rng.uniform(*HUES[kind]) % 360, rng.uniform(0.55, 0.95),
                              rng.uniform(0.45, 0.9))
    other = ((hue + rng.uniform(-25, 25)) % 360, saturation, value * rng.uniform(0.35, 0.75))
    return Paint(np.array(colorsys.hsv_to_rgb(hue / 360, saturation, value)), pattern,
                 np.array(colorsys.hsv_to_rgb(other[0] / 360, other[1], other[2])))


def _paints(rng: np.random.Generator, kind: str, pattern: str) -> tuple[Paint, Paint]:
    """The skin and the stem."""
    skin = _skin(rng, kind, pattern)
    return skin, Paint(np.array(colorsys.hsv_to_rgb(rng.uniform(20, 90) / 360,
                                                    rng.uniform(0.4, 0.8),
                                                    rng.uniform(0.15, 0.4))))


def _banana(rng, length: float, skin: Paint, stem: Paint) -> tuple[list[Part], float]:
    """A tapered tube on a circular arc of chord ``length``, its bow turned up by a random
    angle, a thin stem at one end and a dark tip at the other."""
    arc = rng.uniform(0.7, 1.5)  # radians the centre line turns through
    tilt = rng.uniform(0.3, 1.1)  # how far the bow is turned up from the table
    thickness = length * rng.uniform(0.085, 0.12)  # the largest radius
    bend = length / (2 * np.sin(arc / 2))
    t = np.linspace(0.0, 1.0, 7)
    angle = (t - 0.5) * arc
    bow = bend * (np.cos(angle) - np.cos(arc / 2))
    centers = np.stack([bend * np.sin(angle), bow * np.cos(tilt), bow * np.sin(tilt)], axis=1)
    radii = thickness * (0.3 + 0.7 * np.sin(np.pi * t) ** 0.5)
    # the stem goes on along the last tangent for a tenth of the length
    tangent = (centers[-1] - centers[-2]) / np.linalg.norm(centers[-1] - centers[-2])
    stem_end = centers[-1] + 0.1 * length * tangent
    stem_radius = max(0.25 * thickness, 0.003)
    parts = [Part(lambda x, y, z: sdf.tube(x, y, z, centers, radii, 0.002), skin),
             Part(lambda x, y, z: sdf.capsule(x, y, z, centers[-1], stem_end, stem_radius),
                  stem),
             Part(lambda x, y, z: sdf.ellipsoid(x, y, z, centers[0], np.full(3, radii[0])),
                  Paint(0.5 * stem.color))]
    return parts, 0.004


def _round(rng, length: float, skin: Paint, stem: Paint) -> tuple[list[Part], float]:
    """An ellipsoid of largest diameter ``length``, a dimple on top and a short stem in it."""
    a = length / 2
    radii = np.array([a, a * rng.uniform(0.88, 1.0), a * rng.uniform(0.75, 1.05)])
    center = np.array([0.0, 0.0, radii[2]])
    top = center + [0.0, 0.0, radii[2]]
    dimple = 0.22 * a
    stem_len = a * rng.uniform(0.1, 0.35)

    def body(x, y, z):
        whole = sdf.ellipsoid(x, y, z, center, radii)
        pit = np.sqrt(x * x + y * y + (z - top[2] - 0.4 * dimple) ** 2) - dimple
        return sdf.smooth_subtract(whole, pit, 0.3 * dimple)

    stem_base = top - [0.0, 0.0, 0.3 * dimple]
    stem_tip = stem_base + [0.15 * stem_len, 0.0, stem_len]
    parts = [Part(body, skin),
             Part(lambda x, y, z: sdf.capsule(x, y, z, stem_base, stem_tip,
                                              max(0.06 * a, 0.0025)), stem)]
    return parts, 0.002


def _pear(rng, length: float, skin: Paint, stem: Paint) -> tuple[list[Part], float]:
    return _two_lobes(rng, length, skin, stem, gourd=False)


def _gourd(rng, length: float, skin: Paint, stem: Paint) -> tuple[list[Part], float]:
    return _two_lobes(rng, length, skin, stem, gourd=True)


def _two_lobes(rng, length: float, skin: Paint, stem: Paint,
               gourd: bool) -> tuple[list[Part], float]:
    """Two spheres along an axis in a smooth union (a pear, or a gourd with a longer neck and
    a larger top), with a stem; standing upright or lying on its side."""
    top_ratio = rng.uniform(0.6, 0.9) if gourd else rng.uniform(0.5, 0.7)
    gap_ratio = rng.uniform(1.4, 2.2) if gourd else rng.uniform(0.8, 1.2)
    stem_ratio = rng.uniform(0.15, 0.35)
    lying = rng.random() < (0.6 if gourd else 0.3)
    lean = rng.uniform(-0.25, 0.25)  # radians off the upright or the flat
    bottom = length / (1 + gap_ratio + top_ratio + 0.5 * stem_ratio)
    top, gap = top_ratio * bottom, gap_ratio * bottom
    stem_base = np.array([0.0, 0.0, gap + 0.8 * top])
    stem_tip = stem_base + [0.1 * bottom, 0.0, stem_ratio * bottom]

    def lobes(x, y, z):
        low = np.sqrt(x * x + y * y + z * z) - bottom
        high = np.sqrt(x * x + y * y + (z - gap) ** 2) - top
        # a gourd's lobes may stand apart: a neck joins them
        neck = sdf.round_cone(x, y, z, (0, 0, 0), (0, 0, gap), 0.55 * bottom, 0.55 * top)
        return sdf.smooth_union(sdf.smooth_union(low, neck, 0.5 * bottom), high, 0.5 * bottom)

    def stalk(x, y, z):
        return sdf.capsule(x, y, z, stem_base, stem_tip, max(0.08 * bottom, 0.0025))

    rotation = Rotation.from_euler("y", (np.pi / 2 if lying else 0.0) + lean).as_matrix()
    parts = [Part(sdf.rotated(lobes, rotation), skin),
             Part(sdf.rotated(stalk, rotation), stem)]
    return parts, 0.002


FRUIT = Assembly(LENGTHS, (0.04, 0.3), "length", SKINS, _paints,
                 {"banana": _banana, "pear": _pear, "round": _round, "gourd": _gourd},
                 reach=1.3)  # loose: the parts start at the origin and reach about a length
PARAMS = FRUIT.params("kind of fruit",
                      "metres: a banana's chord, a pear's or gourd's length, a round fruit's "
                      "diameter (default: drawn per type)", "skin pattern")
build = FRUIT.build
