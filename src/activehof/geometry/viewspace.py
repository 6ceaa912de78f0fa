"""The viewing space W: camera centres on a hemisphere (a spherical cap) around the object.

Every candidate camera looks at the cap's centre (the paper: "the optical axis (Z) points toward
the center"). Elevation is measured from the horizontal plane through the centre; azimuth from
world +x towards +y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from activehof.geometry.camera import Intrinsics, look_at


def epsilon_net_count(area: float, epsilon: float, c: float = 1.0) -> int:
    """Number of random viewpoints n = ceil(c * (A/eps) * log(A/eps)) (Haussler & Welzl).

    If every surface point is visible from a disk of area ``epsilon`` on a viewing space of area
    ``area``, n uniform samples hit every such region with high probability (the paper's
    epsilon-net argument). ``c`` is the constant hidden in the O(); ``epsilon`` may also be given
    as a fraction of ``area`` by passing area=1.
    """
    if area <= 0 or epsilon <= 0:
        raise ValueError(
            f"epsilon_net_count needs area > 0 and epsilon > 0 (got {area}, {epsilon})")
    ratio = area / epsilon
    if ratio <= 1.0:
        return 1
    return max(1, math.ceil(c * ratio * math.log(ratio)))


@dataclass(frozen=True)
class ViewSpace:
    """A spherical cap of camera centres around ``center``."""

    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Point every camera looks at, world frame (metres)."""
    radius: float = 0.5
    """Distance of every camera centre from ``center`` (metres)."""
    min_elevation_deg: float = 10.0
    """Lowest elevation of a camera above the horizontal plane through ``center``."""
    max_elevation_deg: float = 85.0
    """Highest elevation; below 90 so that no camera looks straight down."""
    ground_z: float = 0.0
    """Height of the plane the object rests on (the table), world frame (metres)."""

    def __post_init__(self) -> None:
        if len(self.center) != 3 or not np.all(np.isfinite(np.asarray(self.center, float))):
            raise ValueError(f"ViewSpace center must be 3 finite coordinates in metres, got "
                             f"{self.center}")
        if not np.isfinite(self.ground_z):
            raise ValueError(f"ViewSpace ground_z must be a finite height in metres, got "
                             f"{self.ground_z}")
        if self.radius <= 0 or not np.isfinite(self.radius):
            raise ValueError(
                f"ViewSpace radius must be a positive number of metres, got {self.radius}")
        if not -90.0 <= self.min_elevation_deg < self.max_elevation_deg <= 90.0:
            raise ValueError("ViewSpace needs -90 <= min_elevation_deg < max_elevation_deg <= 90, "
                             f"got {self.min_elevation_deg}, {self.max_elevation_deg}")

    @property
    def object_origin(self) -> np.ndarray:
        """(3,) the object frame's origin in the world: below ``center`` on the ground plane.

        The learned predictor works in this frame (its training objects stand on z = 0,
        centred at x = y = 0), so that an object anywhere in the world is seen as in training.
        """
        return np.array([self.center[0], self.center[1], self.ground_z])

    @property
    def area(self) -> float:
        """Surface area of the cap in square metres: 2 pi r^2 (sin e_max - sin e_min)."""
        lo, hi = np.radians([self.min_elevation_deg, self.max_elevation_deg])
        return float(2 * np.pi * self.radius**2 * (np.sin(hi) - np.sin(lo)))

    def epsilon_net_count(self, epsilon_fraction: float = 0.02, c: float = 1.0) -> int:
        """ε-net sample count with ε given as a fraction of the cap's area."""
        return epsilon_net_count(self.area, epsilon_fraction * self.area, c)

    def points_from_angles(self, azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
        """Camera centres (V, 3) from azimuth and elevation in radians."""
        az, el = np.asarray(azimuth, float), np.asarray(elevation, float)
        d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)
        return np.asarray(self.center) + self.radius * d

    def angles(self, centers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(azimuth, elevation) in radians of camera centres (V, 3)."""
        d = np.atleast_2d(centers) - np.asarray(self.center)
        az = np.arctan2(d[:, 1], d[:, 0])
        el = np.arcsin(np.clip(d[:, 2] / np.linalg.norm(d, axis=1), -1, 1))
        return az, el

    def contains(self, centers: np.ndarray, tol: float = 1e-6) -> NDArray[np.bool_]:
        """Boolean (V,): the centres lie on the cap (radius and elevation range)."""
        d = np.atleast_2d(centers) - np.asarray(self.center)
        r = np.linalg.norm(d, axis=1)
        _, el = self.angles(centers)
        el = np.degrees(el)
        on_cap: NDArray[np.bool_] = ((np.abs(r - self.radius) <= tol * max(1.0, self.radius))
                                     & (el >= self.min_elevation_deg - 1e-6)
                                     & (el <= self.max_elevation_deg + 1e-6))
        return on_cap

    def poses(self, centers: np.ndarray) -> np.ndarray:
        """Look-at camera_to_world poses (V, 4, 4) for centres (V, 3)."""
        return look_at(np.atleast_2d(centers), np.asarray(self.center))

    def _z_range(self) -> tuple[float, float]:
        return (float(np.sin(np.radians(self.min_elevation_deg))),
                float(np.sin(np.radians(self.max_elevation_deg))))

    def sample_uniform(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """n centres uniform in area on the cap (Archimedes: z uniform), shape (n, 3)."""
        rng = np.random.default_rng(rng)
        lo, hi = self._z_range()
        z = rng.uniform(lo, hi, n)
        az = rng.uniform(-np.pi, np.pi, n)
        return self.points_from_angles(az, np.arcsin(z))

    def fibonacci(self, n: int, offset: float = 0.0) -> np.ndarray:
        """n centres on a Fibonacci lattice over the cap: near-uniform, deterministic, (n, 3)."""
        lo, hi = self._z_range()
        i = np.arange(n) + 0.5
        z = lo + (hi - lo) * i / n
        golden = np.pi * (3.0 - np.sqrt(5.0))
        az = np.mod(golden * np.arange(n) + offset + np.pi, 2 * np.pi) - np.pi
        return self.points_from_angles(az, np.arcsin(z))

    def grid(self, n_azimuth: int = 12, elevations_deg: tuple[float, ...] = (15, 35, 55, 75)
             ) -> np.ndarray:
        """The fixed dataset grid: rings of ``n_azimuth`` views at the given elevations.

        The paper's dataset photographs each object from a hemisphere of views on rings; the
        default 12 x 4 = 48 views is the grid of our datasets. Rings are staggered by half an
        azimuth step so that consecutive rings do not line up. Shape (len(elev) * n_azimuth, 3),
        ordered ring by ring, azimuth increasing (neighbours in the list are neighbours on W).
        """
        centers = []
        for ring, el in enumerate(elevations_deg):
            az = 2 * np.pi * (np.arange(n_azimuth) + 0.5 * (ring % 2)) / n_azimuth
            centers.append(self.points_from_angles(az, np.full(n_azimuth, np.radians(el))))
        return np.concatenate(centers)


FRAMING_MARGIN = 1.25
"""How much larger than the object's bounding sphere the sphere is that the narrower half field
of view of every camera of W just fits (the default view-space radius rule)."""


def fit_radius(bounds_radius: float, intrinsics: Intrinsics,
               margin: float = FRAMING_MARGIN) -> float:
    """Camera distance at which a sphere of ``bounds_radius`` fills the image with a margin.

    The rule behind every default radius in activehof: the object's bounding sphere, grown by
    ``margin``, just fits the narrower half field of view: d = margin * r / sin(half_fov).
    """
    if not (np.isfinite(bounds_radius) and bounds_radius > 0):
        raise ValueError(f"fit_radius needs a finite positive bounding radius in metres, got "
                         f"{bounds_radius}")
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"fit_radius needs a finite positive margin, got {margin}")
    half = min(intrinsics.half_fov)
    return float(margin * bounds_radius / np.sin(half))
