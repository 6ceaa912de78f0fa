"""Training Multi-HOF with the Chamfer loss on k random views per object (``activehof train``).

A run folder RUN holds ``config.json`` (presets resolved), ``log.jsonl`` (one row per step, plus
validation rows), ``loss.png``, ``checkpoint.safetensors`` + ``state.json`` (resume) and
``model.safetensors`` (the latest weights, loadable by ``activehof eval --model RUN``).

Every random choice of step t (objects, k, views, points, augmentation) comes from a numpy
Generator seeded with (seed, t), and the epoch order from (seed, epoch); so a resumed run
repeats exactly what the uninterrupted run would have done.

Multi-GPU: launch with ``torchrun --nproc_per_node G -m activehof.cli train ...``; each process
takes every G-th sample of a step's batch (the global batch size stays ``batch_size``), gradients
are averaged by DistributedDataParallel and only rank 0 validates and writes files.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from activehof.data.store import Dataset
from activehof.io import atomic_write_json
from activehof.model.checkpoint import (
    load_training_state,
    save_training_state,
    save_weights,
)
from activehof.model.config import (
    ModelConfig,
    TrainConfig,
    get_preset,
    model_config_from_dict,
    train_config_from_dict,
)
from activehof.model.losses import chamfer_loss
from activehof.model.network import MultiHOF
from activehof.model.torch_dataset import KViewSampler, field_of_view_deg, load_objects


def resolve_device(name: str = "auto") -> torch.device:
    """``auto`` -> cuda when available, else cpu; ``cpu``/``cuda``/``cuda:N`` as given."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} requested but no CUDA GPU is available; use --device "
                         "cpu or auto")
    return torch.device(name)


def split_train_val(ids: list[str], val_fraction: float, seed: int) -> tuple[list, list]:
    """Hold out a deterministic ``val_fraction`` of the train objects (>= 1 when >= 5 objects)."""
    n_val = int(round(len(ids) * val_fraction))
    if len(ids) >= 5:
        n_val = max(1, n_val)
    n_val = min(n_val, len(ids) - 1)
    order = np.random.default_rng([seed, 7]).permutation(len(ids))
    val = sorted(ids[i] for i in order[:n_val])
    return [i for i in ids if i not in set(val)], val


def lr_at(step: int, total: int, cfg: TrainConfig) -> float:
    if cfg.lr_schedule == "constant":
        return cfg.lr
    if cfg.lr_schedule == "cosine":
        frac = min(1.0, step / max(1, total))
        return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * frac)))
    raise ValueError(f"unknown lr_schedule {cfg.lr_schedule!r}; use cosine or constant")


def step_indices(step: int, n: int, batch: int, seed: int) -> np.ndarray:
    """Objects of a step: consecutive slices of a per-epoch permutation (wrapping around)."""
    per_epoch = math.ceil(n / batch)
    epoch, i = divmod(step, per_epoch)
    perm = np.random.default_rng([seed, 1, epoch]).permutation(n)
    idx = perm[i * batch:(i + 1) * batch]
    if len(idx) < batch:  # fill the last batch of an epoch from the start of the permutation
        idx = np.concatenate([idx, perm[:batch - len(idx)]])
    return idx


@dataclass
class TrainResult:
    run: Path
    step: int
    val_chamfer_l2: float | None
    """Validation Chamfer (squared distances, m^2) at the last step; None without val objects."""
    samples_per_s: float
    """Median training throughput of this call (samples = view sets)."""


def _configs(args_preset: str, overrides: dict | None) -> tuple[ModelConfig, TrainConfig]:
    preset = get_preset(args_preset)
    m, t = dataclasses.asdict(preset.model), dataclasses.asdict(preset.train)
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key in m:
            m[key] = value
        elif key in t:
            t[key] = value
        else:
            raise ValueError(f"unknown config field {key!r}")
    return ModelConfig(**m), TrainConfig(**t)


def _validate(model: MultiHOF, sampler: KViewSampler | None, max_views: int,
              device: torch.device) -> float | None:
    """Mean validation Chamfer (m^2) with fixed views; k cycles through 1..max_views."""
    if sampler is None:
        return None
    model.eval()
    rng = np.random.default_rng(12345)
    losses = []
    with torch.no_grad():
        for i in range(len(sampler.objects)):
            b = sampler.batch([i], rng, k=1 + i % max_views).to(device)
            pred = model(b.images, b.camera_to_world, b.valid, b.x)
            losses.append(float(chamfer_loss(pred, b.target)))
    model.train()
    return float(np.mean(losses))


def plot_log(run: Path) -> None:
    """RUN/log.jsonl -> RUN/loss.png (training loss and validation Chamfer per step)."""
    from activehof.viz.figures import pyplot, save_figure

    plt = pyplot()
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines() if line]
    train = [(r["step"], r["loss"]) for r in rows if "loss" in r]
    val = [(r["step"], r["val_chamfer_l2"]) for r in rows if r.get("val_chamfer_l2") is not None]
    fig, ax = plt.subplots(figsize=(6, 4))
    if train:
        s, v = np.array(train).T
        ax.plot(s, v, alpha=0.3, label="train (per step)")
        w = max(1, len(v) // 50)
        ax.plot(s[w - 1:], np.convolve(v, np.ones(w) / w, "valid"), label=f"train (mean of {w})")
    if val:
        s, v = np.array(val).T
        ax.plot(s, v, "o-", label="validation")
    ax.set(xlabel="step", ylabel="Chamfer (squared, m$^2$)", yscale="log", title=run.name)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, run / "loss.png", dpi=100)


