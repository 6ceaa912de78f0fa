"""Saving and loading Multi-HOF weights and training state: safetensors + JSON, never pickle.

* A **weights file** (``*.safetensors``) holds the model's tensors and, in its metadata, the
  format name, schema version and the model config as JSON; loading rebuilds the network from
  that config and checks every tensor name and shape.
* A **shipped model** adds a sidecar ``<name>.json`` (config, sha256 of the weights, model card
  fields); loading checks that the two agree.
* A **training checkpoint** is ``RUN/checkpoint.safetensors`` (model + optimizer tensors) and
  ``RUN/state.json`` (step, configs, optimizer hyper-parameters, sha256 of the tensor file).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from activehof.io import atomic_write_bytes, atomic_write_json, read_json
from activehof.memory import require_memory
from activehof.model.config import SCHEMA_VERSION, ModelConfig, model_config_from_dict
from activehof.model.network import MultiHOF

FORMAT = "activehof-multihof"


class ModelLoadError(ValueError):
    """A weights file that is missing, corrupt, of another format or does not fit its config."""


def config_json(config: ModelConfig) -> str:
    return json.dumps(dataclasses.asdict(config), sort_keys=True)


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_weights(path: str | Path, model: MultiHOF, dtype: torch.dtype | None = None) -> None:
    """Write the model's tensors + config to a safetensors file (atomically).

    dtype: cast floating-point tensors (e.g. ``torch.float16`` for shipping); None keeps them.
    """
    tensors = {}
    for name, t in model.state_dict().items():
        t = t.detach().cpu()
        if dtype is not None and t.is_floating_point():
            t = t.to(dtype)
        tensors[name] = t.contiguous()
    meta = {"format": FORMAT, "schema_version": str(SCHEMA_VERSION),
            "model_config": config_json(model.config)}
    atomic_write_bytes(path, st_save(tensors, metadata=meta))


def read_weights(path: str | Path) -> tuple[dict[str, torch.Tensor], ModelConfig]:
    """Tensors and model config of a weights file; :class:`ModelLoadError` if unusable."""
    path = Path(path)
    if not path.is_file():
        raise ModelLoadError(f"no weights file at {path}")
    try:
        with safe_open(str(path), framework="pt") as fh:
            meta = fh.metadata() or {}
        tensors = st_load(path.read_bytes())
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelLoadError(f"{path} is not a readable safetensors file ({exc}); it is corrupt "
                             "or truncated: re-export or re-download it") from exc
    if meta.get("format") != FORMAT:
        raise ModelLoadError(f"{path} is not an activehof Multi-HOF weights file (format "
                             f"{meta.get('format')!r}, expected {FORMAT!r})")
    if meta.get("schema_version") != str(SCHEMA_VERSION):
        raise ModelLoadError(f"{path} has schema version {meta.get('schema_version')}, this "
                             f"activehof reads version {SCHEMA_VERSION}")
    try:
        config = model_config_from_dict(json.loads(meta["model_config"]))
    except (KeyError, ValueError, TypeError) as exc:
        raise ModelLoadError(f"{path} carries an unusable model config: {exc}") from exc
    return tensors, config


def build_checked(config: ModelConfig, tensors: dict[str, torch.Tensor],
                  source: str = "weights") -> MultiHOF:
    """A network of ``config`` filled with ``tensors``, built only after the tensors' names and
    shapes match the config's and its parameters fit in the available memory.

    The shapes come from a skeleton on torch's ``meta`` device (no memory), so a file whose
    metadata asks for a giant network is refused with the figure before any allocation.
    """
    with torch.device("meta"):
        skeleton = MultiHOF(config)
    _check_tensors(skeleton, tensors, source)
    need = sum(t.numel() * t.element_size() for t in skeleton.state_dict().values())
    require_memory(2 * need, f"{source} (its model config)",  # the network + the file's tensors
                   "the weights file's metadata asks for a network this machine cannot hold")
    return fill_model(MultiHOF(config), tensors, source)


def _check_tensors(model: MultiHOF, tensors: dict[str, torch.Tensor], source: str) -> None:
    """ModelLoadError unless ``tensors`` are finite and have ``model``'s names and shapes."""
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    wrong = sorted(n for n in set(expected) & set(tensors)
                   if tuple(expected[n].shape) != tuple(tensors[n].shape))
    broken = sorted(n for n, t in tensors.items()
                    if t.is_floating_point() and not bool(torch.isfinite(t).all()))
    if broken:
        raise ModelLoadError(f"{source} hold non-finite values (NaN or inf) in {len(broken)} "
                             f"tensor(s), e.g. {broken[:3]}: the file is damaged or its training "
                             "diverged; re-export it from a good checkpoint or retrain")
    if missing or unexpected or wrong:
        cfg = model.config
        raise ModelLoadError(
            f"{source} do not fit their model config ({cfg.encoder}, {cfg.mode}): "
            f"{len(missing)} missing (e.g. {missing[:3]}), {len(unexpected)} unexpected "
            f"(e.g. {unexpected[:3]}), {len(wrong)} of another shape (e.g. {wrong[:3]})")


