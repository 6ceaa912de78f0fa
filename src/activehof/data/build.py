"""Build an on-disk dataset (format in :mod:`activehof.data.store`), resumable and atomic.

Each object is rendered by one worker process and written as files renamed into place, its
``meta.json`` last; a rebuild skips every object whose meta.json matches the build config, so an
interrupted build continues where it stopped and gives the same files as an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
from tqdm import tqdm

from activehof.data.render import RenderConfig, render_object
from activehof.data.sources import ObjectSource
from activehof.data.store import (
    FORMAT_NAME,
    FORMAT_VERSION,
    POINT_ARRAYS,
    VIEW_ARRAYS,
    DatasetError,
    load_arrays,
)
from activehof.geometry.camera import Intrinsics
from activehof.io import (
    CorruptFileError,
    atomic_savez,
    atomic_write_bytes,
    atomic_write_json,
    folder_lock,
    read_json,
)
from activehof.objects.mesh import MeshError, sample_surface
from activehof.workers import worker_pool


@dataclass(frozen=True)
class BuildConfig:
    """Everything that decides a dataset's content (its hash guards resumed builds)."""

    render: RenderConfig = RenderConfig()
    """How each object's views are rendered."""
    points: int = 10000
    """Ground-truth surface points per object."""

    def to_dict(self) -> dict:
        return {"render": self.render.to_dict(), "points": self.points,
                "intrinsics": Intrinsics.square(self.render.size).to_dict()}

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def _object_seed(config: BuildConfig, object_id: str) -> int:
    return int.from_bytes(hashlib.sha256(f"{config.render.seed}:{object_id}".encode()).digest()[:4],
                          "little")


def build_object(source: ObjectSource, out: Path, config: BuildConfig) -> dict:
    """Render and write one object; returns its manifest entry. Skips it if already finished."""
    obj_dir = out / "objects" / source.object_id
    meta, problem = finished_object(obj_dir, config)
    if meta is not None:
        if meta["split"] != source.split:
            raise ValueError(
                f"{source.object_id} was built into split {meta['split']!r} but this build puts "
                f"it in {source.split!r}: --count, --test-fraction, --seed or --meshes-split "
                "changed. "
                "Repeat the original options, or build into another --out")
        return _entry(meta)
    if problem:
        tqdm.write(f"rebuilding {source.object_id}: {problem}", file=sys.stderr)
    t0 = time.perf_counter()
    mesh = source.make_mesh()
    seed = _object_seed(config, source.object_id)
    render_cfg = RenderConfig(**{**config.render.to_dict(), "seed": seed})
    views, space = render_object(mesh, render_cfg)
    points, normals = sample_surface(mesh, config.points, seed=seed)
    atomic_savez(obj_dir / "views.npz", rgb=views.rgb, mask=views.mask,
                 depth=views.depth.astype(np.float16),
                 camera_to_world=views.camera_to_world.astype(np.float32))
    atomic_savez(obj_dir / "points.npz", points=points.astype(np.float32),
                 normals=normals.astype(np.float32))
    # trimesh types export() as dict | bytes | str; a GLB is bytes
    atomic_write_bytes(obj_dir / "mesh.glb", cast(bytes, mesh.export(file_type="glb")))
    meta = {
        "files": {name: _file_record(obj_dir / name) for name in OBJECT_FILES},
        "id": source.object_id, "class": source.class_name, "split": source.split,
        "source": source.description, "seed": seed, "config_digest": config.digest(),
        "views": len(views), "intrinsics": Intrinsics.square(config.render.size).to_dict(),
        "viewspace": {"center": list(space.center), "radius": space.radius,
                      "min_elevation_deg": space.min_elevation_deg,
                      "max_elevation_deg": space.max_elevation_deg},
        "extents": [float(x) for x in mesh.extents],
        "mask_fraction": [float(m.mean()) for m in views.mask],
        "labels": _plain(mesh.metadata),
        "seconds": round(time.perf_counter() - t0, 3),
    }
    atomic_write_json(obj_dir / "meta.json", meta)
    return _entry(meta)


OBJECT_FILES = ("views.npz", "points.npz", "mesh.glb")


