"""Mesh import, validation, normalisation and surface sampling (through trimesh).

Every mesh that enters activehof is a single ``trimesh.Trimesh`` in metres, z up, resting on the
table plane z = 0 and centred in x/y (docs/conventions.md). Textures (UVs + image) and
vertex/material colours are kept on ``mesh.visual``.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

import numpy as np
import trimesh

from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace, fit_radius

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
# Objects a wrist camera inspects: between 5 mm and 3 m across once in metres.
MIN_EXTENT_M, MAX_EXTENT_M = 0.005, 3.0
SUPPORTED_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")


class MeshError(ValueError):
    """A mesh that cannot be used: missing, empty, non-finite or absurdly scaled."""


def load_mesh(path: str | Path, units: str = "m", scale: float = 1.0) -> trimesh.Trimesh:
    """Load an OBJ/PLY/GLB/STL file as one triangle mesh in metres, textures kept.

    ``units`` names the file's length unit ("m", "cm" or "mm"); ``scale`` is a further factor
    (a URDF's mesh scale), applied before the size check. Scenes with several geometries
    are merged into one mesh. Raises :class:`MeshError` with what to do when the file is missing,
    unreadable, empty, non-finite or implausibly scaled.
    """
    path = Path(path)
    if not path.exists():
        raise MeshError(f"mesh file not found: {path}")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise MeshError(f"unsupported mesh format {path.suffix!r} ({path}); "
                        f"use one of {', '.join(SUPPORTED_SUFFIXES)}")
    if units not in UNIT_SCALE:
        raise MeshError(f"unknown unit {units!r}; use one of {sorted(UNIT_SCALE)}")
    try:
        loaded = trimesh.load(path, process=False)
    except ModuleNotFoundError as exc:  # a reader's optional dependency, not a bad file
        raise MeshError(f"reading {path} needs the Python package {exc.name!r}, which is not "
                        f"installed: pip install {exc.name}") from exc
    except Exception as exc:  # trimesh raises many kinds; report them as one
        raise MeshError(f"{path} is not a valid {path.suffix.lower()[1:].upper()} mesh (the "
                        f"reader says: {type(exc).__name__}: {' '.join(str(exc).split())}); "
                        "check that it is a complete mesh file of that format") from exc
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise MeshError(f"{path} holds no triangle mesh")
        # trimesh types concatenate() as returning any Geometry; of Trimeshes it makes a Trimesh
        mesh = geoms[0] if len(geoms) == 1 else cast(trimesh.Trimesh,
                                                     trimesh.util.concatenate(geoms))
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    else:
        raise MeshError(f"{path} holds a {type(loaded).__name__}, not a triangle mesh")
    if UNIT_SCALE[units] * scale != 1.0:
        mesh.apply_scale(UNIT_SCALE[units] * scale)
    validate_mesh(mesh, name=str(path))
    return mesh


def validate_mesh(mesh: trimesh.Trimesh, name: str = "mesh") -> None:
    """Raise :class:`MeshError` if the mesh is empty, non-finite, or not object-sized in metres."""
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshError(f"{name} is empty (no faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{name} has non-finite vertex coordinates (NaN or inf); repair the mesh")
    extent = float(np.max(mesh.extents))
    if extent > MAX_EXTENT_M:
        raise MeshError(f"{name} is {extent:.3g} m across, too large for a tabletop object; "
                        "if the file is in millimetres or centimetres pass units='mm'/'cm' "
                        "(CLI: --units mm)")
    if extent < MIN_EXTENT_M:
        raise MeshError(f"{name} is {extent:.3g} m across, smaller than {MIN_EXTENT_M} m; "
                        "check its units (activehof expects metres)")
    if mesh.area <= 0:
        raise MeshError(f"{name} has zero surface area (degenerate faces only)")


def normalize_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy resting on z = 0 and centred in x/y (bounding-box centre); orientation kept."""
    out = mesh.copy()
    lo, hi = out.bounds
    out.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    return out


def bounding_radius(mesh: trimesh.Trimesh, center: np.ndarray) -> float:
    """Radius of the smallest sphere around ``center`` that holds every vertex."""
    return float(np.max(np.linalg.norm(mesh.vertices - np.asarray(center), axis=1)))


def object_center(mesh: trimesh.Trimesh) -> np.ndarray:
    """The point cameras look at: the centre of the mesh's bounding box, (3,)."""
    return np.asarray(mesh.bounds.mean(axis=0))


def viewspace_around(mesh: trimesh.Trimesh, intrinsics: Intrinsics,
                     radius: float | None = None) -> ViewSpace:
    """The view space of a mesh (the one rule for datasets, planning and the robot cell): the
    hemisphere around the mesh's bounding-box centre, resting on the mesh's lowest point (a mesh
    may lie far from the origin), radius by default ``fit_radius`` of its bounding radius."""
    center = object_center(mesh)
    if radius is None:
        radius = fit_radius(bounding_radius(mesh, center), intrinsics)
    return ViewSpace((float(center[0]), float(center[1]), float(center[2])), float(radius),
                     ground_z=float(mesh.bounds[0, 2]))


def sample_surface(mesh: trimesh.Trimesh, count: int, seed: int = 0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` points uniform by area on the surface and their unit face normals.

    Deterministic for a seed. Returns (points (N, 3), normals (N, 3)).
    """
    points, face_idx = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(points), np.asarray(mesh.face_normals[face_idx])
