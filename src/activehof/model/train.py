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
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from activehof.data.store import Dataset
from activehof.io import CorruptFileError, atomic_write_bytes, atomic_write_json
from activehof.model.checkpoint import (
    load_training_state,
    save_training_state,
    save_weights,
    sha256_file,
)
from activehof.model.config import (
    ModelConfig,
    TrainConfig,
    get_preset,
    model_config_from_dict,
    read_run_config,
    train_config_from_dict,
)
from activehof.model.device import autocast, resolve_device, resolve_precision
from activehof.model.losses import chamfer_loss
from activehof.model.network import MultiHOF
from activehof.model.predictor import load_model, resolve_weights
from activehof.model.torch_dataset import Batch, KViewSampler, field_of_view_deg, load_objects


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
    """Learning rate of a step: the schedule times the linear warm-up factor."""
    warm = min(1.0, (step + 1) / cfg.warmup_steps) if cfg.warmup_steps > 0 else 1.0
    if cfg.lr_schedule == "constant":
        return cfg.lr * warm
    if cfg.lr_schedule == "cosine":
        frac = min(1.0, step / max(1, total))
        return warm * cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * frac)))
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


def train_step(net: torch.nn.Module, model: MultiHOF, optimizer: torch.optim.Optimizer,
               batch: Batch, precision: str,
               loss_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] = chamfer_loss
               ) -> torch.Tensor:
    """One optimisation step on a batch already on the device; returns the (detached) loss.

    net: ``model`` or its DistributedDataParallel wrapper; precision: a resolved precision
    (``fp32``/``bf16``: the forward pass under autocast, the loss in fp32).
    """
    scale = model.config.output_scale_m
    with autocast(precision, batch.images.device):
        pred = net(batch.images, batch.camera_to_world, batch.valid, batch.x)
    # Loss in output units (0.1 m) so that its scale does not depend on the object sizes.
    loss = loss_fn(pred.float() / scale, batch.target / scale)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return loss.detach()


def make_optimizer(model: torch.nn.Module, tcfg: TrainConfig) -> torch.optim.Adam:
    """Adam, fused where this torch build has a fused kernel for the parameters' device (2.3x
    faster per step than the multi-tensor one on the CPU for the 15M parameters of `fast`)."""
    params = list(model.parameters())
    try:
        return torch.optim.Adam(params, lr=tcfg.lr, weight_decay=tcfg.weight_decay, fused=True)
    except (RuntimeError, ValueError, TypeError):  # torch < 2.4 has no fused CPU Adam
        return torch.optim.Adam(params, lr=tcfg.lr, weight_decay=tcfg.weight_decay)


def match_layout(optimizer: torch.optim.Optimizer) -> None:
    """Give loaded optimizer state the memory format of its parameters.

    State loaded from a checkpoint is contiguous; beside channels-last parameters Adam's
    elementwise updates then run over mismatched strides (1.5x slower per step).
    """
    for group in optimizer.param_groups:
        for param in group["params"]:
            for key, value in optimizer.state.get(param, {}).items():
                if torch.is_tensor(value) and value.shape == param.shape:
                    optimizer.state[param][key] = torch.empty_like(param).copy_(value)


def prefetched(make: Callable[[int], Batch], steps: range, enabled: bool) -> Iterator[Batch]:
    """``make(step)`` for each step, the next one built in a background thread while the
    caller computes (torch and numpy release the GIL in the heavy parts of batch building)."""
    if not enabled or len(steps) < 2:
        yield from (make(step) for step in steps)
        return
    with ThreadPoolExecutor(1, thread_name_prefix="batch") as pool:
        pending = pool.submit(make, steps[0])
        for step in steps[1:]:
            batch = pending.result()
            pending = pool.submit(make, step)
            yield batch
        yield pending.result()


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
              device: torch.device, precision: str) -> float | None:
    """Mean validation Chamfer (m^2) with fixed views; k cycles through 1..max_views."""
    if sampler is None:
        return None
    model.eval()
    rng = np.random.default_rng(12345)
    losses = []
    with torch.no_grad():
        for i in range(len(sampler.objects)):
            b = sampler.batch([i], rng, k=1 + i % max_views).to(device)
            with autocast(precision, device):
                pred = model(b.images, b.camera_to_world, b.valid, b.x)
            losses.append(float(chamfer_loss(pred.float(), b.target)))
    model.train()
    return float(np.mean(losses))


