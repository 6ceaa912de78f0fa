"""Experiment 4 (Tables VI-VII): generalisation to a novel class (mugs).

Two Multi-HOF models, one trained on the dataset's mugs only and one on its shoes only (with the
same trainer, ``activehof train``, unless ``--mug-model`` / ``--shoe-model`` are given), are
compared on the mug test set:

* IoU for k = 1..7 input views (as in Experiment 3);
* views for Active-HOF (dynamic) to cover 70 / 80 / 90 % of the *true* mug surface.

Training on one class uses a class view of the training dataset (``--train-data``, by default
``--data``): ``OUT/models/<recipe>/data-<class>/`` holds a manifest listing only that class's
train objects, whose folders link to the original dataset's; ``<recipe>`` is a digest of the
training data and recipe, so another recipe trains fresh models. A separate training dataset must
not hold any of the test objects (the same generator seed or mesh file): checked before training.

The budget has two stages, as the shipped ``default`` had: a first run (``cpu-long``: many
samples, 512 points each) learns the coarse shapes, then a fine-tune from it with 4x the points
(``cpu-dense``) sharpens the surfaces (docs/model.md, "What limits the surface"). The fine-tune
lives in ``<class>-only-<preset>-from-<steps>``, so more first-stage steps fine-tune afresh.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from activehof.configs import Bounds, option
from activehof.experiments.common import (
    COUNT,
    FRACTION,
    Context,
    SweepSettings,
    failures_of,
    figure_path,
    model_identity,
    pyplot,
    require_data,
    save_figure,
    test_objects,
    views_stats,
    with_dataset_size,
    write_outputs,
)
from activehof.experiments.episodes import EpisodeResult, episode_params, episode_unit
from activehof.experiments.reconstructions import ReconResult, iou_by_k, recon_unit, recon_units
from activehof.experiments.runner import Unit
from activehof.experiments.tables import MISSING, PAPER, Table, fmt, fmt_pair
from activehof.io import atomic_write_json, read_json
from activehof.planning.episode import first_reach

NAME = "novel-class"
CLASSES = ("mug", "shoe")
"""Training classes: the novel class (mug) and the paper's main class (shoe)."""
TEST_CLASS = "mug"


@dataclass(frozen=True)
class NovelClassConfig(SweepSettings):
    mug_model: str | None = option(None, "model trained on mugs only (None: train one into "
                                         "OUT/models)")
    """A model trained on mugs only (None: train one)."""
    shoe_model: str | None = option(None, "model trained on shoes only (None: train one)")
    """A model trained on shoes only (None: train one)."""
    train_data: str | None = option(None, "dataset whose mugs and shoes train those models "
                                          "(None: --data's train split)")
    """Dataset whose train objects of each class train the models (None: the test dataset's
    train split). A larger one, drawn with another seed, gives each class more objects."""
    train_config: str = option("cpu-long", "trainer preset for those models")
    """Trainer preset of the models trained here."""
    train_steps: int | None = option(4500, "first-stage training steps of those models",
                                     bounds=COUNT)
    """First-stage training steps (None: the preset's). With the fine-tune below, the default
    budget is 4500 steps of ``cpu-long`` (batch 32, 144k samples, about 54 minutes per model
    on a 2-core CPU), then 1500 steps of ``cpu-dense`` (batch 16 at 2048 points, 24k samples,
    about 16 minutes)."""
    train_points: int | None = option(None, "points per sample in the first stage's training "
                                            "loss (None: the preset's)", bounds=COUNT)
    """Predicted and true points per sample in the first stage's loss (None: the preset's);
    more points give sharper surfaces (docs/model.md, "What limits the surface")."""
    finetune_config: str = option("cpu-dense", "trainer preset of the second stage, a "
                                               "fine-tune")
    """Trainer preset of the second stage, a fine-tune of the first stage's model."""
    finetune_steps: int = option(1500, "second-stage steps (0: one stage only)",
                                 bounds=Bounds(0))
    """Second-stage steps; 0 trains one stage only."""
    views: tuple[int, ...] = option(tuple(range(1, 8)), "k values for Table VI", bounds=COUNT)
    points: int | None = None
    alphas: tuple[float, ...] = option((0.7, 0.8, 0.9), "true mug coverage levels",
                                       bounds=FRACTION)


