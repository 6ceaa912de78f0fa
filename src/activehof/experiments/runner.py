"""Sweeps of independent units (object x planner x seed ...): cache, resume, process pool, Ray.

A :class:`Unit` is a file-safe ``key`` and its ``params``, a frozen dataclass; a unit function
``fn(params) -> Result`` (``Result`` another frozen dataclass, named by its return annotation)
is a module-level function (so worker processes and Ray can import it). :func:`run_units` runs
every unit whose result is not cached yet and returns all results in the order of the units.
Each result is cached as ``CACHE/<key>.json`` (atomic write, :mod:`~activehof.experiments.records`
turns params and results into JSON and back) together with a digest of its params and the
:data:`CACHE_VERSION`, so an interrupted sweep resumes where it stopped and a unit whose
settings changed, or that an older version of the code wrote, is recomputed. A unit that
raises comes back as a :class:`UnitFailure` and is not cached, so the next run retries it.

Executors: in-process (``workers=1``), a local process pool (``workers > 1``, spawned processes,
one torch thread each), or Ray (``ray_address``: ``"local"`` starts a local instance, anything
else is passed to ``ray.init(address=...)``; ``pip install 'activehof[ray]'``).
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import sys
import time
import traceback
import typing
from collections.abc import Callable
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

from tqdm import tqdm

from activehof.experiments.records import from_plain, round_trip, to_plain
from activehof.io import atomic_write_json
from activehof.workers import ignore_interrupts, worker_pool

CACHE_VERSION = 2
"""The layout of the cached units. A cache file of another version is recomputed, never read:
raise it when a params or result type changes shape (version 2: typed params and results; every
field written, none left out to keep the digests of older caches)."""

P = TypeVar("P")
R = TypeVar("R")
UnitFn = Callable[[P], R]


@dataclass(frozen=True)
class UnitFailure:
    """The result of a unit that raised: reported in the sweep's failures, never cached."""

    error: str
    """``"Type: message"``."""
    traceback: str = ""


@dataclass(frozen=True)
class Unit(Generic[P]):
    """One independent piece of a sweep."""

    key: str
    """Unique file-safe name within its cache folder, e.g. ``shoe-0003__oracle__s0``."""
    params: P
    """A frozen dataclass: everything ``fn`` needs, and everything its result depends on."""

    def __post_init__(self) -> None:
        bad = set(self.key) - set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                  "0123456789-_.=+@")
        if not self.key or bad or self.key.startswith("."):
            raise ValueError(f"unit key {self.key!r} must be a non-empty file name of letters, "
                             f"digits and -_.=+@ (bad characters: {sorted(bad)})")

    @property
    def digest(self) -> str:
        """sha256 (16 hex digits) of the params as canonical JSON (without the fields that only
        locate a file, ``records.NOT_IN_DIGEST``)."""
        text = json.dumps(to_plain(self.params, digest=True), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def result_type(fn: Callable[..., Any]) -> Any:
    """The result type a unit function declares (its return annotation)."""
    kind = typing.get_type_hints(fn).get("return")
    if kind is None:
        raise TypeError(f"unit function {fn.__qualname__} declares no result type (annotate "
                        "its return with a dataclass)")
    return kind


def succeeded(units: list[Unit[P]], results: list[R | UnitFailure]
              ) -> list[tuple[Unit[P], R]]:
    """The (unit, result) pairs of the units that did not fail."""
    return [(u, r) for u, r in zip(units, results, strict=True)
            if not isinstance(r, UnitFailure)]


def _limit_threads() -> None:
    """One torch/OpenMP thread per worker: workers already use every core between them (and
    Ctrl-C is left to the parent).

    Set through the environment, read when torch is first imported (a fresh worker process has
    not imported it yet); a process that already has torch is set directly.
    """
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)
    ignore_interrupts()


def _call(fn: UnitFn, params: Any) -> tuple[Any, float]:
    """Run one unit; an exception becomes a :class:`UnitFailure`, so one bad unit does not end
    a sweep. The result comes back as the cache would give it (:func:`records.round_trip`)."""
    t0 = time.perf_counter()
    try:
        result = round_trip(result_type(fn), fn(params))
    except Exception as exc:  # reported per unit, never cached
        result = UnitFailure(f"{type(exc).__name__}: {exc}", traceback.format_exc(limit=6))
    return result, time.perf_counter() - t0


def _ray_call(fn: UnitFn, params: Any) -> tuple[Any, float]:
    _limit_threads()
    return _call(fn, params)


def load_cached(path: Path, unit: Unit, kind: Any) -> Any | None:
    """The cached result of ``unit`` at ``path`` as a ``kind``, or None if missing, unreadable,
    stale (another params digest) or of another :data:`CACHE_VERSION`."""
    try:
        data = json.loads(path.read_text())
        if data.get("version") != CACHE_VERSION or data.get("digest") != unit.digest:
            return None
        return from_plain(kind, data["result"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def run_units(fn: UnitFn[P, R], units: list[Unit[P]], cache_dir: str | Path | None,
              workers: int = 1, ray_address: str | None = None, resume: bool = True,
              progress: bool = True, desc: str = "units") -> list[R | UnitFailure]:
    """Results (one per unit, in order) of ``fn`` over ``units``; see the module docstring.

    cache_dir: None disables caching. resume=False recomputes every unit (and overwrites its
    cache). A failed unit's result is a :class:`UnitFailure`.
    """
    keys = [u.key for u in units]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"unit keys must be unique within a sweep; repeated: {dup[:5]}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    cache = Path(cache_dir) if cache_dir is not None else None
    kind = result_type(fn)
    results: list[Any] = [None] * len(units)
    todo = []
    for i, unit in enumerate(units):
        cached = load_cached(cache / f"{unit.key}.json", unit, kind) if cache and resume \
            else None
        if cached is not None:
            results[i] = cached
        else:
            todo.append(i)
    bar = tqdm(total=len(units), initial=len(units) - len(todo), desc=desc, unit="unit",
               disable=not progress)

    def done(i: int, result: Any, seconds: float) -> None:
        results[i] = result
        if cache is not None and not isinstance(result, UnitFailure):
            unit = units[i]
            atomic_write_json(cache / f"{unit.key}.json",
                              {"version": CACHE_VERSION, "key": unit.key, "digest": unit.digest,
                               "params": to_plain(unit.params), "seconds": round(seconds, 3),
                               "result": to_plain(result)})
        bar.update(1)

    try:
        if ray_address:
            _run_ray(fn, units, todo, done, ray_address, workers)
        elif workers == 1 or len(todo) <= 1:
            for i in todo:
                done(i, *_call(fn, units[i].params))
        else:
            ctx = multiprocessing.get_context("spawn")  # torch is not fork-safe
            with worker_pool(min(workers, len(todo)), mp_context=ctx,
                             initializer=_limit_threads) as pool:
                futures = {pool.submit(_call, fn, units[i].params): i for i in todo}
                for future in as_completed(futures):
                    done(futures[future], *future.result())
    finally:
        bar.close()
    return results


def _run_ray(fn: UnitFn, units: list[Unit], todo: list[int], done, address: str,
             workers: int) -> None:
    try:
        import ray
    except ImportError as exc:
        raise ImportError("--ray needs Ray: pip install 'activehof[ray]'") from exc
    started = False
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(_ray_call)
        pending = {remote.remote(fn, units[i].params): i for i in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                done(pending.pop(ref), *ray.get(ref))
    finally:
        if started:
            ray.shutdown()