def _truncate_log(path: Path, start: int) -> None:
    """Drop log rows of steps >= start (written after the checkpoint we resume from)."""
    if path.exists():
        keep = [line for line in path.read_text().splitlines()
                if line and json.loads(line)["step"] < start]
        path.write_text("".join(line + "\n" for line in keep))


def train(data: str | Path, out: str | Path, preset: str = "default", steps: int | None = None,
          epochs: float | None = None, seed: int | None = None, device: str = "auto",
          resume: bool = False, overrides: dict | None = None,
          progress: bool = True) -> TrainResult:
    """Train (or resume) a Multi-HOF run on a dataset; see the module docstring for RUN's files.

    overrides: ModelConfig/TrainConfig fields replacing the preset's (None values ignored).
    steps/epochs: total length of the run (steps win); on resume they may extend it.
    """
    run = Path(out)
    ds = Dataset(data)
    dist = _init_distributed()
    rank, world = dist
    if resume:
        if not (run / "state.json").exists():
            raise ValueError(f"{run} has no state.json to resume from; start without --resume")
        saved = json.loads((run / "config.json").read_text())
        mcfg = model_config_from_dict(saved["model"])
        tcfg = train_config_from_dict(saved["train"])
    else:
        if (run / "state.json").exists():
            raise ValueError(f"{run} already holds a training run; pass --resume to continue it "
                             "or choose another --out")
        mcfg, tcfg = _configs(preset, {**(overrides or {}), "seed": seed})
        if mcfg.fov_x_deg <= 0:
            mcfg.fov_x_deg, mcfg.fov_y_deg = field_of_view_deg(ds.intrinsics)
    train_ids, val_ids = split_train_val(ds.object_ids("train"), tcfg.val_fraction, tcfg.seed)
    if not train_ids:
        raise ValueError(f"{ds.root} has no objects in split 'train'")
    per_epoch = math.ceil(len(train_ids) / tcfg.batch_size)
    if steps is not None:
        tcfg.steps = int(steps)
    elif epochs is not None:
        tcfg.steps = max(1, int(round(epochs * per_epoch)))
    dev = resolve_device(device)
    if world > 1 and dev.type == "cuda":
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))

    torch.manual_seed(tcfg.seed)
    model = MultiHOF(mcfg).to(dev)
    optimizer = torch.optim.Adam(model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    start = 0
    if resume:
        start = int(load_training_state(run, model, optimizer)["step"])
        model.to(dev)
    if rank == 0:
        run.mkdir(parents=True, exist_ok=True)
        atomic_write_json(run / "config.json", {
            "model": dataclasses.asdict(mcfg), "train": dataclasses.asdict(tcfg),
            "data": str(ds.root.resolve()), "train_ids": train_ids, "val_ids": val_ids})
        _truncate_log(run / "log.jsonl", start)
    objects = load_objects(ds, train_ids, mcfg, progress and rank == 0)
    sampler = KViewSampler(objects, tcfg, mcfg, augment=True)
    val_sampler = (KViewSampler(load_objects(ds, val_ids, mcfg, False), tcfg, mcfg, False)
                   if val_ids and rank == 0 else None)
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[dev.index] if dev.type == "cuda" else None)

    model.train()
    rates: list[float] = []
    val = None
    scale2 = mcfg.output_scale_m ** 2
    bar = tqdm(range(start, tcfg.steps), desc="train", disable=not progress or rank != 0,
               initial=start, total=tcfg.steps)
    for step in bar:
        t0 = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = lr_at(step, tcfg.steps, tcfg)
        idx = step_indices(step, len(objects), tcfg.batch_size, tcfg.seed)
        batch = sampler.batch(idx, np.random.default_rng([tcfg.seed, 2, step]))
        local = slice(rank, None, world)
        batch = type(batch)(batch.images[local], batch.camera_to_world[local],
                            batch.valid[local], batch.target[local], batch.x[local]).to(dev)
        pred = net(batch.images, batch.camera_to_world, batch.valid, batch.x)
        # Loss in output units (0.1 m) so that its scale does not depend on the object sizes.
        loss = chamfer_loss(pred / mcfg.output_scale_m, batch.target / mcfg.output_scale_m)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        rate = tcfg.batch_size / (time.perf_counter() - t0)
        rates.append(rate)
        if rank != 0:
            continue
        row = {"step": step, "epoch": step / per_epoch, "loss": loss.item() * scale2,
               "lr": optimizer.param_groups[0]["lr"], "samples_per_s": rate}
        bar.set_postfix(loss=f"{row['loss']:.2e}", sps=f"{rate:.1f}")
        done = step + 1
        if done % tcfg.val_every == 0 or done == tcfg.steps:
            val = _validate(model, val_sampler, tcfg.max_views, dev)
            row["val_chamfer_l2"] = val
        with open(run / "log.jsonl", "a") as fh:
            fh.write(json.dumps(row) + "\n")
        if "val_chamfer_l2" in row:
            save_weights(run / "model.safetensors", model)
            save_training_state(run, model, optimizer, {"step": done, "val_chamfer_l2": val})
            plot_log(run)
    if world > 1:
        torch.distributed.destroy_process_group()
    return TrainResult(run, max(start, tcfg.steps), val,
                       float(np.median(rates)) if rates else 0.0)


def _init_distributed() -> tuple[int, int]:
    """(rank, world size); initialises torch.distributed when launched by torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    torch.distributed.init_process_group(backend)
    return torch.distributed.get_rank(), world
