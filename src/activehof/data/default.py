"""The datasets experiments fall back on when no ``--data`` is given, built once into a cache.

``quick``: 2 objects of each procedural class, 8 views at 64 px (seconds). ``full``: the
project's evaluation dataset (docs/results.md): 460 procedural objects, 48 views at 128 px
(about 2 minutes with 2 workers, 1.2 GB). Both are built with the seed of the docs, so a cached
dataset is the same as one built by hand with the printed command.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from activehof.data.build import BuildConfig, build_dataset
from activehof.data.render import RenderConfig
from activehof.data.sources import ObjectSource, procedural_sources
from activehof.data.store import Dataset

CLASSES = ("shoe", "mug", "cup", "bowl", "bottle", "box")
RECIPES = {
    "quick": (dict.fromkeys(CLASSES, 2), RenderConfig(views=8, size=64), 2000),
    "full": (dict(zip(CLASSES, (200, 100, 40, 40, 40, 40), strict=True)),
             RenderConfig(views=48, size=128), 10000),
}


def recipe_sources(kind: str) -> list[ObjectSource]:
    """Every object of the ``kind`` recipe, each with its split (the docs' seed 0 and test
    share 0.2): what the ``kind`` default dataset holds, with meshes made on the fly."""
    return procedural_sources(RECIPES[kind][0], 0.2, seed=0)


def cache_dir(override: str | Path | None = None) -> Path:
    """Where default datasets live: ``override``, else ``$ACTIVEHOF_CACHE``, else
    ``$XDG_CACHE_HOME/activehof`` (``~/.cache/activehof``)."""
    if override is not None:
        return Path(override)
    if os.environ.get("ACTIVEHOF_CACHE"):
        return Path(os.environ["ACTIVEHOF_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "activehof"


def build_command(kind: str, out: Path) -> str:
    """The ``activehof data build`` command that makes the same dataset by hand."""
    counts, render, points = RECIPES[kind]
    return (f"activehof data build --classes {','.join(counts)} --count "
            f"{','.join(str(c) for c in counts.values())} --views {render.views} --size "
            f"{render.size} --points {points} --out {out}")


def default_dataset(kind: str = "quick", cache: str | Path | None = None, workers: int = 2,
                    progress: bool = True) -> Path:
    """The folder of the ``kind`` dataset in the cache, built first if needed (resumable)."""
    if kind not in RECIPES:
        raise ValueError(f"unknown default dataset {kind!r}; choose one of {sorted(RECIPES)}")
    out = cache_dir(cache) / f"dataset-{kind}"
    counts, render, points = RECIPES[kind]
    config = BuildConfig(render=render, points=points)
    if (out / "manifest.json").exists() and len(Dataset(out)) == sum(counts.values()):
        return out
    print(f"building the {kind} default dataset into {out} (once; the same as `"
          f"{build_command(kind, out)}`)", file=sys.stderr)
    t0 = time.perf_counter()
    summary = build_dataset(out, recipe_sources(kind), config,
                            workers=workers, progress=progress)
    size_mb = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 2**20
    print(f"built {summary['objects']} objects in {time.perf_counter() - t0:.0f} s "
          f"({size_mb:.0f} MB)", file=sys.stderr)
    return out
