"""Export a trained run as a shipped model: fp16 weights, a JSON sidecar and a model card.

``weights/<name>.safetensors`` (fp16), ``weights/<name>.json`` (config, sha256, training facts)
and ``model-card-<name>.md`` (in the repository's docs/ folder by default).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from pathlib import Path

import torch

from activehof.io import atomic_write_bytes, atomic_write_json, read_json
from activehof.model.checkpoint import load_weights, save_weights, sha256_file
from activehof.model.config import SCHEMA_VERSION, read_run_config

MAX_SHIPPED_MB = 60.0


def default_card_dir() -> Path:
    """docs/ of the source checkout this package runs from (editable install), else the cwd."""
    docs = Path(__file__).resolve().parents[3] / "docs"
    return docs if docs.is_dir() else Path.cwd()


def check_model_name(name: str) -> str:
    """``name`` if it can name a shipped model (letters, digits, - and _: no path), else
    ValueError; ``train --export`` checks it before training."""
    if not name.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"model name {name!r} must be letters, digits, - and _ only")
    return name


def export_model(run: str | Path, name: str, weights_dir: str | Path | None = None,
                 card_dir: str | Path | None = None) -> dict:
    """Export RUN/model.safetensors as model ``name``; returns the sidecar's content."""
    from activehof.model.predictor import WEIGHTS_DIR

    check_model_name(name)
    run = Path(run)
    model = load_weights(run / "model.safetensors")
    weights_dir = Path(weights_dir) if weights_dir is not None else WEIGHTS_DIR
    target = weights_dir / f"{name}.safetensors"
    save_weights(target, model, dtype=torch.float16)
    size_mb = target.stat().st_size / 2**20
    if size_mb > MAX_SHIPPED_MB:
        target.unlink()
        raise ValueError(f"{name} would be {size_mb:.1f} MB in fp16, over the {MAX_SHIPPED_MB} MB "
                         "budget for shipped weights; use a smaller encoder or g2")
    config = read_run_config(run)
    state = read_json(run / "state.json", "training state")
    log = [json.loads(r) for r in (run / "log.jsonl").read_text().splitlines() if r]
    rates = sorted(r["samples_per_s"] for r in log if "samples_per_s" in r)
    batch = config["train"]["batch_size"]
    data = Path(config["data"])
    with contextlib.suppress(ValueError):  # a path inside the working folder, not the machine's
        data = data.relative_to(Path.cwd())
    info = {
        "schema_version": SCHEMA_VERSION, "name": name,
        "model_config": dataclasses.asdict(model.config), "train_config": config["train"],
        "sha256": sha256_file(target), "size_mb": round(size_mb, 2),
        "data": str(data), "train_objects": len(config["train_ids"]),
        "val_objects": len(config["val_ids"]), "steps": state["step"],
        "val_chamfer_l2": state.get("val_chamfer_l2"),
        "median_samples_per_s": rates[len(rates) // 2] if rates else None,
        "samples_seen": state["step"] * batch,
        "step_hours": round(sum(batch / r for r in rates) / 3600, 3),
        "precision": next((r["precision"] for r in log if "precision" in r), "fp32"),
        "init": config.get("init"),
    }
    atomic_write_json(weights_dir / f"{name}.json", info)
    card = Path(card_dir) if card_dir is not None else default_card_dir()
    atomic_write_bytes(card / f"model-card-{name}.md", model_card(info).encode())
    return info


def _init_line(info: dict) -> str:
    """The card's line on the warm start (empty for a model trained from scratch)."""
    init = info.get("init")
    if not init:
        return ""
    return (f"\n- Warm start: fine-tuned from `{init['model']}` (weights sha256 "
            f"`{init['sha256'][:16]}...`); the figures above are this fine-tuning run's.")


def model_card(info: dict) -> str:
    """A Markdown model card from a sidecar's content."""
    m, t = info["model_config"], info["train_config"]
    val = info["val_chamfer_l2"]
    warm = _init_line(info)
    return f"""# Model card: `{info['name']}`

Multi-HOF (activehof.model): {m['encoder']} image encoder at {m['image_size']} px, mode
`{m['mode']}`, g2 hidden {list(m['g2_hidden'])}, f_theta hidden {list(m['f_hidden'])}; fp16
weights, {info['size_mb']} MB, sha256 `{info['sha256'][:16]}...`.

- Training data: `{info['data']}` ({info['train_objects']} train objects, {info['val_objects']}
  held out for validation).
- Training: {info['steps']} steps, batch {t['batch_size']} ({info['samples_seen']} samples),
  k in 1..{t['max_views']}, {t['n_points']} points, Adam lr {t['lr']} ({t['lr_schedule']},
  {t.get('warmup_steps', 0)} warm-up steps), {info['precision']}, seed {t['seed']}; median
  {info['median_samples_per_s']:.1f} samples/s, {info['step_hours']:.2f} h of steps.{warm}
- Validation Chamfer (squared, m^2): {val if val is None else f'{val:.3e}'}.
- Input: masked RGB (black background), cropped to {m['fov_x_deg']:.1f} x {m['fov_y_deg']:.1f}
  degrees around the principal point. Output: points in the world frame (z up, metres).
- Limits: trained on the classes of its dataset only; `canonical` models assume objects in the
  dataset's canonical orientation, `pose-aware` ones need accurate camera poses.

Evaluate with `activehof eval recon --model {info['name']} --data DIR --views 1..11`.
"""