def plot_log(run: Path) -> None:
    """RUN/log.jsonl -> RUN/loss.png (training loss and validation Chamfer per step)."""
    from activehof.plotting import pyplot, save_figure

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


def _kept_log(path: Path, start: int) -> str:
    """The log rows of steps < start (written before the checkpoint we resume from).

    A torn last line (the process was killed mid-write) is dropped; a damaged line elsewhere
    is an error that names the file.
    """
    if not path.exists():
        return ""
    lines = [line for line in path.read_text().splitlines() if line]
    keep = []
    for i, line in enumerate(lines):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                break
            raise CorruptFileError(f"{path} line {i + 1} is not valid JSON; repair or delete "
                                   "the line to resume") from None
        if row["step"] < start:
            keep.append(line)
    return "".join(line + "\n" for line in keep)


def _check_resume_overrides(saved: ModelConfig, tsaved: TrainConfig,
                            overrides: dict | None, started: dict | None = None) -> None:
    """A resumed run continues with its own configuration: refuse options that would change it
    silently, listing every one of them.

    overrides: config fields given for the resume (None values: not given); started: other
    options given for the resume -> (the value given, the value the run was started with),
    e.g. ``{"config": ("fast", "default"), "data": ("ds2", "ds1")}``.
    """
    changed = []
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        current = getattr(saved, key) if hasattr(saved, key) else getattr(tsaved, key)
        if value != current:
            changed.append((key, value, current))
    changed += [(key, given, was) for key, (given, was) in (started or {}).items()
                if given is not None and was is not None and given != was]
    if changed:
        given = ", ".join(f"--{k.replace('_', '-')} {v}" for k, v, _ in changed)
        was = ", ".join(f"--{k.replace('_', '-')} {c}" for k, _, c in changed)
        them = "it" if len(changed) == 1 else "them"
        raise ValueError(f"{given} cannot change a resumed run (it was started with {was}); "
                         f"resume without {them}, or start a new run with another --out")


# Fields a warm start may change: the convolutional encoder and the pooling read any image
# size; every other field fixes the shape of a weight tensor or the meaning of the output.
WARM_START_CHANGEABLE = ("image_size",)


def warm_start_config(init: ModelConfig, overrides: dict | None, ds: Dataset) -> ModelConfig:
    """The model config of a run warm-started from a model with config ``init``.

    The architecture is the init model's; only :data:`WARM_START_CHANGEABLE` fields may be
    overridden. The dataset must show the field of view the init model was trained on.
    """
    mcfg = dataclasses.replace(init)
    for key, value in (overrides or {}).items():
        if value is None or not hasattr(mcfg, key) or value == getattr(mcfg, key):
            continue
        if key not in WARM_START_CHANGEABLE:
            raise ValueError(f"--{key.replace('_', '-')} {value} cannot change a warm-started "
                             f"model (--init has {getattr(mcfg, key)}); drop it, or train from "
                             "scratch without --init")
        setattr(mcfg, key, value)
    fov = field_of_view_deg(ds.intrinsics)
    if not np.allclose(fov, (mcfg.fov_x_deg, mcfg.fov_y_deg), atol=0.05):
        raise ValueError(f"{ds.root} has a field of view of {fov[0]:.1f} x {fov[1]:.1f} degrees "
                         f"but the --init model was trained on {mcfg.fov_x_deg:.1f} x "
                         f"{mcfg.fov_y_deg:.1f}; build the dataset with the same intrinsics "
                         "(activehof data build --size) or train from scratch")
    return mcfg


def _init_record(run: Path, init: str | Path | None, resume: bool) -> dict:
    """``{"init": {"model", "sha256"}}`` for config.json: the warm start this run began from
    (kept from the saved config on resume), or {} for a run trained from scratch."""
    if resume:
        saved = read_run_config(run)
        return {"init": saved["init"]} if "init" in saved else {}
    if init is None:
        return {}
    return {"init": {"model": str(init), "sha256": sha256_file(resolve_weights(init))}}


def _preset_record(run: Path, preset: str | None, resume: bool) -> dict:
    """``{"preset": NAME}`` for config.json (kept from the saved config on resume; runs started
    before it was recorded have none)."""
    if resume:
        saved = read_run_config(run)
        return {"preset": saved["preset"]} if "preset" in saved else {}
    return {"preset": preset or "default"}


