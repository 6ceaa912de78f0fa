"""Training-step benchmark: the first CPU recipe against the current one, in the same run.

Both recipes train the same network (same initial weights) on the same seeded batches with the
same thread count; they differ only in how a step is computed:

* **old**: fp32, contiguous images, the dense Chamfer loss (autograd through the whole distance
  matrix), multi-tensor Adam, batches built between steps;
* **new**: the trainer's defaults: the image encoder under bf16 autocast where the CPU has
  native bf16 (AMX / AVX-512 bf16; the decoder and the loss stay fp32), channels-last
  convolutions, the matched-pair Chamfer loss with KD-tree matching, fused Adam, the next batch
  built in a background thread.

It prints a table of the components (batch building; encoder, decoder and loss each forward +
backward, timed in isolation; the Adam step) and of whole steps, and ends with one JSON line:
``samples_per_s_old``, ``samples_per_s_new``, ``speedup`` and ``loss_rel_diff`` (relative
difference of the two recipes' mean training loss over the same seeded steps from the same
start).

    python benchmarks/train_step.py --quick              # < 3 min on 2 cores
    python benchmarks/train_step.py --data data/procedural --steps 40 --threads 2

Without ``--data`` a small procedural dataset is built in a temporary folder first.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch starts its OpenMP pool

import argparse  # noqa: E402
import copy  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from activehof.data.build import BuildConfig, build_dataset  # noqa: E402
from activehof.data.render import RenderConfig  # noqa: E402
from activehof.data.sources import procedural_sources  # noqa: E402
from activehof.data.store import Dataset  # noqa: E402
from activehof.model.config import get_preset  # noqa: E402
from activehof.model.device import autocast, resolve_precision  # noqa: E402
from activehof.model.losses import chamfer_loss, chamfer_loss_dense  # noqa: E402
from activehof.model.network import MultiHOF  # noqa: E402
from activehof.model.torch_dataset import (  # noqa: E402
    Batch,
    KViewSampler,
    field_of_view_deg,
    load_objects,
)
from activehof.model.train import (  # noqa: E402
    make_optimizer,
    match_layout,
    prefetched,
    step_indices,
    train_step,
)


@dataclass(frozen=True)
class Recipe:
    name: str
    precision: str
    channels_last: bool
    loss: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    prefetch: bool
    fused_adam: bool


def timed(fn: Callable[[], object], reps: int) -> float:
    """Median wall time of ``fn`` in ms (after one warm-up call)."""
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def small_dataset(root: Path) -> Path:
    sources = procedural_sources({c: 4 for c in ("shoe", "mug", "cup", "bowl", "bottle", "box")},
                                 0.0, seed=0)
    build_dataset(root, sources, BuildConfig(RenderConfig(views=12, size=128)), workers=2,
                  progress=False)
    return root


def components(model: MultiHOF, opt: torch.optim.Optimizer, make: Callable[[int], Batch],
               recipe: Recipe, reps: int) -> dict[str, float]:
    """ms of each part of a step, each forward + backward in isolation."""
    dev = torch.device("cpu")
    batch = make(0)
    scale = model.config.output_scale_m
    images = batch.images[batch.valid]

    def encoder() -> None:
        with autocast(recipe.precision, dev):
            codes = model.encode(images)
        codes.float().sum().backward()

    with torch.no_grad(), autocast(recipe.precision, dev):
        flat = model.encode(images).float()
    codes = flat.new_zeros(*batch.valid.shape, flat.shape[-1])
    codes[batch.valid] = flat

    def decoder() -> None:
        c = codes.clone().requires_grad_(True)
        with autocast(recipe.precision, dev):
            pred = model.decode(c, batch.camera_to_world, batch.valid, batch.x)
        pred.float().sum().backward()

    with torch.no_grad(), autocast(recipe.precision, dev):
        pred = model.decode(codes, batch.camera_to_world, batch.valid, batch.x).float()

    def loss() -> None:
        p = pred.clone().requires_grad_(True)
        recipe.loss(p / scale, batch.target / scale).backward()

    out = {"batch building": timed(lambda: make(1), reps), "encoder": timed(encoder, reps),
           "decoder": timed(decoder, reps), "loss": timed(loss, reps)}
    opt.zero_grad()
    encoder()  # gradients of every parameter for Adam to apply
    decoder()
    out["optimizer"] = timed(opt.step, reps)
    return out


def batch_maker(sampler: KViewSampler, n_objects: int, tcfg) -> Callable[[int], Batch]:
    def make(step: int) -> Batch:
        idx = step_indices(step, n_objects, tcfg.batch_size, tcfg.seed)
        return sampler.batch(idx, np.random.default_rng([tcfg.seed, 2, step]))
    return make


def common_start(mcfg, tcfg, make: Callable[[int], Batch], warmup: int) -> tuple[dict, dict]:
    """Model and Adam state after ``warmup`` fp32 steps from a seeded initialisation.

    Both recipes continue from this state: Adam's first steps from a fresh state jump far (the
    loss rises tenfold at step 2), and a comparison of losses across that jump measures chaos,
    not the recipes.
    """
    torch.manual_seed(0)
    model = MultiHOF(mcfg).train()
    opt = torch.optim.Adam(model.parameters(), lr=tcfg.lr)
    for step in range(warmup):
        train_step(model, model, opt, make(10_000 + step), "fp32")
    return copy.deepcopy(model.state_dict()), copy.deepcopy(opt.state_dict())


def run_recipe(recipe: Recipe, mcfg, tcfg, make: Callable[[int], Batch], start: tuple[dict, dict],
               steps: int, reps: int) -> dict:
    model = MultiHOF(mcfg)
    model.load_state_dict(start[0])
    model.use_channels_last(recipe.channels_last).train()
    opt = (make_optimizer(model, tcfg) if recipe.fused_adam
           else torch.optim.Adam(model.parameters(), lr=tcfg.lr))
    opt.load_state_dict(copy.deepcopy(start[1]))  # Adam keeps (and updates) the given tensors
    match_layout(opt)

    losses, times = [], []
    t0 = time.perf_counter()
    for batch in prefetched(make, range(steps), recipe.prefetch):
        loss = train_step(model, model, opt, batch, recipe.precision, recipe.loss)
        losses.append(float(loss))
        now = time.perf_counter()
        times.append(now - t0)
        t0 = now
    step_s = statistics.median(times[2:] if len(times) > 4 else times)  # skip oneDNN warm-up
    return {"loss": float(np.mean(losses)), "step_ms": step_s * 1e3,
            "samples_per_s": tcfg.batch_size / step_s,
            "components": components(model, opt, make, recipe, reps)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="dataset (default: a small one)")
    ap.add_argument("--config", default="fast", help="model preset (default fast: 64 px)")
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--points", type=int, default=1024, help="predicted and target points")
    ap.add_argument("--steps", type=int, default=24, help="whole steps timed per recipe")
    ap.add_argument("--reps", type=int, default=5, help="repetitions per component")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--warmup", type=int, default=4,
                    help="shared fp32 steps before the recipes are compared")
    ap.add_argument("--quick", action="store_true", help="8 steps, 3 repetitions")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    steps, reps = (8, 3) if args.quick else (args.steps, args.reps)
    preset = get_preset(args.config)
    mcfg = preset.model
    tcfg = dataclasses.replace(preset.train, batch_size=args.batch_size, n_points=args.points,
                               n_target=args.points)
    with tempfile.TemporaryDirectory() as tmp:
        ds = Dataset(args.data or small_dataset(Path(tmp)))
        mcfg.fov_x_deg, mcfg.fov_y_deg = field_of_view_deg(ds.intrinsics)
        ids = ds.object_ids("train")[:64]
        sampler = KViewSampler(load_objects(ds, ids, mcfg, False), tcfg, mcfg, augment=True)
    new_precision = resolve_precision("auto", torch.device("cpu"))
    recipes = [Recipe("old", "fp32", False, chamfer_loss_dense, False, False),
               Recipe("new", new_precision, True, chamfer_loss, True, True)]
    make = batch_maker(sampler, len(ids), tcfg)
    start = common_start(mcfg, tcfg, make, args.warmup)
    results = {r.name: run_recipe(r, mcfg, tcfg, make, start, steps, reps) for r in recipes}
    old, new = results["old"], results["new"]
    print(f"preset {args.config} ({mcfg.encoder}, {mcfg.image_size} px), batch {tcfg.batch_size},"
          f" k <= {tcfg.max_views}, {tcfg.n_points} points, {torch.get_num_threads()} threads, "
          f"{len(ids)} objects; new precision {new_precision}")
    print(f"{'component (ms)':<26}{'old':>9}{'new':>9}{'speedup':>9}")
    for part in old["components"]:
        a, b = old["components"][part], new["components"][part]
        print(f"{part:<26}{a:9.1f}{b:9.1f}{a / b:8.2f}x")
    print(f"{'whole step (median)':<26}{old['step_ms']:9.1f}{new['step_ms']:9.1f}"
          f"{old['step_ms'] / new['step_ms']:8.2f}x")
    print(f"{'mean loss over steps':<26}{old['loss']:9.4f}{new['loss']:9.4f}")
    print(json.dumps({
        "samples_per_s_old": round(old["samples_per_s"], 2),
        "samples_per_s_new": round(new["samples_per_s"], 2),
        "speedup": round(new["samples_per_s"] / old["samples_per_s"], 3),
        "loss_rel_diff": round(abs(new["loss"] - old["loss"]) / old["loss"], 4),
        "threads": torch.get_num_threads(), "steps": steps, "precision_new": new_precision}))


if __name__ == "__main__":
    main()
