"""Where dataset objects come from: procedural generators or a folder of mesh files."""

from __future__ import annotations

import csv
import re
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import trimesh

from activehof.objects.mesh import MeshError, load_mesh, normalize_mesh

_T = TypeVar("_T")


@dataclass(frozen=True)
class ObjectSource:
    """One object to put in a dataset: an id, its class, its split and how to make its mesh.

    Plain data (picklable), so that worker processes can make the mesh themselves: either a
    procedural generator's seed, or a mesh file path.
    """

    object_id: str
    class_name: str
    split: str
    seed: int | None = None
    """Generator seed for a procedural object (``path`` is None)."""
    path: str | None = None
    """Mesh file for an imported object."""
    units: str = "m"
    """Length unit of the mesh file."""
    scale: float = 1.0
    """Extra scale factor applied after the unit (e.g. a URDF's mesh scale)."""
    variety: str = "standard"
    """Parameter distributions of a procedural object (``objects.procedural.VARIETIES``)."""

    @property
    def description(self) -> str:
        if self.path is not None:
            return f"mesh {self.path}"
        wide = "" if self.variety == "standard" else f" ({self.variety})"
        return f"procedural {self.class_name}{wide} seed {self.seed}"

    def make_mesh(self) -> trimesh.Trimesh:
        """The normalised mesh (metres, on z = 0, centred in x/y)."""
        if self.path is not None:
            return normalize_mesh(load_mesh(self.path, units=self.units, scale=self.scale))
        from activehof.objects.procedural import generate

        if self.seed is None:  # the error generate() raises for it
            raise ValueError("seed must be a non-negative integer, got None")
        return normalize_mesh(generate(self.class_name, self.seed, self.variety))


def split_indices(count: int, test_fraction: float, seed: int) -> np.ndarray:
    """Boolean (count,) marking the test objects: a seeded permutation's last share."""
    if not 0.0 <= test_fraction < 1.0:
        raise ValueError(f"test fraction must be in [0, 1), got {test_fraction}")
    n_test = int(round(count * test_fraction))
    if count > 1 and test_fraction > 0:
        n_test = min(max(n_test, 1), count - 1)
    is_test = np.zeros(count, dtype=bool)
    is_test[np.random.default_rng(seed).permutation(count)[:n_test]] = True
    return is_test


def object_seed(base_seed: int, class_name: str, index: int) -> int:
    """A seed per generated object, stable across runs and independent between classes."""
    class_key = int.from_bytes(class_name.encode()[:8].ljust(8, b"\0"), "little")
    return int(np.random.SeedSequence([base_seed, class_key, index]).generate_state(1)[0])


def procedural_sources(counts: dict[str, int], test_fraction: float, seed: int
                       ) -> list[ObjectSource]:
    """Objects from the procedural generators: ``counts`` maps a class name -> how many.

    A key ``CLASS:VARIETY`` (e.g. ``shoe:wide``) draws from that variety; its objects are named
    ``shoe-wide-0000`` ... and seeded apart from the standard ones, so one dataset can hold both.
    """
    from activehof.objects.procedural import CLASSES, VARIETIES

    sources = []
    for key, count in counts.items():
        class_name, _, variety = key.partition(":")
        variety = variety or "standard"
        if class_name not in CLASSES:
            raise ValueError(f"unknown object class {class_name!r}; known: {', '.join(CLASSES)}")
        if variety not in VARIETIES:
            raise ValueError(f"unknown variety {variety!r} in {key!r}; use CLASS or CLASS:VARIETY "
                             f"with a variety of {', '.join(VARIETIES)}")
        prefix = class_name if variety == "standard" else f"{class_name}-{variety}"
        is_test = split_indices(count, test_fraction, seed)
        for i in range(count):
            sources.append(ObjectSource(f"{prefix}-{i:04d}", class_name,
                                        "test" if is_test[i] else "train",
                                        seed=object_seed(seed, prefix, i), variety=variety))
    return sources


MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")