def _check_points(ds: Dataset, overrides: dict | None) -> None:
    """A given ``--points`` (``n_target``) must be at most the dataset's surface points per
    object; refused before any work. (A preset's own count above a small dataset's is drawn
    with replacement, as the tests' tiny datasets need.)"""
    wanted = (overrides or {}).get("n_target")
    config = ds.manifest.get("config")
    points = config.get("points") if isinstance(config, dict) else None
    if isinstance(points, int) and wanted is not None and wanted > points:
        raise ValueError(f"--points {wanted} is more than the {points} surface points per "
                         f"object of {ds.root}; use --points {points} or fewer, or rebuild the "
                         "dataset with a larger data build --points")


def _run_configs(run: Path, ds: Dataset, preset: str | None, seed: int | None, resume: bool,
                 overrides: dict | None, init: ModelConfig | None = None
                 ) -> tuple[ModelConfig, TrainConfig]:
    """The run's configuration: the saved one on resume (refusing overrides, a preset, a seed
    or a dataset that would change it), else the preset's with the overrides and the dataset's
    field of view (the model part taken from ``init``, the warm start's model, when given)."""
    if resume:
        if not (run / "state.json").exists():
            raise ValueError(f"{run} has no state.json to resume from; start without --resume")
        saved = read_run_config(run)
        mcfg = model_config_from_dict(saved["model"])
        tcfg = train_config_from_dict(saved["train"])
        _check_resume_overrides(mcfg, tcfg, overrides, {
            "config": (preset, saved.get("preset")), "seed": (seed, tcfg.seed),
            "data": (str(ds.root.resolve()), saved.get("data"))})
        return mcfg, tcfg
    if (run / "state.json").exists():
        raise ValueError(f"{run} already holds a training run; pass --resume to continue it "
                         "or choose another --out")
    mcfg, tcfg = _configs(preset or "default", {**(overrides or {}), "seed": seed})
    if init is not None:
        mcfg = warm_start_config(init, overrides, ds)
    if mcfg.fov_x_deg <= 0:
        mcfg.fov_x_deg, mcfg.fov_y_deg = field_of_view_deg(ds.intrinsics)
    return mcfg, tcfg


@dataclasses.dataclass
class _Loop:
    """Everything the optimisation loop of one process reads."""

    run: Path
    model: MultiHOF
    net: torch.nn.Module
    optimizer: torch.optim.Optimizer
    sampler: KViewSampler
    val_sampler: KViewSampler | None
    tcfg: TrainConfig
    dev: torch.device
    rank: int
    world: int
    per_epoch: int


def train(data: str | Path, out: str | Path, preset: str | None = None, steps: int | None = None,
          epochs: float | None = None, seed: int | None = None, device: str = "auto",
          resume: bool = False, overrides: dict | None = None,
          progress: bool = True, init: str | Path | None = None) -> TrainResult:
    """Train (or resume) a Multi-HOF run on a dataset; see the module docstring for RUN's files.

    preset: the :data:`~activehof.model.config.PRESETS` name (None: ``default``; on resume,
    None or the run's own: a resume keeps its preset, seed, dataset and config).
    overrides: ModelConfig/TrainConfig fields replacing the preset's (None values ignored).
    steps/epochs: total length of the run (steps win); on resume they may extend it.
    init: warm start (fine-tuning): a shipped model name, run folder or weights file whose
    weights and architecture the new run starts from, with a fresh optimizer and schedule;
    the preset and overrides set the training, and may change only the image size of the
    network (:data:`WARM_START_CHANGEABLE`). Ignored on resume (the checkpoint holds the state).
    """
    run = Path(out)
    ds = Dataset(data)
    rank, world = _init_distributed()
    start_from = None if resume or init is None else load_model(init, device="cpu")[0]
    mcfg, tcfg = _run_configs(run, ds, preset, seed, resume, overrides,
                              None if start_from is None else start_from.config)
    train_ids, val_ids = split_train_val(ds.object_ids("train"), tcfg.val_fraction, tcfg.seed)
    if not train_ids:
        raise ValueError(f"{ds.root} has no objects in split 'train'")
    _check_points(ds, overrides)
    per_epoch = math.ceil(len(train_ids) / tcfg.batch_size)
    if steps is not None:
        tcfg.steps = int(steps)
    elif epochs is not None:
        tcfg.steps = max(1, int(round(epochs * per_epoch)))
    dev = resolve_device(device)
    if world > 1 and dev.type == "cuda":
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))

    torch.manual_seed(tcfg.seed)
    model = MultiHOF(mcfg)
    if start_from is not None:
        model.load_state_dict(start_from.state_dict())
    model.to(dev)
    optimizer = make_optimizer(model, tcfg)
    start = 0
    if resume:
        start = int(load_training_state(run, model, optimizer)["step"])
        model.to(dev)
    kept_log = _kept_log(run / "log.jsonl", start)  # checked before anything is written
    model.use_channels_last(tcfg.channels_last)
    match_layout(optimizer)
    if rank == 0:
        run.mkdir(parents=True, exist_ok=True)
        atomic_write_json(run / "config.json", {
            "model": dataclasses.asdict(mcfg), "train": dataclasses.asdict(tcfg),
            "data": str(ds.root.resolve()), "train_ids": train_ids, "val_ids": val_ids,
            **_preset_record(run, preset, resume), **_init_record(run, init, resume)})
        atomic_write_bytes(run / "log.jsonl", kept_log.encode())
    objects = load_objects(ds, train_ids, mcfg, progress and rank == 0)
    val_sampler = (KViewSampler(load_objects(ds, val_ids, mcfg, False), tcfg, mcfg, False)
                   if val_ids and rank == 0 else None)
    net: torch.nn.Module = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[dev.index] if dev.type == "cuda" else None)
    loop = _Loop(run, model, net, optimizer, KViewSampler(objects, tcfg, mcfg, augment=True),
                 val_sampler, tcfg, dev, rank, world, per_epoch)
    val, rates = _optimise(loop, start, resolve_precision(tcfg.precision, dev), progress)
    if world > 1:
        torch.distributed.destroy_process_group()
    return TrainResult(run, max(start, tcfg.steps), val,
                       float(np.median(rates)) if rates else 0.0)


