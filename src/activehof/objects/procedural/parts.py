"""Objects assembled from parts: their smooth union, its mesh, and colours by part.

The fruit, tool and toy classes are a few primitives each (ellipsoids, tapered tubes, rounded
boxes). Each :class:`Part` carries its SDF and its paint; a vertex takes the paint of the part
whose surface is nearest (the smallest SDF value there), so a blend between two parts splits
along the middle of the fillet.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from activehof.objects import textures as tx
from activehof.objects.procedural import sdf
from activehof.objects.procedural.params import Choice, Range, Spec, pick, uniform, widened

# triangles an assembled object aims for: within the 5k-32k of every procedural class
FACES = 16000


@dataclass(frozen=True)
class Paint:
    """How a part is painted."""

    color: np.ndarray
    """(3,) RGB in [0, 1]: the base colour."""
    pattern: str = "solid"
    """The :data:`activehof.objects.textures.PATTERNS` entry it is painted with."""
    second: np.ndarray | None = None
    """(3,) the pattern's second colour (None: a contrasting one)."""


@dataclass(frozen=True)
class Part:
    """One primitive of an assembled object."""

    field: sdf.SDF
    """Its SDF (negative inside, metres)."""
    paint: Paint


def assemble(parts: list[Part], blend: float, lo, hi,
             rng: np.random.Generator) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The smooth union (fillet radius ``blend``, m) of ``parts`` extracted inside the box
    ``lo``-``hi`` (3,) and its vertex colours (V, 3; ``rng`` draws the patterns).

    Raises ValueError when the parts are empty or their union is (the box misses them).
    """
    if not parts:
        raise ValueError("an assembled object needs at least one part")

    def field(x, y, z):
        out = parts[0].field(x, y, z)
        for part in parts[1:]:
            out = sdf.smooth_union(out, part.field(x, y, z), blend)
        return out

    mesh, voxel = sdf.mesh_of_faces(field, lo, hi, FACES)
    return mesh, paint_parts(mesh, parts, voxel, rng)


def paint_parts(mesh: trimesh.Trimesh, parts: list[Part], voxel: float,
                rng: np.random.Generator) -> np.ndarray:
    """Colours (V, 3): each vertex in the paint of its nearest part, patterns at a feature size
    of 20 voxels (``rng`` draws them)."""
    points = np.asarray(mesh.vertices)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    nearest = np.argmin(np.stack([part.field(x, y, z) for part in parts]), axis=0)
    colors = np.empty((len(points), 3))
    for i, part in enumerate(parts):
        mine = nearest == i
        if not mine.any():  # a part buried inside the others
            continue
        colors[mine] = tx.paint(points[mine], part.paint.color, rng, part.paint.pattern,
                                part.paint.second, scale=20 * voxel)
    return colors


Builder = Callable[[np.random.Generator, float, Paint, Paint], tuple[list[Part], float]]
"""Builds one type from the generator, its size (m) and its two paints: the parts and the
fillet radius (m) of their union."""


@dataclass(frozen=True)
class Assembly:
    """A class of assembled objects: its types, their sizes, paints and builders.

    :meth:`build` is the class module's ``build``: it draws the type, the size, the pattern and
    the two paints in that order (each overridable by the caller's parameters, see
    :mod:`activehof.objects.procedural.params`), then the type's builder draws its shape.
    """

    sizes: dict[str, tuple[float, float]]
    """Type -> the size range (m) the standard variety draws from."""
    bounds: tuple[float, float]
    """The smallest and the largest size (m) a caller may ask for (the largest caps the wide
    variety)."""
    size_name: str
    """The size parameter's name ("size", "length")."""
    patterns: tuple[str, ...]
    """The patterns the main paint draws from."""
    paints: Callable[[np.random.Generator, str, str], tuple[Paint, Paint]]
    """(generator, type, pattern) -> the main paint and the second one."""
    builders: dict[str, Builder]
    """Type -> its builder."""
    reach: float
    """Half the side of the loose box the shape is extracted from, in sizes."""

    def params(self, type_help: str, size_help: str, pattern_help: str) -> dict[str, Spec]:
        """The class's ``PARAMS``: its type, its size and its pattern, with their help lines."""
        return {"type": Choice(tuple(self.sizes), type_help),
                self.size_name: Range(*self.bounds, size_help),
                "pattern": Choice(self.patterns, pattern_help)}

    def build(self, rng: np.random.Generator, given: dict, wide: bool = False) -> tuple:
        """A mesh, its vertex colours (V, 3) in [0, 1] and its metadata."""
        kind = pick(rng, tuple(self.sizes), given, "type")
        lo, hi = widened(self.sizes[kind], self.bounds) if wide else self.sizes[kind]
        size = uniform(rng, lo, hi, given, self.size_name)
        pattern = pick(rng, self.patterns, given, "pattern")
        main, second = self.paints(rng, kind, pattern)
        parts, blend = self.builders[kind](rng, size, main, second)
        box = np.full(3, self.reach * size)
        mesh, colors = assemble(parts, blend, -box, box, rng)
        return mesh, colors, {"type": kind, self.size_name: size, "pattern": pattern}
