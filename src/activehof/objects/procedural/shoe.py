"""Shoes: high heels, sneakers, derbies, boots, runners, kid's shoes, slides and mules.

Left or right. Slides (a sole and one strap: open toe, open back) and mules (a closed toe, an
open back) are drawn only in the wide variety; any variety makes them when asked by ``type``.

Built as one signed distance field in a right-shoe frame (heel at x = 0, toe at +x, the
big-toe side at +y), then marching cubes; a left shoe is the exact mirror image. The parts:

- footprint: a smooth chain of tapered 2D capsules (heel, waist, ball, toe), wider at the ball
  and with the toe shifted towards the big toe; a pointed toe for heels, a round one for kids;
- sole: the footprint extruded between a bent bottom ``zb(x)`` (toe spring, the shank arch
  behind a heel block, the heel seat of a high heel) and ``zb + thickness(x)`` (runner drop);
- upper: a loft over the inset footprint whose top ``ht(x, y)`` rises from the sole edge through
  an elliptic shoulder to the height profile ``hu(x)`` (collar at the back, instep, toe box);
- opening: the foot cavity (the loft offset inwards) joined with a column open to the top
  behind the throat, leaving a heel counter and the collar; boots replace the column with a
  tilted elliptic shaft;
- details: a tongue and lace bars (sneaker, derby, runner, lace boot), hook-and-loop straps
  (kid), a stiletto or block heel post (heel);
- open shoes: a slide keeps of the upper only a band across the instep (``strap_span``); a mule's
  height profile drops to a low lip behind the throat.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import PchipInterpolator

from activehof.objects import textures as tx
from activehof.objects.procedural import sdf
from activehof.objects.procedural.params import Choice, Range, pick, uniform

TYPES = ("heel", "sneaker", "derby", "boot", "runner", "kid")
OPEN_TYPES = ("slide", "mule")  # drawn in the wide variety only
HEEL_STYLES = ("stiletto", "block")
PARAMS = {
    "type": Choice(TYPES + OPEN_TYPES, "shoe style (slide and mule: drawn in the wide variety)"),
    "side": Choice(("left", "right"), "which foot; the two are exact mirror images"),
    "length": Range(0.15, 0.32, "heel-to-toe length in metres (default: drawn per type)"),
    "heel_style": Choice(HEEL_STYLES, "the heel post of type=heel"),
    "pattern": Choice(tx.PATTERNS, "pattern on the upper"),
}
# Typical lengths per type (m), drawn when ``length`` is not given.
LENGTHS = {"heel": (0.22, 0.27), "sneaker": (0.24, 0.31), "derby": (0.25, 0.31),
           "boot": (0.25, 0.32), "runner": (0.24, 0.31), "kid": (0.15, 0.20),
           "slide": (0.22, 0.30), "mule": (0.22, 0.28)}
# Grid cells along the longest side, per type: about 15k-30k faces with walls of >= 2 voxels.
GRID_CELLS = {"heel": 96, "sneaker": 84, "derby": 88, "boot": 74, "runner": 84, "kid": 78,
              "slide": 88, "mule": 88}


@dataclass
class Design:
    """Every number that fixes one right shoe (lengths in metres, ``u`` = x / length)."""

    kind: str
    length: float
    width: float
    toe_radius: float           # toe capsule radius, fraction of width
    toe_shift: float            # toe centre towards the big toe, fraction of width
    spring: float               # toe lift
    sole: float                 # forefoot sole thickness
    heel_block: float           # extra sole thickness under the heel (a heel block or drop)
    shank: float                # lift of the sole bottom between heel block and ball
    seat: float                 # heel-seat height of a high heel (0 otherwise)
    heel_style: str
    inset: float                # how far the sole sticks out beyond the upper
    height_u: tuple[float, ...]  # knots of the upper height profile hu(u)
    height_h: tuple[float, ...]
    throat: float               # u of the front of the opening
    tongue: bool
    laces: int
    straps: int
    shaft: float                # shaft top height above the ground (boots; 0 = no shaft)
    boot_style: str
    strap_span: tuple[float, float] = (0.0, 0.0)  # u range of a slide's strap (0, 0: no slide)


def _design(kind: str, length: float, heel_style: str, rng: np.random.Generator) -> Design:
    s = length / 0.27  # heights scale with the shoe
    j = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731 - a short jitter helper
    common: dict[str, Any] = dict(kind=kind, length=length, heel_style=heel_style, tongue=False,
                                  laces=0, straps=0, shaft=0.0, boot_style="", seat=0.0,
                                  shank=0.0, heel_block=0.0)
    if kind == "heel":
        seat = j(0.05, 0.10) * min(1.0, s)
        return Design(**{**common, "seat": seat}, width=length * j(0.33, 0.36),
                      toe_radius=j(0.12, 0.22), toe_shift=j(0.0, 0.08), spring=0.004,
                      sole=0.007, inset=0.0015,
                      height_u=(0.0, 0.15, 0.35, 0.55, 0.65, 0.8, 1.0),
                      height_h=tuple(s * h for h in (j(0.05, 0.06), 0.045, j(0.028, 0.035),
                                                     0.03, j(0.036, 0.045), 0.033, 0.024)),
                      throat=j(0.6, 0.66))
    if kind in ("sneaker", "runner"):
        runner = kind == "runner"
        return Design(**{**common, "tongue": True, "laces": int(rng.integers(5, 8)),
                         "heel_block": j(0.008, 0.014) if runner else j(0.0, 0.004)},
                      width=length * j(0.37, 0.40), toe_radius=j(0.3, 0.38),
                      toe_shift=j(0.05, 0.12), spring=s * (j(0.018, 0.03) if runner
                                                          else j(0.008, 0.016)),
                      sole=s * (j(0.02, 0.028) if runner else j(0.015, 0.026)),
                      inset=j(0.004, 0.007),
                      height_u=(0.0, 0.1, 0.2, 0.3, 0.42, 0.55, 0.75, 1.0),
                      height_h=tuple(s * h for h in (j(0.07, 0.08), 0.064, j(0.055, 0.06),
                                                     0.064, j(0.074, 0.082), 0.07,
                                                     j(0.048, 0.055), 0.036)),
                      throat=j(0.33, 0.37))
    if kind == "derby":
        return Design(**{**common, "tongue": True, "laces": int(rng.integers(4, 6)),
                         "heel_block": s * j(0.014, 0.022), "shank": s * j(0.006, 0.01)},
                      width=length * j(0.35, 0.37), toe_radius=j(0.24, 0.32),
                      toe_shift=j(0.04, 0.1), spring=s * j(0.008, 0.014), sole=s * j(0.008, 0.012),
                      inset=j(0.002, 0.004),
                      height_u=(0.0, 0.1, 0.22, 0.34, 0.46, 0.6, 0.8, 1.0),
                      height_h=tuple(s * h for h in (j(0.062, 0.07), 0.058, j(0.048, 0.052),
                                                     0.052, j(0.066, 0.072), 0.06,
                                                     j(0.038, 0.044), 0.03)),
                      throat=j(0.37, 0.41))
    if kind == "boot":
        style = str(rng.choice(["lace", "chelsea"]))
        return Design(**{**common, "tongue": False, "laces": 6 if style == "lace" else 0,
                         "heel_block": s * j(0.018, 0.028), "shank": s * j(0.006, 0.01),
                         "shaft": s * j(0.13, 0.2), "boot_style": style},
                      width=length * j(0.37, 0.40), toe_radius=j(0.3, 0.38),
                      toe_shift=j(0.04, 0.1), spring=s * j(0.01, 0.018), sole=s * j(0.012, 0.018),
                      inset=j(0.003, 0.006),
                      height_u=(0.0, 0.2, 0.4, 0.55, 0.8, 1.0),
                      height_h=tuple(s * h for h in (0.075, 0.078, j(0.075, 0.085), 0.07,
                                                     j(0.045, 0.052), 0.038)),
                      throat=0.0)
    if kind == "kid":
        return Design(**{**common, "straps": int(rng.integers(1, 3))},
                      width=length * j(0.42, 0.46), toe_radius=j(0.38, 0.46),
                      toe_shift=j(0.02, 0.08), spring=s * j(0.012, 0.02), sole=s * j(0.02, 0.028),
                      inset=j(0.002, 0.004),
                      height_u=(0.0, 0.15, 0.3, 0.45, 0.6, 0.8, 1.0),
                      height_h=tuple(s * h for h in (j(0.08, 0.09), 0.07, 0.065, j(0.08, 0.09),
                                                     0.078, j(0.066, 0.075), 0.06)),
                      throat=j(0.42, 0.48))
    if kind in OPEN_TYPES:
        return _open_design(kind, length, s, j, common)
    raise ValueError(f"unknown shoe type {kind!r}; use one of {TYPES + OPEN_TYPES}")


def _open_design(kind: str, length: float, s: float, j: Callable[[float, float], float],
                 common: dict[str, Any]) -> Design:
    """The wide variety's open shoes: ``s`` scales heights, ``j`` draws a jitter."""
    if kind == "mule":  # the collar and counter cut down to a lip: the heel slips in from behind
        return Design(**{**common, "heel_block": s * j(0.01, 0.02)},
                      width=length * j(0.36, 0.39), toe_radius=j(0.26, 0.34),
                      toe_shift=j(0.04, 0.1), spring=s * j(0.008, 0.014), sole=s * j(0.012, 0.02),
                      inset=j(0.002, 0.005),
                      height_u=(0.0, 0.2, 0.32, 0.45, 0.6, 0.8, 1.0),
                      height_h=tuple(s * h for h in (0.012, 0.014, j(0.02, 0.03), j(0.055, 0.065),
                                                     0.06, j(0.04, 0.05), 0.032)),
                      throat=j(0.4, 0.46))
    # a slide: a thick footbed and one strap across the instep
    start = j(0.45, 0.55)
    return Design(**{**common, "heel_block": s * j(0.0, 0.01)},
                  width=length * j(0.36, 0.40), toe_radius=j(0.3, 0.4),
                  toe_shift=j(0.03, 0.1), spring=s * j(0.006, 0.012), sole=s * j(0.015, 0.03),
                  inset=j(0.001, 0.003),
                  height_u=(0.0, 0.3, 0.5, 0.65, 0.8, 1.0),
                  height_h=tuple(s * h for h in (0.03, 0.035, j(0.04, 0.05), j(0.04, 0.05),
                                                 0.035, 0.025)),
                  throat=0.3, strap_span=(start, start + j(0.15, 0.25)))


