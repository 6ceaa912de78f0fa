"""Weights as a few small safetensors shards with checksums (bringing weights back from a GPU).

A machine lent for training may only hand back files of a limited size and count, so the export
of ``benchmarks/gpu_train.sh`` splits the fp16 weights into shards of at most ``max_bytes``
each (whole tensors, in the state dict's order) and writes ``manifest.json`` beside them: the
model config, and per shard its name, size, sha256 and tensor names. Every shard is a complete
activehof weights file's worth of metadata (format, schema version, config), so a shard can be
inspected alone. :func:`load_sharded` checks every checksum, name and shape before it builds
the network; :func:`join_shards` writes the one-file ``model.safetensors`` that ``export`` and
``load_model`` read.

    DIR/manifest.json, DIR/model-00001-of-00002.safetensors, DIR/model-00002-of-00002.safetensors
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from activehof.model.checkpoint import (
    FORMAT,
    ModelLoadError,
    build_checked,
    config_json,
    save_weights,
)
from activehof.model.config import SCHEMA_VERSION, model_config_from_dict
from activehof.model.network import MultiHOF

MANIFEST = "manifest.json"
MAX_SHARD_BYTES = 16 * 2**20
"""16 MiB: what the device machine hands back per file."""
MAX_SHARDS = 8


def _plan(tensors: dict[str, torch.Tensor], max_bytes: int) -> list[list[str]]:
    """Tensor names per shard: whole tensors in order, a new shard when the next one would not
    fit (safetensors' header is small; 64 KiB of the budget are kept for it)."""
    budget = max_bytes - 2**16
    shards: list[list[str]] = [[]]
    used = 0
    for name, t in tensors.items():
        size = t.numel() * t.element_size()
        if size > budget:
            raise ValueError(f"tensor {name} is {size / 2**20:.1f} MiB, over the shard size of "
                             f"{max_bytes / 2**20:.1f} MiB: raise max_bytes")
        if used + size > budget and shards[-1]:
            shards.append([])
            used = 0
        shards[-1].append(name)
        used += size
    return shards


def save_shards(model: MultiHOF, folder: str | Path, dtype: torch.dtype | None = torch.float16,
                max_bytes: int = MAX_SHARD_BYTES, max_files: int = MAX_SHARDS) -> dict:
    """Write ``model``'s tensors (cast to ``dtype``; None keeps them) as shards + manifest into
    ``folder`` (created; it must not hold a manifest already). Returns the manifest. Written in
    a temporary folder beside it and renamed into place: nothing half-written is left."""
    folder = Path(folder)
    if (folder / MANIFEST).exists():
        raise FileExistsError(f"{folder} already holds sharded weights; choose another folder")
    tensors = {n: (t.detach().cpu().to(dtype) if dtype is not None and t.is_floating_point()
                   else t.detach().cpu()).contiguous() for n, t in model.state_dict().items()}
    names = _plan(tensors, max_bytes)
    if len(names) + 1 > max_files:  # the manifest is a file too
        raise ValueError(f"the weights need {len(names)} shards of {max_bytes / 2**20:.0f} MiB "
                         f"plus a manifest, over the {max_files} files allowed")
    meta = {"format": FORMAT, "schema_version": str(SCHEMA_VERSION),
            "model_config": config_json(model.config)}
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}."))
    try:
        files = []
        for i, part in enumerate(names):
            file = f"model-{i + 1:05d}-of-{len(names):05d}.safetensors"
            data = st_save({n: tensors[n] for n in part}, metadata=meta)
            (tmp / file).write_bytes(data)
            files.append({"file": file, "bytes": len(data),
                          "sha256": hashlib.sha256(data).hexdigest(), "tensors": part})
        manifest = {**meta, "model_config": json.loads(meta["model_config"]),
                    "dtype": str(dtype).removeprefix("torch.") if dtype else "as trained",
                    "shards": files}
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2))
        folder.mkdir(exist_ok=True)
        for path in tmp.iterdir():
            path.replace(folder / path.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return manifest


def read_shards(folder: str | Path) -> tuple[dict[str, torch.Tensor], dict]:
    """(tensors, manifest) of a sharded export; :class:`ModelLoadError` names the shard that is
    missing, of another size or checksum, or unreadable."""
    folder = Path(folder)
    path = folder / MANIFEST
    try:
        manifest = json.loads(path.read_text())
        shards = manifest["shards"]
        if manifest.get("format") != FORMAT:
            raise ValueError(f"format {manifest.get('format')!r}, expected {FORMAT!r}")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ModelLoadError(f"{path} is not a readable shard manifest ({exc}); re-export the "
                             "weights with save_shards") from exc
    tensors: dict[str, torch.Tensor] = {}
    for shard in shards:
        file = folder / shard["file"]
        if not file.is_file():
            raise ModelLoadError(f"{file} is missing: fetch every shard {path} lists")
        data = file.read_bytes()
        if len(data) != shard["bytes"] or hashlib.sha256(data).hexdigest() != shard["sha256"]:
            raise ModelLoadError(f"{file} does not match its size or sha256 in {path}: it is "
                                 "truncated or corrupt; fetch it again")
        try:
            part = st_load(data)
        except SafetensorError as exc:
            raise ModelLoadError(f"{file} is not a readable safetensors file ({exc})") from exc
        if sorted(part) != sorted(shard["tensors"]):
            raise ModelLoadError(f"{file} holds other tensors than {path} lists")
        tensors.update(part)
    return tensors, manifest


def _load(folder: str | Path) -> tuple[MultiHOF, torch.dtype]:
    tensors, manifest = read_shards(folder)
    try:
        config = model_config_from_dict(manifest["model_config"])
    except (KeyError, ValueError, TypeError) as exc:
        raise ModelLoadError(f"{folder}/{MANIFEST} carries an unusable model config: {exc}"
                             ) from exc
    dtype = next((t.dtype for t in tensors.values() if t.is_floating_point()), torch.float32)
    return build_checked(config, tensors, f"the shards in {folder}"), dtype


def load_sharded(folder: str | Path) -> MultiHOF:
    """The network of a sharded export (every shard checked, names and shapes matched)."""
    return _load(folder)[0]


def join_shards(folder: str | Path, target: str | Path) -> Path:
    """Write the sharded export as one weights file ``target`` (what ``activehof export`` and
    ``load_model`` read), in the shards' dtype."""
    model, dtype = _load(folder)
    save_weights(target, model, dtype=dtype)
    return Path(target)