def fill_model(model: MultiHOF, tensors: dict[str, torch.Tensor], source: str = "weights"
               ) -> MultiHOF:
    """Load ``tensors`` into ``model`` in place after checking every name and shape."""
    _check_tensors(model, tensors, source)
    expected = model.state_dict()
    model.load_state_dict({n: t.to(expected[n].dtype) for n, t in tensors.items()})
    return model


def load_weights(path: str | Path, expected: ModelConfig | None = None) -> MultiHOF:
    """A network from a weights file; with ``expected``, the stored config must equal it."""
    tensors, config = read_weights(path)
    if expected is not None and config != expected:
        raise ModelLoadError(f"{path} was saved with model config {config_json(config)}, "
                             f"which differs from the expected {config_json(expected)}")
    return build_checked(config, tensors, source=str(path))


def save_training_state(run: str | Path, model: MultiHOF, optimizer: torch.optim.Optimizer,
                        state: dict) -> None:
    """Write RUN/checkpoint.safetensors (model + optimizer tensors), then RUN/state.json."""
    run = Path(run)
    tensors = {f"model/{n}": t.detach().cpu().contiguous()
               for n, t in model.state_dict().items()}
    opt = optimizer.state_dict()
    for idx, pstate in opt["state"].items():
        for key, value in pstate.items():
            tensors[f"optim/{idx}/{key}"] = torch.as_tensor(value).detach().cpu().contiguous()
    meta = {"format": FORMAT + "-checkpoint", "model_config": config_json(model.config)}
    atomic_write_bytes(run / "checkpoint.safetensors", st_save(tensors, metadata=meta))
    groups = [{k: v for k, v in g.items()} for g in opt["param_groups"]]
    atomic_write_json(run / "state.json", {
        **state, "schema_version": SCHEMA_VERSION, "optimizer_param_groups": groups,
        "checkpoint_sha256": sha256_file(run / "checkpoint.safetensors")})


def load_training_state(run: str | Path, model: MultiHOF,
                        optimizer: torch.optim.Optimizer) -> dict:
    """Restore model + optimizer from a run folder in place; returns state.json's content."""
    run = Path(run)
    state_path, ckpt = run / "state.json", run / "checkpoint.safetensors"
    if not state_path.is_file() or not ckpt.is_file():
        raise ModelLoadError(f"{run} holds no training checkpoint (state.json + "
                             "checkpoint.safetensors); start without --resume")
    state = read_json(state_path, "training state")
    if sha256_file(ckpt) != state.get("checkpoint_sha256"):
        raise ModelLoadError(f"{ckpt} does not match {state_path} (interrupted write or edited "
                             "file); cannot resume")
    try:
        tensors = st_load(ckpt.read_bytes())
    except (SafetensorError, ValueError) as exc:
        raise ModelLoadError(f"{ckpt} is corrupt ({exc})") from exc
    model_tensors = {n[len("model/"):]: t for n, t in tensors.items() if n.startswith("model/")}
    fill_model(model, model_tensors, source=str(ckpt))
    opt_state: dict[int, dict] = {}
    for name, t in tensors.items():
        if name.startswith("optim/"):
            _, idx, key = name.split("/", 2)
            opt_state.setdefault(int(idx), {})[key] = t
    optimizer.load_state_dict({"state": opt_state,
                               "param_groups": state["optimizer_param_groups"]})
    return state