def default_config(quick: bool) -> NovelClassConfig:
    if quick:
        return NovelClassConfig(train_config="tiny", train_steps=2, finetune_config="tiny",
                                finetune_steps=1, views=(1, 2, 3), points=512,
                                max_views=5, candidates=10, seeds=1, gt_points=1024,
                                gt_reference=64)
    return NovelClassConfig()


def class_view(dataset, class_name: str, out: Path) -> Path:
    """A dataset folder listing only ``class_name``'s train objects (links to ``dataset``)."""
    entries = [e for e in dataset.entries if e["class"] == class_name and e["split"] == "train"]
    if not entries:
        raise ValueError(f"{dataset.root} has no train objects of class {class_name!r} to train "
                         f"the {class_name}-only model; build a dataset with --classes "
                         f"shoe,mug or pass --{class_name}-model")
    (out / "objects").mkdir(parents=True, exist_ok=True)
    for e in entries:
        link = out / "objects" / e["id"]
        if not link.exists():
            os.symlink(dataset.object_dir(e["id"]).resolve(), link, target_is_directory=True)
    manifest = {**dataset.manifest, "objects": entries,
                "counts": {"train": len(entries), "test": 0}}
    atomic_write_json(out / "manifest.json", manifest)
    return out


def check_disjoint(train_set, test_set, test_ids: list[str],
                   classes: tuple[str, ...] = CLASSES) -> None:
    """Raise if the train objects of ``classes`` (those the models train on) in ``train_set``
    include any of ``test_ids`` of ``test_set``.

    Objects are compared by their source (a procedural class and generator seed, or a mesh file),
    not by id: two datasets built with different seeds reuse ids for different objects."""
    if train_set.root.resolve() == test_set.root.resolve():
        return  # one dataset: its splits are disjoint by construction
    test_sources = {test_set.meta(i)["source"]: i for i in test_ids}
    shared = [(i, test_sources[src]) for i in train_set.object_ids("train", classes)
              if (src := train_set.meta(i)["source"]) in test_sources]
    if shared:
        pairs = ", ".join(f"{a} = test {b}" for a, b in shared[:5])
        raise ValueError(f"--train-data {train_set.root} trains on {len(shared)} of the test "
                         f"objects ({pairs}); build it with another --seed than {test_set.root}")


def recipe_folder(ctx: Context, train_set, cfg: NovelClassConfig) -> Path:
    """``OUT/models/<digest>``: one folder per training data and recipe, so that another recipe
    trains fresh models instead of resuming ones trained differently (more steps resume)."""
    recipe = {"data": str(train_set.root.resolve()), "preset": cfg.train_config,
              "points": cfg.train_points}
    digest = hashlib.sha256(json.dumps(recipe, sort_keys=True).encode()).hexdigest()[:8]
    folder = ctx.out / "models" / digest
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / "recipe.json", recipe)
    return folder


def ensure_trained(ctx: Context, dataset, class_name: str, cfg: NovelClassConfig) -> str:
    """The run folder of the ``class_name``-only model (the fine-tune's, with a second stage),
    each stage trained (or resumed) when not done.

    dataset: the training dataset (``--train-data``, or the test dataset)."""
    from activehof.model.config import get_preset

    folder = recipe_folder(ctx, dataset, cfg)
    data = folder / f"data-{class_name}"
    run = folder / f"{class_name}-only"
    steps = cfg.train_steps or get_preset(cfg.train_config).train.steps
    points = {"n_points": cfg.train_points, "n_target": cfg.train_points}
    _train_stage(ctx, dataset, class_name, data, run, cfg.train_config, steps, overrides=points)
    if cfg.finetune_steps == 0:
        return str(run)
    tuned = folder / f"{class_name}-only-{cfg.finetune_config}-from-{steps}"
    _train_stage(ctx, dataset, class_name, data, tuned, cfg.finetune_config,
                 cfg.finetune_steps, init=run)
    return str(tuned)