def mesh_folder_sources(root: str | Path, split: str = "test", test_fraction: float = 0.2,
                        seed: int = 0, units: str = "m") -> list[ObjectSource]:
    """Objects from a folder of meshes: one object per sub-folder (``mesh.obj`` + material +
    texture, like ``shared/data/real-dev``) or one object per mesh file.

    The class is read from a ``manifest.csv`` (columns id, category) when there is one, else from
    the name's prefix before the first '-'. ``split`` is "train", "test" or "auto" (seeded split by
    ``test_fraction``).
    """
    root = Path(root)
    if not root.is_dir():
        raise MeshError(f"mesh folder not found: {root}")
    found: list[tuple[str, Path]] = []
    for entry in sorted(root.iterdir()):
        if entry.is_dir():
            meshes = sorted(p for p in entry.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
            if meshes:
                preferred = [p for p in meshes if p.stem == "mesh"] or meshes
                found.append((entry.name, preferred[0]))
        elif entry.suffix.lower() in MESH_SUFFIXES:
            found.append((entry.stem, entry))
    if not found:
        raise MeshError(f"no mesh files ({', '.join(MESH_SUFFIXES)}) in {root}")
    categories = _read_categories(root / "manifest.csv")
    if split == "auto":
        is_test = split_indices(len(found), test_fraction, seed)
        splits = ["test" if t else "train" for t in is_test]
    elif split in ("train", "test"):
        splits = [split] * len(found)
    else:
        raise ValueError(f"split must be train, test or auto, got {split!r}")
    sources = []
    for (name, path), object_split in zip(found, splits, strict=True):
        sources.append(ObjectSource(name, categories.get(name, name.split("-")[0]), object_split,
                                    path=str(path), units=units))
    return sources


def _read_categories(path: Path) -> dict[str, str]:
    if not path.exists():
        return {}
    with path.open() as fh:
        return {row["id"]: row["category"] for row in csv.DictReader(fh)
                if "id" in row and "category" in row}


def round_robin(items: list[_T], key: Callable[[_T], Hashable]) -> list[_T]:
    """Items reordered to take one of each group in turn (groups by ``key(item)``, in order of
    first appearance; order kept inside a group), so that the first N span the classes."""
    groups: dict[Hashable, list[_T]] = {}
    for item in items:
        groups.setdefault(key(item), []).append(item)
    out: list[_T] = []
    depth = 0
    while len(out) < len(items):
        out += [members[depth] for members in groups.values() if depth < len(members)]
        depth += 1
    return out


PYBULLET_RANDOM_OBJECTS = 1000
"""Objects in pybullet_data's ``random_urdfs`` folder."""


def pybullet_sources(count: int, split: str = "train") -> list[ObjectSource]:
    """The first ``count`` of the 1000 ``random_urdfs`` objects that the ``pybullet`` wheel
    ships in ``pybullet_data`` (zlib licence, like pybullet itself), each at its URDF's scale
    (about 0.05-0.15 m), class ``pybullet-random``.

    Only ``random_urdfs`` is used: pybullet_data's mug and duck are objects of the real-dev
    test set and must never be trained on.
    """
    try:
        import pybullet_data
    except ImportError:
        raise ValueError("--pybullet needs the pybullet package (pip install pybullet)") from None
    if not 1 <= count <= PYBULLET_RANDOM_OBJECTS:
        raise ValueError(f"pybullet_data has {PYBULLET_RANDOM_OBJECTS} random objects; ask for "
                         f"1 to {PYBULLET_RANDOM_OBJECTS}, got {count}")
    root = Path(pybullet_data.getDataPath()) / "random_urdfs"
    sources = []
    for i in range(count):
        urdf = (root / f"{i:03d}" / f"{i:03d}.urdf").read_text()
        scale = re.search(r'<mesh filename="[^"]+" scale="([0-9.eE+-]+)', urdf)
        sources.append(ObjectSource(f"pybullet-random-{i:03d}", "pybullet-random", split,
                                    path=str(root / f"{i:03d}" / f"{i:03d}.obj"),
                                    scale=float(scale.group(1)) if scale else 1.0))
    return sources
