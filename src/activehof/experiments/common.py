"""What every experiment shares: its context (CLI settings), objects, models, outputs, stats.

An experiment writes into ``ctx.out``: ``units/<key>.json`` (the cached per-unit results),
``results.csv`` (one row per unit), ``results.json`` (settings, summary, tables, findings, the
command), ``tables.md`` (the tables laid out like the paper's) and ``figures/*.png``.
"""

from __future__ import annotations

import csv
import functools
import io
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from activehof.configs import Bounds, option
from activehof.data.sources import ObjectSource, mesh_folder_sources, round_robin
from activehof.experiments.records import NOT_IN_DIGEST
from activehof.experiments.runner import Unit, UnitFailure, UnitFn, run_units
from activehof.experiments.tables import Table
from activehof.io import atomic_write_bytes, atomic_write_json
from activehof.plotting import pyplot, save_figure  # noqa: F401  (the experiments import them from here)


@dataclass
class Context:
    """Settings shared by every experiment (the common CLI options)."""

    out: Path
    """Output folder of this experiment."""
    data: Path | None = None
    """Dataset folder (``activehof data build``): test objects, mesh files, true points."""
    model: str = "default"
    """Multi-HOF model: a shipped name, a run folder or a .safetensors file."""
    meshes: Path | None = None
    """Extra mesh folder (e.g. shared/data/real-dev), one object per sub-folder."""
    quick: bool = False
    """CI-size run: 1-2 objects, few views and candidates, small ground truth."""
    objects: int | None = None
    """At most this many objects per source (None: all; quick: 1)."""
    seeds: int | None = None
    """First views / trials per object (None: the experiment's default)."""
    workers: int = 1
    """Parallel worker processes (or Ray CPUs with ``ray="local"``)."""
    ray: str | None = None
    """Ray address: "local" starts a local instance; None: the local process pool."""
    device: str = "auto"
    """Torch device of the predictor: auto, cpu or cuda."""
    resume: bool = True
    """Reuse cached unit results."""
    progress: bool = True
    command: str = ""
    """The command line that produced the results (written into results.json; the CLI sets
    it)."""

    def sweep(self, fn: UnitFn, units: list[Unit], desc: str, cache: str = "units"
              ) -> list[Any]:
        """Run units through :func:`run_units` with this context's cache, workers and Ray."""
        return run_units(fn, units, self.out / cache, self.workers, self.ray, self.resume,
                         self.progress, desc)

    def n_seeds(self, default: int) -> int:
        return self.seeds if self.seeds is not None else (1 if self.quick else default)

    def limit(self, items: list, quick_default: int = 1) -> list:
        n = self.objects if self.objects is not None else (quick_default if self.quick else None)
        return items if n is None else items[:n]


# --- episode settings ------------------------------------------------------------------------

FRACTION = Bounds(0.0, 1.0, low_open=True)
"""A coverage level: in (0, 1]."""
COUNT = Bounds(1)
"""A whole number >= 1."""
IMAGE_SIZE = Bounds(16)
"""Image sizes in pixels."""


@dataclass(frozen=True)
class SweepSettings:
    """Settings of the planning episodes an experiment sweeps (coverage, multiview,
    novel-class, stopping); each episode runs with
    :class:`activehof.planning.episode.EpisodeSettings`. The fields made with
    :func:`~activehof.configs.option` are the options of ``activehof experiment NAME``."""

    max_views: int = option(20, "hard limit of views per episode", bounds=COUNT)
    """Hard limit of views per episode (the paper's 20)."""
    candidates: int | None = option(None, "candidate views per step (None: the ε-net's, 60)",
                                    bounds=COUNT)
    """Candidate views per step (None: the ε-net count, 60)."""
    seeds: int = 3
    """First views (and candidate sets) per object."""
    size: int | None = option(None, "image size in pixels (None: the dataset's)",
                              bounds=IMAGE_SIZE)
    """Image size in pixels (None: the dataset's)."""
    gt_points: int = 8192
    """Surface points of the ground truth."""
    gt_reference: int = 512
    """Reference views deciding which surface points are externally visible."""
    resolution: int = 24
    """Coverage voxels per edge (Active-HOF, oracle, set-cover)."""

    def planning(self, ig_metric: str = "rear-side-entropy") -> EpisodeConfig:
        """The settings the shared episode unit (experiments.episodes) reads."""
        return EpisodeConfig(self.max_views, self.candidates, self.size, self.gt_points,
                             self.gt_reference, self.resolution, ig_metric)