def _file_record(path: Path) -> dict:
    return {"bytes": path.stat().st_size, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def finished_object(obj_dir: Path, config: BuildConfig) -> tuple[dict | None, str]:
    """(meta, "") for an object finished with this config and intact; else (None, the reason
    it has to be built: "" when it was never started).

    Files are checked against the sizes and checksums in meta.json; objects of datasets built
    before meta.json recorded them are checked by reading their arrays back.
    """
    meta_path = obj_dir / "meta.json"
    if not meta_path.exists():
        return None, ""
    try:
        meta = read_json(meta_path, "object metadata")
    except CorruptFileError:
        return None, "meta.json is damaged"
    if meta.get("config_digest") != config.digest():
        return None, "built with another configuration"
    for name in OBJECT_FILES:
        path = obj_dir / name
        if not path.is_file():
            return None, f"{name} is missing"
        record = meta.get("files", {}).get(name)
        if record is not None and _file_record(path) != record:
            return None, f"{name} does not match its size and checksum in meta.json"
    if "files" not in meta:
        try:
            load_arrays(obj_dir / "views.npz", VIEW_ARRAYS)
            load_arrays(obj_dir / "points.npz", POINT_ARRAYS)
        except DatasetError as exc:
            return None, str(exc).split(";")[0]
    return meta, ""


def _plain(metadata: dict) -> dict:
    """The JSON-safe part of a mesh's metadata (class labels written by the generators)."""
    return {k: v for k, v in metadata.items() if isinstance(v, (str, int, float, bool))}


def _entry(meta: dict) -> dict:
    return {"id": meta["id"], "class": meta["class"], "split": meta["split"]}


def _build_one(args: tuple[ObjectSource, Path, BuildConfig]) -> dict:
    """build_object, with an unusable mesh reported instead of ending the whole build."""
    try:
        return build_object(*args)
    except MeshError as exc:
        return {"id": args[0].object_id, "skipped": str(exc)}


def write_manifest(out: Path, config: BuildConfig, entries: list[dict]) -> None:
    entries = sorted(entries, key=lambda e: e["id"])
    atomic_write_json(out / "manifest.json", {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "config": config.to_dict(),
        "config_digest": config.digest(), "objects": entries,
        "counts": {split: sum(e["split"] == split for e in entries) for split in ("train", "test")},
    })


def _check_splits_kept(out: Path, manifest: dict, sources: list[ObjectSource]) -> None:
    """Refuse, before any work, a rerun that would move built objects between the splits,
    naming the likely cause: a procedural object's split depends on its class's --count."""
    entries = manifest.get("objects")
    built = {e["id"]: e for e in entries if isinstance(e, dict) and "id" in e and "split" in e
             } if isinstance(entries, list) else {}
    moved = [s for s in sources if s.object_id in built and built[s.object_id]["split"] != s.split]
    if not moved:
        return
    prefixes = {s.object_id.rsplit("-", 1)[0] for s in moved if s.seed is not None}
    for prefix in sorted(prefixes):
        before = sum(i.rsplit("-", 1)[0] == prefix for i in built)
        now = sum(s.object_id.rsplit("-", 1)[0] == prefix for s in sources)
        if before != now:
            raise ValueError(
                f"{out} holds {before} {prefix!r} objects but this build asks for {now}: the "
                "train/test split is drawn from the count, so it would move objects between "
                f"the splits. Repeat the original --count ({before}), or build into another "
                "--out")
    raise ValueError(f"{moved[0].object_id} was built into split "
                     f"{built[moved[0].object_id]['split']!r} but this build puts it in "
                     f"{moved[0].split!r}: --test-fraction, --seed or --meshes-split changed. "
                     "Repeat the original options, or build into another --out")


def build_dataset(out: str | Path, sources: list[ObjectSource], config: BuildConfig,
                  workers: int = 1, progress: bool = True) -> dict:
    """Build (or resume) a dataset in ``out``; returns a summary with counts and seconds."""
    out = Path(out)
    if len({s.object_id for s in sources}) != len(sources):
        raise ValueError("object ids must be unique within a dataset")
    with folder_lock(out, "activehof data build"):
        return _build_locked(out, sources, config, workers, progress)


def _build_locked(out: Path, sources: list[ObjectSource], config: BuildConfig, workers: int,
                  progress: bool) -> dict:
    manifest = out / "manifest.json"
    if manifest.exists():
        old = read_json(manifest, "dataset manifest")
        if old.get("config_digest") not in (None, config.digest()):
            raise ValueError(f"{out} holds a dataset built with another configuration; choose "
                             "another --out folder or delete it to rebuild")
        _check_splits_kept(out, old, sources)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    entries: list[dict] = []
    skipped: list[dict] = []
    jobs = [(s, out, config) for s in sources]
    bar = tqdm(total=len(jobs), desc="objects", unit="obj", disable=not progress)

    def collect(entry: dict) -> None:
        if "skipped" in entry:
            skipped.append(entry)
            tqdm.write(f"skipped {entry['id']}: {entry['skipped']}", file=sys.stderr)
        else:
            entries.append(entry)
        bar.update()

    try:
        if workers <= 1:
            for job in jobs:
                collect(_build_one(job))
        else:
            with worker_pool(workers) as pool:
                for entry in pool.map(_build_one, jobs, chunksize=1):
                    collect(entry)
                    if len(entries) % 25 == 0:  # a partial manifest lets readers start early
                        write_manifest(out, config, entries)
    finally:
        bar.close()
        if entries:
            write_manifest(out, config, entries)
    if not entries:
        raise MeshError(f"no object could be built: {skipped[0]['skipped']}" if skipped
                        else "no objects to build")
    return {"objects": len(entries), "seconds": time.perf_counter() - t0,
            "train": sum(e["split"] == "train" for e in entries),
            "test": sum(e["split"] == "test" for e in entries), "out": str(out),
            "skipped": skipped}