def _train_stage(ctx: Context, dataset, class_name: str, data: Path, run: Path, preset: str,
                 steps: int, overrides: dict | None = None, init: Path | None = None) -> None:
    """Train ``run`` to ``steps`` (resuming a partial run) unless it is there already."""
    from activehof.model.train import train

    state = run / "state.json"
    done = read_json(state, "experiment state")["step"] if state.exists() else 0
    if done > steps:
        # Its weights are those of the longer run: reporting them as `steps` would be wrong.
        raise ValueError(f"{run} was trained for {done} steps, more than the {steps} asked for; "
                         f"ask for >= {done} steps, or use another --out to train {steps}")
    if done < steps or not (run / "model.safetensors").exists():
        class_view(dataset, class_name, data)
        train(data, run, preset, steps=steps, device=ctx.device, resume=state.exists(),
              progress=ctx.progress, overrides=overrides, init=init)


def make_tables(iou: dict, views: dict, cfg: NovelClassConfig, n_objects: int) -> list[Table]:
    ks = list(cfg.views)
    rows = []
    for cls in CLASSES:
        paper = PAPER["VI"][cls]
        rows.append([f"{cls.capitalize()} (ours)",
                     *[fmt(iou[cls][str(k)]["iou"]) for k in ks]])
        rows.append([f"{cls.capitalize()} (paper)",
                     *[fmt(paper[k - 1]) if k <= len(paper) else MISSING for k in ks]])
    t6 = Table("VI", "Mean IoU of Multi-HOF trained on mugs only and on shoes only, on the mug "
                     "test set",
               ["Class", *[f"k = {k}" for k in ks]], rows,
               [f"ours over {n_objects} mug test objects; rows name the training class."])
    rows = []
    for alpha in cfg.alphas:
        paper = PAPER["VII"].get(round(alpha, 2), {})
        cells = []
        for cls in CLASSES:
            s = views[str(alpha)][cls]
            text = fmt_pair(s["mean"], s["std"])
            if s["unreached"]:
                text += f" ({s['unreached']}/{s['n']} capped)"
            cells.append(text)
        rows.append([f"{round(100 * alpha)}%", *cells,
                     *[fmt_pair(*paper[c]) if c in paper else MISSING for c in CLASSES]])
    t7 = Table("VII", "Views for Active-HOF to cover a share of the true mug surface with the "
                      "mug-trained and the shoe-trained model",
               ["Coverage", "Mug-trained (ours)", "Shoe-trained (ours)", "Mug-trained (paper)",
                "Shoe-trained (paper)"], rows,
               [f"true coverage; capped at {cfg.max_views} views."])
    return [t6, t7]


def findings(iou: dict, views: dict, cfg: NovelClassConfig) -> list[str]:
    ks = [str(k) for k in cfg.views]
    pairs = [(iou["mug"][k]["iou"], iou["shoe"][k]["iou"]) for k in ks
             if iou["mug"][k]["iou"] is not None and iou["shoe"][k]["iou"] is not None]
    better = sum(m > s for m, s in pairs)
    lines = [f"The mug-trained model has the higher IoU on mugs at {better} of {len(pairs)} "
             f"values of k (paper: 7 of 7, 0.56 vs 0.17-0.18)."]
    gaps = [(views[str(a)]["shoe"]["mean"], views[str(a)]["mug"]["mean"]) for a in cfg.alphas]
    gaps = [s - m for s, m in gaps if s is not None and m is not None]
    if gaps:
        lines.append("Extra views the shoe-trained model needs on mugs: "
                     + ", ".join(f"{g:+.2f}" for g in gaps)
                     + " at " + ", ".join(f"{round(100 * a)}%" for a in cfg.alphas)
                     + " (paper: +0.92, +1.18, +0.82).")
    return lines