@dataclass(frozen=True)
class EpisodeConfig:
    """The settings of one planning episode unit (:class:`~activehof.experiments.episodes.
    EpisodeParams`): only what its result depends on, so that its digest changes exactly when
    its result can (another seed count or planner list reuses every cached episode)."""

    max_views: int
    candidates: int | None
    size: int | None
    gt_points: int
    gt_reference: int
    resolution: int
    ig_metric: str = "rear-side-entropy"
    depth_noise: bool = False
    """RealSense-like depth noise on the simulated camera."""
    fixed_candidates: bool = False
    """One candidate set per episode for every planner."""
    calibration_file: str | None = field(default=None, metadata=NOT_IN_DIGEST)
    """The calibration the planner's predictor stops on (experiment stopping). Not in the
    digest: where the file lies does not change an episode."""
    calibration_sha256: str | None = None
    """That file's sha256, in the digest: a refit reruns the episodes."""


def with_dataset_size(cfg, dataset):
    """``cfg`` with its image ``size`` taken from the dataset's images when it is None."""
    return cfg if cfg.size is not None else replace(cfg, size=dataset.intrinsics.width)


# --- objects ---------------------------------------------------------------------------------

def require_data(ctx: Context, what: str):
    """The context's Dataset, or a clear error naming the experiment that needs it."""
    from activehof.data.store import Dataset

    if ctx.data is None:
        raise ValueError(f"{what} needs --data DIR (a dataset from `activehof data build`)")
    return Dataset(ctx.data)


def dataset_sources(dataset, split: str = "test", classes: tuple[str, ...] | None = None
                    ) -> list[ObjectSource]:
    """The dataset's objects of ``split`` (and ``classes``) as sources of their mesh files."""
    out = []
    for oid in dataset.object_ids(split, classes):
        meta = dataset.meta(oid)
        out.append(ObjectSource(oid, meta["class"], meta["split"],
                                path=str(dataset.mesh_path(oid).resolve())))
    return out


def mesh_sources(meshes: Path | None) -> list[ObjectSource]:
    """The objects of a mesh folder (one per sub-folder or file), or none."""
    return [] if meshes is None else mesh_folder_sources(meshes, split="test")


def test_objects(ctx: Context, dataset, classes: tuple[str, ...] | None = None
                 ) -> list[tuple[ObjectSource, str]]:
    """The held-out objects of an experiment, each with its group: the dataset's test split
    ("dataset") and, with ``--meshes``, the mesh folder's objects ("mesh folder"); each source
    limited by ``ctx.limit`` after interleaving the classes, so that a limit spans them."""
    spread = round_robin(dataset_sources(dataset, "test", classes), lambda s: s.class_name)
    return [(s, "dataset") for s in ctx.limit(spread)] + mesh_folder_objects(ctx, classes)


def mesh_folder_objects(ctx: Context, classes: tuple[str, ...] | None = None
                        ) -> list[tuple[ObjectSource, str]]:
    """The objects of ``--meshes`` (of ``classes``, or all), each with its group "mesh folder",
    limited by ``ctx.limit``; none without ``--meshes``."""
    extra = [s for s in mesh_sources(ctx.meshes) if classes is None or s.class_name in classes]
    return [(s, "mesh folder") for s in ctx.limit(extra)]


# --- models ----------------------------------------------------------------------------------