class ShoeField:
    """The SDF of one right shoe and of its parts, for the grid and for labelling vertices."""

    def __init__(self, d: Design, voxel: float):
        self.d = d
        L, W = d.length, d.width
        self.wall = max(0.0035, 2.1 * voxel)  # walls under ~2 voxels break up into holes
        self.footbed = max(0.003, 1.2 * voxel)
        self.foot = sdf.Table2D(self._footprint, (-0.02, -W), (L + 0.02, W), voxel / 3)
        rows = -self.foot.values
        self._hw_x = self.foot.lo[0] + self.foot.step * np.arange(rows.shape[0])
        self._hw = np.maximum(rows.max(axis=1), 1e-4)
        self._hu = PchipInterpolator(np.asarray(d.height_u) * L, d.height_h, extrapolate=True)

    # -- profiles along x -------------------------------------------------------------------
    def _footprint(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d = self.d
        L, W = d.length, d.width
        rh, rw, rb, rt = 0.33 * W, 0.3 * W, 0.5 * W, d.toe_radius * W
        heel = (rh, 0.0, 0.0)
        waist = (0.45 * L, -0.03 * W, 0.0)
        ball = (0.70 * L, 0.02 * W, 0.0)
        toe = (L - rt, d.toe_shift * W, 0.0)
        z = np.zeros_like(x + y)
        out = sdf.round_cone(x, y, z, heel, waist, rh, rw)
        out = sdf.smooth_union(out, sdf.round_cone(x, y, z, waist, ball, rw, rb), 0.02 * L)
        return sdf.smooth_union(out, sdf.round_cone(x, y, z, ball, toe, rb, rt), 0.02 * L)

    def half_width(self, x: np.ndarray) -> np.ndarray:
        return np.interp(x, self._hw_x, self._hw)

    def bottom(self, x: np.ndarray) -> np.ndarray:
        """Height of the sole's underside, zb(x)."""
        d = self.d
        u = x / d.length
        z = d.spring * sdf.smoothstep(0.72, 1.0, u) ** 2
        if d.seat > 0:
            z = z + d.seat * (1.0 - sdf.smoothstep(0.16, 0.62, u))
        if d.shank > 0:  # the arch between the heel block's front and the ball
            z = z + d.shank * sdf.smoothstep(0.27, 0.33, u) * (1 - sdf.smoothstep(0.4, 0.65, u))
        if d.kind == "runner":  # a bevelled heel
            z = z + 0.006 * (1.0 - sdf.smoothstep(0.0, 0.1, u))
        return z

    def thickness(self, x: np.ndarray) -> np.ndarray:
        d = self.d
        u = x / d.length
        if d.kind in ("sneaker", "runner"):  # a midsole that thins towards the toe (drop)
            return d.sole + d.heel_block * (1.0 - sdf.smoothstep(0.2, 0.75, u))
        return d.sole + d.heel_block * (1.0 - sdf.smoothstep(0.27, 0.29, u))

    def sole_top(self, x: np.ndarray) -> np.ndarray:
        return self.bottom(x) + self.thickness(x)

    def top(self, x: np.ndarray, y: np.ndarray, offset: float = 0.0) -> np.ndarray:
        """Height ht(x, y) of the upper's top surface (lowered by ``offset``, inset too)."""
        d = self.d
        edge = -(self.foot(x, y) + d.inset + offset)
        u = x / d.length
        closed = sdf.smoothstep(d.throat - 0.08, d.throat + 0.08, u)
        if d.kind == "boot":
            closed = np.ones_like(u)
        # a round dome over the closed vamp; behind the throat a shoulder much narrower than
        # the wall, so that the collar wall keeps its full height and a flat, clean top
        lip = 0.35 * self.wall
        rho = lip + (self.half_width(x) - lip) * closed
        s = np.clip(edge / rho, 0.0, 1.0)
        return self.sole_top(x) + self._hu(x) * np.sqrt(1.0 - (1.0 - s) ** 2) - offset

    # -- parts ------------------------------------------------------------------------------
    def sole(self, x, y, z) -> np.ndarray:
        zb = self.bottom(x)
        return sdf.extrude(self.foot(x, y), z, zb, zb + self.thickness(x), radius=0.003)

    def upper(self, x, y, z) -> np.ndarray:
        d = self.d
        out = np.maximum(np.maximum(self.foot(x, y) + d.inset, z - self.top(x, y)),
                         self.bottom(x) + 0.5 * self.thickness(x) - z)
        if d.shaft > 0:
            out = sdf.smooth_union(out, self.shaft(x, y, z, 0.0), 0.03)
        return out

    def _shaft_ellipse(self, x, y, z, offset: float) -> np.ndarray:
        d = self.d
        a, b = 0.2 * d.length - offset, 0.42 * d.width - offset
        cx = a + offset + 0.004 + 0.12 * np.maximum(z - self.d.sole, 0.0)
        q = np.sqrt(((x - cx) / a) ** 2 + (y / b) ** 2)
        return (q - 1.0) * min(a, b)

    def shaft(self, x, y, z, offset: float) -> np.ndarray:
        """The boot shaft (offset = 0) or the hole inside it (offset = wall), open at the top."""
        top = self.d.shaft + (1.0 if offset else 0.0)
        return sdf.extrude(self._shaft_ellipse(x, y, z, offset), z, self.d.sole, top,
                           radius=0.004 if not offset else 0.0)

    def cavity(self, x, y, z) -> np.ndarray:
        d = self.d
        w = self.wall
        floor = self.sole_top(x) + self.footbed
        inner = np.maximum(np.maximum(self.foot(x, y) + d.inset + w, z - self.top(x, y, w)),
                           floor - z)
        if d.kind == "boot":
            column = np.maximum(self._shaft_ellipse(x, y, z, w), floor - z)
        else:
            ax = 0.5 * d.throat * d.length
            front = np.sqrt(((x - ax) / ax) ** 2 + (y / (0.8 * d.width)) ** 2) - 1.0
            column = np.maximum(np.maximum(self.foot(x, y) + d.inset + w, front * ax * 0.5),
                                floor - z)
        return sdf.smooth_union(inner, column, 0.004)

    def heel_post(self, x, y, z) -> np.ndarray:
        d = self.d
        L, W, H = d.length, d.width, d.seat
        if d.heel_style == "stiletto":
            return sdf.round_cone(x, y, z, (0.13 * L, 0, 0.005), (0.085 * L, 0, H + 0.004),
                                  0.005, min(0.016, 0.22 * W))
        t = np.clip(z / H, 0.0, 1.0)
        ax, ay = 0.07 * L + 0.03 * L * t, 0.2 * W + 0.08 * W * t
        cx = 0.1 * L + 0.02 * L * t
        q = ((np.abs(x - cx) / ax) ** 4 + (np.abs(y) / ay) ** 4) ** 0.25
        return sdf.smooth_intersect((q - 1.0) * np.minimum(ax, ay),
                                    np.maximum(-z, z - H - 0.01), 0.002)

    def _tongue_top(self, x: np.ndarray) -> np.ndarray:
        """Height of the tongue's top along x: on the instep, rising out of the opening."""
        xt = self.d.throat * self.d.length
        at_throat = self.top(np.full_like(x, xt), np.zeros_like(x))
        return np.where(x < xt, at_throat + 0.6 * (xt - x),
                        self.top(np.maximum(x, xt), np.zeros_like(x))) + 0.004

    def tongue(self, x, y, z) -> np.ndarray:
        d = self.d
        L, W = d.length, d.width
        x0, x1 = (d.throat - 0.06) * L, (d.throat + 0.27) * L
        zt = self._tongue_top(x)
        cx, hx, hy = 0.5 * (x0 + x1), 0.5 * (x1 - x0), 0.19 * W
        rect = np.maximum(np.abs(x - cx) - hx, np.abs(y) - hy)
        return sdf.extrude(rect, z, zt - 0.007, zt, radius=0.0025)

    def laces(self, x, y, z) -> np.ndarray:
        d = self.d
        L, W = d.length, d.width
        out = np.full(np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z)), np.inf)
        r = max(0.0025, 0.009 * L)
        if d.kind == "boot":  # eyelets up the front of the shaft
            a, b = 0.2 * d.length, 0.42 * d.width
            for i in range(d.laces):
                h = d.sole + 0.06 + (d.shaft - d.sole - 0.08) * i / max(d.laces - 1, 1)
                cx = a + 0.004 + 0.12 * (h - d.sole) + a * np.cos(0.7)
                out = np.minimum(out, sdf.capsule(x, y, z, (cx, -b * np.sin(0.7), h),
                                                  (cx, b * np.sin(0.7), h), r))
            return out
        for i in range(d.laces):
            xi = (d.throat + 0.03 + 0.2 * i / max(d.laces - 1, 1)) * L
            zi = float(self._tongue_top(np.array(xi))) + 0.3 * r
            out = np.minimum(out, sdf.capsule(x, y, z, (xi - 0.003, -0.21 * W, zi - 0.004),
                                              (xi + 0.003, 0.21 * W, zi - 0.004), r))
        return out

    def straps(self, x, y, z) -> np.ndarray:
        """Hook-and-loop straps: bands of the upper grown by 3 mm, ending above the sole."""
        d = self.d
        out = np.full(np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z)), np.inf)
        grown = np.maximum(self.upper(x, y, z) - 0.003, self.sole_top(x) + 0.008 - z)
        for i in range(d.straps):
            xs = (d.throat + 0.06 + 0.14 * i) * d.length
            band = np.abs(x - xs) - 0.045 * d.length
            out = np.minimum(out, sdf.smooth_intersect(band, grown, 0.002))
        return out

    def strap(self, x, y, z) -> np.ndarray:
        """A slide's strap: the upper's shell (upper minus cavity) within ``strap_span``."""
        d = self.d
        shell = sdf.smooth_subtract(self.upper(x, y, z), self.cavity(x, y, z), 0.003)
        band = np.maximum(d.strap_span[0] * d.length - x, x - d.strap_span[1] * d.length)
        return sdf.smooth_intersect(shell, band, 0.002)

    # -- the whole shoe ---------------------------------------------------------------------
    def __call__(self, x, y, z) -> np.ndarray:
        d = self.d
        if d.strap_span[1] > 0:
            return sdf.smooth_union(self.sole(x, y, z), self.strap(x, y, z), 0.004)
        solid = sdf.smooth_union(self.sole(x, y, z), self.upper(x, y, z), 0.004)
        if d.seat > 0:
            solid = sdf.smooth_union(solid, self.heel_post(x, y, z), 0.008)
        solid = sdf.smooth_subtract(solid, self.cavity(x, y, z), 0.003)
        if d.tongue:
            solid = sdf.smooth_union(solid, self.tongue(x, y, z), 0.003)
        if d.laces:
            solid = np.minimum(solid, self.laces(x, y, z))
        if d.straps:
            solid = np.minimum(solid, self.straps(x, y, z))
        return solid


