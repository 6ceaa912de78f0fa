"""The on-disk dataset format, and its reader.

Layout (format "activehof-dataset", version 1)::

    DIR/manifest.json              build config + one entry per finished object
    DIR/objects/<id>/views.npz     rgb (V,S,S,3) uint8, mask (V,S,S) bool,
                                   depth (V,S,S) float16 metres (0 = no hit),
                                   camera_to_world (V,4,4) float32
    DIR/objects/<id>/points.npz    points (M,3) float32, normals (M,3) float32 (surface samples)
    DIR/objects/<id>/mesh.glb      the normalised mesh (metres, z up, on z = 0), textures kept
    DIR/objects/<id>/meta.json     id, class, split, source, seed, intrinsics, view space;
                                   written last: an object is finished iff meta.json exists

All files are written atomically (temporary file + rename), so an interrupted build leaves only
finished objects behind and resumes where it stopped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from activehof.geometry.camera import Intrinsics
from activehof.io import read_json
from activehof.schema import Node, load_npz, plain_name

FORMAT_NAME = "activehof-dataset"
FORMAT_VERSION = 1


VIEW_ARRAYS = ("rgb", "mask", "depth", "camera_to_world")
POINT_ARRAYS = ("points", "normals")


class DatasetError(ValueError):
    """A dataset folder that is missing, incomplete or of another format."""


REBUILD = ("rerun the `activehof data build` command that made the dataset: it checks every "
           "object and rebuilds the damaged ones")


def load_arrays(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Every named array of an .npz file, read in full; a missing, truncated or damaged file
    raises :class:`DatasetError` naming it and how to repair it."""
    return load_npz(path, names, DatasetError, REBUILD)


@dataclass
class ObjectViews:
    """Every rendered view of one object (V views of S x S pixels)."""

    rgb: np.ndarray
    """(V, S, S, 3) uint8."""
    mask: np.ndarray
    """(V, S, S) bool."""
    depth: np.ndarray
    """(V, S, S) float32 metres, 0 = no hit."""
    camera_to_world: np.ndarray
    """(V, 4, 4) float64."""

    def __len__(self) -> int:
        return len(self.rgb)


def _entry(node: Node) -> dict:
    """A manifest entry, checked: an id that names one folder under objects/ (never a path
    out of the dataset), a class and a split."""
    node.mapping()
    plain_name(node.field("id"))
    node.field("class").text()
    node.field("split").text()
    return node.value


class Dataset:
    """Read access to a dataset built by ``activehof data build``."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        manifest_path = self.root / "manifest.json"
        if not manifest_path.exists():
            raise DatasetError(f"{self.root} is not an activehof dataset (no manifest.json); "
                               "build one with `activehof data build`")
        doc = Node(read_json(manifest_path, "dataset manifest"), manifest_path, "",
                   DatasetError, "the manifest is damaged: restore it, or " + REBUILD)
        manifest = doc.mapping()
        if manifest.get("format") != FORMAT_NAME or manifest.get("version") != FORMAT_VERSION:
            raise DatasetError(f"{manifest_path} is format {manifest.get('format')!r} version "
                               f"{manifest.get('version')!r}; expected {FORMAT_NAME!r} "
                               f"version {FORMAT_VERSION}")
        self.manifest = manifest
        self.config: dict = doc.field("config", {}).mapping()
        self.entries: list[dict] = [_entry(e) for e in doc.field("objects").items(min_len=0)]
        self._by_id = {e["id"]: e for e in self.entries}

    @property
    def intrinsics(self) -> Intrinsics:
        try:
            return Intrinsics.from_dict(self.config["intrinsics"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{self.root / 'manifest.json'}: config.intrinsics is missing or "
                               f"damaged ({type(exc).__name__}: {exc}); restore it, or "
                               f"{REBUILD}") from None

    def object_ids(self, split: str | None = None,
                   classes: list[str] | tuple[str, ...] | None = None) -> list[str]:
        """Ids of finished objects, optionally of one split ("train"/"test") and some classes."""
        return [e["id"] for e in self.entries
                if (split is None or e["split"] == split)
                and (classes is None or e["class"] in classes)]

    def object_class(self, object_id: str) -> str:
        """Class name of an object, from the manifest (no file read)."""
        if object_id not in self._by_id:
            raise DatasetError(f"object {object_id!r} is not in {self.root}")
        return self._by_id[object_id]["class"]

    def meta(self, object_id: str) -> dict:
        if object_id not in self._by_id:
            raise DatasetError(f"object {object_id!r} is not in {self.root}")
        return read_json(self.object_dir(object_id) / "meta.json", "object metadata")

    def object_dir(self, object_id: str) -> Path:
        return self.root / "objects" / object_id

    def views(self, object_id: str) -> ObjectViews:
        z = load_arrays(self.object_dir(object_id) / "views.npz", VIEW_ARRAYS)
        return ObjectViews(rgb=z["rgb"], mask=z["mask"].astype(bool),
                           depth=z["depth"].astype(np.float32),
                           camera_to_world=z["camera_to_world"].astype(np.float64))

    def points(self, object_id: str) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth surface points and normals, (M, 3) each, world frame."""
        z = load_arrays(self.object_dir(object_id) / "points.npz", POINT_ARRAYS)
        return z["points"].astype(np.float64), z["normals"].astype(np.float64)

    def mesh_path(self, object_id: str) -> Path:
        return self.object_dir(object_id) / "mesh.glb"

    def __len__(self) -> int:
        return len(self.entries)
