"""Procedural object classes: shoes, mugs, cups, bowls, bottles, boxes/cans, and fruit, tools and
toys assembled from parts (``parts.py``).

>>> from activehof.objects.procedural import CLASSES, generate, class_params
>>> mesh = generate("shoe", 3, type="boot", side="left", length=0.27)
>>> shallow = generate("mug", 3, variety="wide")  # the wider ranges of VARIETIES

Every class builds a signed distance field and extracts it with marching cubes (``sdf.py``), so
meshes are watertight. A mesh is in metres, rests on z = 0 with its bounding-box centre at
x = y = 0, carries uint8 RGBA vertex colours (``mesh.visual.vertex_colors``) and its semantic
label in ``mesh.metadata`` ({"class", "seed", and the class's parameters}). The same class,
seed and parameters always give the same mesh; unspecified parameters are drawn from the seed.

Two varieties: ``standard`` draws the ranges the shipped models were trained on; ``wide`` draws
from wider ranges and adds shapes the standard variety never makes (open shoes: slides and
mules; shallow and deep mugs with no, one or two handles; lidded cups and boxes; plates to deep
bowls; flat boxes and squat cans). A standard object is the same whether or not ``wide`` exists:
the wide draws only happen under ``variety="wide"``.
"""

from __future__ import annotations

import importlib
import zlib
from types import ModuleType
from typing import Any

import numpy as np
import trimesh

from activehof.objects import textures
from activehof.objects.procedural.params import Choice, Range, Spec, check_params
from activehof.objects.procedural.sdf import place_upright

# class name -> module in this package defining PARAMS and build(rng, given)
CLASSES: tuple[str, ...] = ("shoe", "mug", "cup", "bowl", "bottle", "box", "fruit", "tool", "toy")
# The parameter distributions a seed draws from (see the module docstring).
VARIETIES: tuple[str, ...] = ("standard", "wide")

__all__ = ["CLASSES", "VARIETIES", "Choice", "Range", "class_params", "generate"]


def _module(class_name: str) -> ModuleType:
    if class_name not in CLASSES:
        raise ValueError(f"unknown object class {class_name!r}; known classes: "
                         f"{', '.join(CLASSES)}")
    return importlib.import_module(f"{__name__}.{class_name}")


def class_params(class_name: str) -> dict[str, Spec]:
    """The parameters of a class: name -> :class:`Choice` or :class:`Range` (with ``help``)."""
    return dict(_module(class_name).PARAMS)


def generate(class_name: str, seed: int, variety: str = "standard",
             **params: Any) -> trimesh.Trimesh:
    """One object of ``class_name`` from ``seed`` (a non-negative int).

    ``variety`` picks the distributions the seed draws from (:data:`VARIETIES`). ``params``
    fix some of the class's parameters (see :func:`class_params`); the rest are drawn from the
    seed. Raises ValueError for an unknown class or variety, an unknown parameter or a value out
    of its range. Returns a watertight ``trimesh.Trimesh`` (V vertices, F faces) with (V, 4)
    uint8 vertex colours and ``metadata`` = {"class", "seed", "variety", parameters...}.
    """
    module = _module(class_name)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if variety not in VARIETIES:
        raise ValueError(f"unknown variety {variety!r}; use one of {', '.join(VARIETIES)}")
    given = check_params(class_name, module.PARAMS, params)
    # the class name is mixed in so that seed 3 of two classes do not share random draws
    rng = np.random.default_rng([int(seed), zlib.crc32(class_name.encode())])
    mesh, colors, meta = module.build(rng, given, wide=variety == "wide")
    place_upright(mesh)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=textures.to_rgba8(colors))
    mesh.metadata.update({"class": class_name, "seed": int(seed), "variety": variety, **meta})
    return mesh