def _bounds(d: Design) -> tuple[np.ndarray, np.ndarray]:
    """A box (lo, hi) that holds the whole shoe."""
    high = max(d.height_h) + d.seat + d.sole + d.heel_block + 0.03
    return (np.array([-0.01, -0.6 * d.width, -0.005]),
            np.array([d.length + 0.01, 0.6 * d.width, max(high, d.shaft + 0.01)]))


def build(rng: np.random.Generator, given: dict, wide: bool = False) -> tuple:
    """A shoe mesh, its vertex colours (V, 3) in [0, 1] and its metadata."""
    kind = pick(rng, TYPES + OPEN_TYPES if wide else TYPES, given, "type")
    side = pick(rng, ("left", "right"), given, "side")
    length = uniform(rng, *LENGTHS[kind], given, "length")
    heel_style = pick(rng, HEEL_STYLES, given, "heel_style")
    pattern = pick(rng, tx.PATTERNS, given, "pattern")
    if "heel_style" in given and kind != "heel":
        raise ValueError(f"heel_style applies to type='heel' only, not type={kind!r}")
    design = _design(kind, length, heel_style, rng)
    lo, hi = _bounds(design)
    voxel = float(np.max(hi - lo)) / GRID_CELLS[kind]
    field = ShoeField(design, voxel)
    mesh = sdf.mesh_from_sdf(field, lo, hi, voxel)
    colors = _paint(field, mesh, pattern, rng, voxel)
    if side == "left":
        mesh.apply_transform(np.diag([1.0, -1.0, 1.0, 1.0]))
    meta = {"type": kind, "side": side, "length": length, "pattern": pattern}
    if kind == "heel":
        meta.update(heel_style=heel_style, heel_height=design.seat)
    if kind == "boot":
        meta["boot_style"] = design.boot_style
    return mesh, colors, meta


