"""A point set that carries what the fast visibility derives from it, computed once."""

from __future__ import annotations

import numpy as np

from activehof.geometry.visibility.normals import surface_geometry
from activehof.geometry.visibility.orientation import orient_normals
from activehof.geometry.visibility.points import checked_points
from activehof.geometry.visibility.splat import FastVisibilityConfig


class PointSet:
    """Points (N, 3) carrying what the fast visibility derives from them, computed once: the
    point spacing and normals (:func:`surface_geometry`) and their orientation by a vote of
    views (:func:`orient_normals`, per spacing and settings). A planner scores its past,
    reference and candidate views of one prediction in separate calls: wrapping the prediction
    once makes those calls share the work. Plain arrays work everywhere too (without sharing).
    """

    def __init__(self, points: np.ndarray):
        self.points = checked_points(points)
        self._geometry: tuple[float, np.ndarray] | None = None
        self._oriented: dict[tuple[float, FastVisibilityConfig],
                             tuple[np.ndarray, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.points)

    def geometry(self) -> tuple[float, np.ndarray]:
        """(spacing, normals (N, 3), any sign)."""
        if self._geometry is None:
            self._geometry = surface_geometry(self.points)
        return self._geometry

    def oriented(self, spacing: float, config: FastVisibilityConfig
                 ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`orient_normals` of the own normals for ``spacing`` and ``config``."""
        # The frozen config is the key: a field added to it can never be left out of the key.
        key = (spacing, config)
        if key not in self._oriented:
            self._oriented[key] = orient_normals(self.points, self.geometry()[1], spacing,
                                                 config)
        return self._oriented[key]


def point_array(points: np.ndarray | PointSet) -> np.ndarray:
    """The (N, 3) float64 points of a :class:`PointSet`, or an array checked as such."""
    if isinstance(points, PointSet):
        return points.points
    return checked_points(points)
