"""Helpers shared by the CLI modules."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from activehof.io import to_jsonable

if TYPE_CHECKING:
    from activehof.configs import Bounds

_Number = TypeVar("_Number", int, float)


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (the ``--json`` contract of every command)."""
    print(json.dumps(to_jsonable(obj)))


def report_failures(failures: list[dict]) -> int:
    """Name each failed unit of a sweep on stderr; the exit code: 1 if any failed, else 0."""
    for failure in failures:
        print(f"failed unit {failure['key']}: {failure['error']}", file=sys.stderr)
    return 1 if failures else 0


def last_coverage(values: list[float] | None) -> float | None:
    """The coverage after the last view of an episode's per-view list, or None where there is
    none (``coverage_true`` without a ground truth, ``coverage_pred`` of a planner without an
    estimate)."""
    return values[-1] if values else None


def fmt_coverage(value: float | None) -> str:
    """A coverage with 3 decimals for the printed summaries, or "n/a" where there is none."""
    return "n/a" if value is None else f"{value:.3f}"


def number(kind: type[_Number], text: str) -> _Number:
    """``text`` read as ``kind`` (int or float; finite) for an argparse type, or an
    ArgumentTypeError that says what was expected."""
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def bounded_number(kind: type[_Number], bounds: Bounds | None) -> Callable[[str], _Number]:
    """argparse type: a number of ``kind`` within ``bounds`` (an :func:`~activehof.configs.
    option` field's; the message says them)."""
    def parse(text: str) -> _Number:
        value = number(kind, text)
        if bounds is not None and not bounds.allows(value):
            raise argparse.ArgumentTypeError(f"{bounds.describe()}, got {value:g}")
        return value
    parse.__name__ = kind.__name__  # argparse names the type in "invalid ... value"
    return parse


def at_least(minimum: int) -> Callable[[str], int]:
    """argparse type: an integer >= ``minimum`` (the message names the bound)."""
    def parse(text: str) -> int:
        value = number(int, text)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value
    parse.__name__ = f"integer >= {minimum}"
    return parse


positive_int = at_least(1)
non_negative_int = at_least(0)


def int_between(minimum: int, maximum: int) -> Callable[[str], int]:
    """argparse type: an integer in [minimum, maximum] (a size whose arrays must fit)."""
    def parse(text: str) -> int:
        value = number(int, text)
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(
                f"must be between {minimum} and {maximum}, got {value}")
        return value
    parse.__name__ = f"integer in [{minimum}, {maximum}]"
    return parse


def finite_float(text: str) -> float:
    """argparse type: any finite number (an angle, a threshold); NaN and inf are refused."""
    return number(float, text)


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (a weight, a margin)."""
    value = number(float, text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be at least 0, got {value:g}")
    return value


def comma_list(parse: Callable[[str], _Number], what: str) -> Callable[[str], tuple[_Number, ...]]:
    """argparse type: ``what`` (e.g. "positive whole numbers") separated by commas, each read
    by the argparse type ``parse``."""
    def parse_list(text: str) -> tuple[_Number, ...]:
        try:
            return tuple(parse(part) for part in text.split(","))
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"expected {what} separated by commas, got "
                                             f"{text!r} ({exc})") from None
    parse_list.__name__ = f"list of {what}"
    return parse_list


positive_ints = comma_list(positive_int, "positive whole numbers")
"""argparse type: ``20`` or ``200,100``."""
finite_floats = comma_list(finite_float, "finite numbers")
"""argparse type: ``0,90,180``."""


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = number(float, text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value:g}")
    return value


def coverage_fraction(text: str) -> float:
    """argparse type: a target coverage in (0, 1]."""
    value = number(float, text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {value:g}")
    return value


def fraction_below_one(text: str) -> float:
    """argparse type: a share in [0, 1)."""
    value = number(float, text)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {value:g}")
    return value


def device_name(text: str) -> str:
    """argparse type: auto, cpu, cuda, cuda:N or mps (checked before any work starts)."""
    head, _, index = text.partition(":")
    if text in ("auto", "cpu", "cuda", "mps") or (head == "cuda" and index.isdigit()):
        return text
    raise argparse.ArgumentTypeError(f"unknown device {text!r}; use auto, cpu, cuda, cuda:N or mps")


def output_folder(text: str) -> Path:
    """argparse type: a folder to write into (it may not exist yet, but must not be a file)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder; give a folder")
    _check_writable_parent(path, path)
    return path


def output_file(text: str) -> Path:
    """argparse type: a file to write (checked before any work: not a folder, writable)."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; give a file name")
    _check_writable_parent(path, path.parent)
    return path


def _check_writable_parent(path: Path, start: Path) -> None:
    """The nearest existing folder at or above ``start`` must be a writable folder."""
    parent = next((p for p in [start, *start.parents] if p.exists()), Path("."))
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{parent} is a file, so {path} cannot be created")
    if not os.access(parent, os.W_OK):
        raise argparse.ArgumentTypeError(f"{parent} is not writable")


def view_counts(text: str) -> tuple[int, ...]:
    """argparse type: numbers of views k, ``1..11``, ``1,2,4`` or ``3``."""
    from activehof.model.evaluate import parse_views

    try:
        return tuple(parse_views(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