UPPER_FAMILIES = {"heel": ["bright", "dark", "neutral", "pastel", "leather"],
                  "sneaker": ["bright", "neutral", "dark", "pastel"],
                  "derby": ["leather"], "boot": ["leather", "dark", "neutral"],
                  "runner": ["bright", "neutral", "dark"], "kid": ["bright", "pastel"],
                  "slide": ["bright", "dark", "neutral", "pastel"], "mule": ["leather", "dark",
                                                                            "neutral"]}


def _paint(field: ShoeField, mesh, pattern: str, rng: np.random.Generator,
           voxel: float) -> np.ndarray:
    """Per-vertex colours: sole, upper (with its pattern), lining, laces, straps, heel, logo."""
    d = field.d
    v = np.asarray(mesh.vertices)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    upper = tx.random_color(rng, str(rng.choice(UPPER_FAMILIES[d.kind])))
    second = tx.contrasting_color(rng, upper)
    colors = tx.paint(v, upper, rng, pattern, second, scale=0.08)
    parts = {"sole": field.sole(x, y, z), "upper": field.upper(x, y, z)}
    if d.seat > 0:
        parts["heel"] = field.heel_post(x, y, z)
    names = list(parts)
    label = np.array(names)[np.argmin(np.stack([parts[n] for n in names]), axis=0)]
    sole_color = tx.random_color(rng, "sole")
    is_sole = label == "sole"
    colors[is_sole] = sole_color
    if d.kind in ("sneaker", "runner", "kid", "boot"):  # a darker outsole under the midsole
        outsole = is_sole & (z < field.bottom(x) + 0.35 * field.thickness(x))
        colors[outsole] = tx.random_color(rng, str(rng.choice(["dark", "sole"])))
    if d.seat > 0:
        colors[label == "heel"] = (upper if rng.random() < 0.5 else sole_color)
    accent = second if pattern == "solid" else tx.random_color(rng, "neutral")
    if d.kind in ("sneaker", "runner", "kid") and rng.random() < 0.7:
        u = x / d.length
        colors[(label == "upper") & ((u < 0.1) | (u > 0.88))] = accent  # heel counter, toe cap
    colors[np.abs(field.cavity(x, y, z)) < 0.8 * voxel] = tx.random_color(rng, "neutral")
    tongue = upper if rng.random() < 0.5 else accent
    if d.tongue:
        colors[np.abs(field.tongue(x, y, z)) < 0.8 * voxel] = tongue
    if d.laces:
        colors[field.laces(x, y, z) < 0.8 * voxel] = tx.contrasting_color(rng, tongue)
    if d.straps:
        colors[field.straps(x, y, z) < 0.8 * voxel] = accent
    if pattern == "logo" or d.kind in ("sneaker", "runner"):
        sole_top = field.sole_top(np.array([0.5 * d.length]))[0]
        center = np.array([0.5 * d.length, -0.4 * d.width, sole_top + 0.025])
        mask = tx.stamp_logo(v, mesh.vertex_normals, center, [1.0, 0, 0], [0, -1.0, 0],
                             0.02 * d.length / 0.27 * 1.4,
                             str(rng.choice(["swoosh", "star", "circle", "chevron", "triangle"])))
        colors[mask & (label == "upper")] = accent
    return colors