def _optimise(loop: _Loop, start: int, precision: str, progress: bool
              ) -> tuple[float | None, list[float]]:
    """Steps start..tcfg.steps: log every step, validate and checkpoint every val_every.

    Returns (the last validation Chamfer or None, samples per second of every step).
    """
    tcfg, model, optimizer, run = loop.tcfg, loop.model, loop.optimizer, loop.run
    model.train()
    rates: list[float] = []
    val = None
    scale2 = model.config.output_scale_m ** 2
    local = slice(loop.rank, None, loop.world)

    def make_batch(step: int) -> Batch:
        idx = step_indices(step, len(loop.sampler.objects), tcfg.batch_size, tcfg.seed)
        b = loop.sampler.batch(idx, np.random.default_rng([tcfg.seed, 2, step]))
        return Batch(b.images[local], b.camera_to_world[local], b.valid[local], b.target[local],
                     b.x[local]).to(loop.dev)

    steps = range(start, tcfg.steps)
    bar = tqdm(steps, desc="train", disable=not progress or loop.rank != 0, initial=start,
               total=tcfg.steps)
    t0 = time.perf_counter()
    for step, batch in zip(bar, prefetched(make_batch, steps, tcfg.prefetch), strict=True):
        for group in optimizer.param_groups:
            group["lr"] = lr_at(step, tcfg.steps, tcfg)
        loss = train_step(loop.net, model, optimizer, batch, precision)
        if loop.world > 1:  # log the loss of the whole batch, not of rank 0's share
            torch.distributed.all_reduce(loss)
            loss /= loop.world
        now = time.perf_counter()
        rate = tcfg.batch_size / (now - t0)  # includes any wait for the prefetched batch
        t0 = now
        rates.append(rate)
        if loop.rank != 0:
            continue
        row = {"step": step, "epoch": step / loop.per_epoch, "loss": loss.item() * scale2,
               "lr": optimizer.param_groups[0]["lr"], "samples_per_s": rate}
        if step == start:
            row["precision"] = precision
        bar.set_postfix(loss=f"{row['loss']:.2e}", sps=f"{rate:.1f}")
        done = step + 1
        if done % tcfg.val_every == 0 or done == tcfg.steps:
            t_val = time.perf_counter()
            val = _validate(model, loop.val_sampler, tcfg.max_views, loop.dev, precision)
            row["val_chamfer_l2"] = val
        with open(run / "log.jsonl", "a") as fh:
            fh.write(json.dumps(row) + "\n")
        if "val_chamfer_l2" in row:
            save_weights(run / "model.safetensors", model)
            save_training_state(run, model, optimizer, {"step": done, "val_chamfer_l2": val})
            plot_log(run)
            t0 += time.perf_counter() - t_val  # validation and checkpoints are not step time
    return val, rates


def _init_distributed() -> tuple[int, int]:
    """(rank, world size); initialises torch.distributed when launched by torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    torch.distributed.init_process_group(backend)
    return torch.distributed.get_rank(), world
