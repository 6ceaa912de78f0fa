"""Build an on-disk dataset (format in :mod:`activehof.data.store`), resumable and atomic.

Each object is rendered by one worker process and written as files renamed into place, its
``meta.json`` last; a rebuild skips every object whose meta.json matches the build config, so an
interrupted build continues where it stopped and gives the same files as an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from activehof.data.render import RenderConfig, render_object
from activehof.data.sources import ObjectSource
from activehof.data.store import FORMAT_NAME, FORMAT_VERSION
from activehof.geometry.camera import Intrinsics
from activehof.io import atomic_savez, atomic_write_bytes, atomic_write_json
from activehof.objects.mesh import sample_surface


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
    meta_path = obj_dir / "meta.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("config_digest") == config.digest():
            return _entry(meta)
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
    atomic_write_bytes(obj_dir / "mesh.glb", mesh.export(file_type="glb"))
    meta = {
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
    atomic_write_json(meta_path, meta)
    return _entry(meta)


def _plain(metadata: dict) -> dict:
    """The JSON-safe part of a mesh's metadata (class labels written by the generators)."""
    return {k: v for k, v in metadata.items() if isinstance(v, (str, int, float, bool))}


def _entry(meta: dict) -> dict:
    return {"id": meta["id"], "class": meta["class"], "split": meta["split"]}


def _build_one(args: tuple[ObjectSource, Path, BuildConfig]) -> dict:
    return build_object(*args)


def write_manifest(out: Path, config: BuildConfig, entries: list[dict]) -> None:
    entries = sorted(entries, key=lambda e: e["id"])
    atomic_write_json(out / "manifest.json", {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "config": config.to_dict(),
        "config_digest": config.digest(), "objects": entries,
        "counts": {split: sum(e["split"] == split for e in entries) for split in ("train", "test")},
    })


def build_dataset(out: str | Path, sources: list[ObjectSource], config: BuildConfig,
                  workers: int = 1, progress: bool = True) -> dict:
    """Build (or resume) a dataset in ``out``; returns a summary with counts and seconds."""
    out = Path(out)
    if len({s.object_id for s in sources}) != len(sources):
        raise ValueError("object ids must be unique within a dataset")
    manifest = out / "manifest.json"
    if manifest.exists():
        old = json.loads(manifest.read_text())
        if old.get("config_digest") not in (None, config.digest()):
            raise ValueError(f"{out} holds a dataset built with another configuration; choose "
                             "another --out folder or delete it to rebuild")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    entries: list[dict] = []
    jobs = [(s, out, config) for s in sources]
    bar = tqdm(total=len(jobs), desc="objects", unit="obj", disable=not progress)
    try:
        if workers <= 1:
            for job in jobs:
                entries.append(_build_one(job))
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                for entry in pool.map(_build_one, jobs, chunksize=1):
                    entries.append(entry)
                    bar.update()
                    if len(entries) % 25 == 0:  # a partial manifest lets readers start early
                        write_manifest(out, config, entries)
    finally:
        bar.close()
        if entries:
            write_manifest(out, config, entries)
    return {"objects": len(entries), "seconds": time.perf_counter() - t0,
            "train": sum(e["split"] == "train" for e in entries),
            "test": sum(e["split"] == "test" for e in entries), "out": str(out)}