def draw_figures(ctx: Context, iou: dict, views: dict, cfg: NovelClassConfig) -> list[str]:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    ks = list(cfg.views)
    for cls, color in zip(CLASSES, ("C0", "C1"), strict=True):
        axes[0].plot(ks, [iou[cls][str(k)]["iou"] or np.nan for k in ks], "o-", color=color,
                     label=f"{cls}-trained (ours)")
        paper = PAPER["VI"][cls]
        axes[0].plot(range(1, len(paper) + 1), paper, "s--", color=color, alpha=0.5,
                     label=f"{cls}-trained (paper)")
        x = [100 * a for a in cfg.alphas]
        axes[1].plot(x, [views[str(a)][cls]["mean"] or np.nan for a in cfg.alphas], "o-",
                     color=color, label=f"{cls}-trained (ours)")
        axes[1].plot(x, [PAPER["VII"].get(round(a, 2), {}).get(cls, (np.nan,))[0]
                         for a in cfg.alphas], "s--", color=color, alpha=0.5,
                     label=f"{cls}-trained (paper)")
    axes[0].set(xlabel="input views k", ylabel="IoU on mugs", title="Reconstruction")
    axes[1].set(xlabel="true mug coverage (%)", ylabel="views", title="View planning")
    for ax in axes:
        ax.legend(fontsize=7)
    save_figure(fig, figure_path(ctx, "novel_class.png"))
    return ["novel_class.png"]


def run(ctx: Context, cfg: NovelClassConfig | None = None) -> dict:
    cfg = cfg or default_config(ctx.quick)
    dataset = require_data(ctx, "experiment novel-class")
    cfg = with_dataset_size(cfg, dataset)
    mug_ids = ctx.limit(dataset.object_ids("test", (TEST_CLASS,)), quick_default=2)
    if not mug_ids:
        raise ValueError(f"{ctx.data} has no {TEST_CLASS} test objects; build a dataset with "
                         "--classes shoe,mug")
    given = {"mug": cfg.mug_model, "shoe": cfg.shoe_model}
    train_set = dataset
    if cfg.train_data is not None and not all(given.values()):
        from activehof.data.store import Dataset

        train_set = Dataset(cfg.train_data)
        check_disjoint(train_set, dataset, dataset.object_ids("test", CLASSES))
    models = {c: given[c] or ensure_trained(ctx, train_set, c, cfg) for c in CLASSES}
    shas = {c: model_identity(m) for c, m in models.items()}

    r_units = [u for c in CLASSES for u in recon_units(
        ctx, dataset, mug_ids, cfg.views, cfg.points, models[c], shas[c], tag=f"__{c}-model")]
    r_results = ctx.sweep(recon_unit, r_units, "mug IoU")
    n = len(mug_ids)
    iou = {c: iou_by_k(r_results[i * n:(i + 1) * n], cfg.views)
           for i, c in enumerate(CLASSES)}

    planning = cfg.planning()
    p_units = [Unit(f"{s.object_id}__{c}-model__s{seed}", episode_params(
        ctx, s, group, "active-hof", seed, max(cfg.alphas), "true", planning, models[c],
        shas[c], label=c))
        for s, group in test_objects(ctx, dataset, (TEST_CLASS,))
        for seed in range(ctx.n_seeds(cfg.seeds)) for c in CLASSES]
    p_results = ctx.sweep(episode_unit, p_units, "mug planning")
    views = {str(a): {c: views_stats([first_reach(r.coverage_true, a)
                                      for u, r in zip(p_units, p_results, strict=True)
                                      if u.params.label == c and isinstance(r, EpisodeResult)],
                                     cfg.max_views) for c in CLASSES} for a in cfg.alphas}

    rows = [{"object": u.params.object_id, "train_class": CLASSES[i // n], "k": row.k,
             "iou": row.iou, "chamfer_l1": row.chamfer_l1}
            for i, (u, r) in enumerate(zip(r_units, r_results, strict=True))
            if isinstance(r, ReconResult) for row in r.rows]
    rows += [{"object": u.params.source.object_id, "train_class": u.params.label,
              "seed": u.params.seed, "views": ok.views if ok else None,
              **{f"views_to_{round(100 * a)}": first_reach(ok.coverage_true if ok else None, a)
                 for a in cfg.alphas}} for u, r in zip(p_units, p_results, strict=True)
             for ok in [r if isinstance(r, EpisodeResult) else None]]
    return write_outputs(ctx, NAME, {**asdict(cfg), "models": models,
                                     "seeds": ctx.n_seeds(cfg.seeds), "objects": mug_ids},
                         rows, {"iou": iou, "views": views}, make_tables(iou, views, cfg, n),
                         findings(iou, views, cfg), draw_figures(ctx, iou, views, cfg),
                         failures_of(r_units + p_units, r_results + p_results))