@functools.lru_cache(maxsize=4)
def predictor(model: str, device: str = "auto"):
    """One Predictor per (model, device) and process: workers load the network once."""
    from activehof.model.predictor import load_predictor

    return load_predictor(model, None if device == "auto" else device)


def model_identity(model: str) -> str:
    """sha256 of the model's weights file: part of every unit digest, so a retrained model
    invalidates the cached results. Raises ModelLoadError (via load) for unknown models."""
    from activehof.model.checkpoint import sha256_file
    from activehof.model.predictor import WEIGHTS_DIR

    path = Path(model)
    if path.is_dir():
        path = path / "model.safetensors"
    elif not path.exists():
        path = WEIGHTS_DIR / f"{model}.safetensors"
    if not path.is_file():
        predictor(model)  # raises ModelLoadError with the list of shipped models and advice
    return sha256_file(path)


# --- statistics ------------------------------------------------------------------------------

def mean_std(values) -> tuple[float | None, float | None]:
    """(mean, population std) of the finite values, (None, None) when there are none."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return None, None
    return float(v.mean()), float(v.std())


def views_stats(views: list[int | None], cap: int) -> dict:
    """Views-to-coverage over episodes: unreached episodes count as ``cap`` (the paper's hard
    limit), and are counted in ``unreached``."""
    filled = [cap if v is None else v for v in views]
    mean, std = mean_std(filled)
    return {"mean": mean, "std": std, "n": len(views),
            "unreached": sum(v is None for v in views)}


# --- outputs ---------------------------------------------------------------------------------

def write_csv(path: Path, rows: list[dict]) -> None:
    """Rows of scalars as CSV (columns: the union of keys, in first-seen order)."""
    fields: list[str] = []
    for row in rows:
        fields += [k for k in row if k not in fields]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def write_outputs(ctx: Context, name: str, settings: dict, rows: list[dict], summary: dict,
                  tables: list[Table], findings: list[str], figures: list[str],
                  failures: list[dict]) -> dict:
    """Write results.csv / results.json / tables.md into ``ctx.out``; returns the JSON data.

    findings: generated lines on how ours compares with the paper (the report prints them).
    figures: file names under ``ctx.out / "figures"``.
    """
    ctx.out.mkdir(parents=True, exist_ok=True)
    write_csv(ctx.out / "results.csv", rows)
    data = {"experiment": name, "command": ctx.command, "quick": ctx.quick, "model": ctx.model,
            "data": str(ctx.data) if ctx.data else None,
            "meshes": str(ctx.meshes) if ctx.meshes else None, "settings": settings,
            "summary": summary, "tables": [t.to_dict() for t in tables], "findings": findings,
            "figures": figures, "failures": failures}
    atomic_write_json(ctx.out / "results.json", data)
    text = "\n".join(t.to_markdown() for t in tables)
    if findings:
        text += "\n" + "\n".join(f"- {f}" for f in findings) + "\n"
    atomic_write_bytes(ctx.out / "tables.md", text.encode())
    return data


def failures_of(units: list[Unit], results: list) -> list[dict]:
    """The units that raised: key and error message (results.json's ``failures``)."""
    return [{"key": u.key, "error": r.error} for u, r in zip(units, results, strict=True)
            if isinstance(r, UnitFailure)]


def result_fields(result: Any, names: tuple[str, ...]) -> dict[str, Any]:
    """The fields ``names`` of a unit's result as results.csv columns (None for a failed
    unit)."""
    ok = not isinstance(result, UnitFailure)
    return {name: getattr(result, name) if ok else None for name in names}


def last_value(values: Any) -> Any:
    """The last of a result's per-view values (None for none)."""
    return values[-1] if values else None


def error_of(result: Any) -> str | None:
    """The error message of a failed unit's result, None for a result (results.csv's
    ``error`` column)."""
    return result.error if isinstance(result, UnitFailure) else None


def figure_path(ctx: Context, name: str) -> Path:
    path = ctx.out / "figures" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


