"""Parameter specifications shared by the procedural classes.

A class declares its parameters as :class:`Choice` and :class:`Range` specs. Every parameter is
drawn from the seed first, in a fixed order, and only then replaced by what the caller gave, so
that e.g. ``side="left"`` and ``side="right"`` with one seed give mirror images of one shoe.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Choice:
    """A categorical parameter."""

    options: tuple[str, ...]
    """The allowed values."""
    help: str
    """One line for ``activehof shapes list``."""

    def check(self, name: str, value: Any) -> str:
        if value not in self.options:
            raise ValueError(f"{name}={value!r} is not allowed; use one of {list(self.options)}")
        return str(value)

    def describe(self) -> str:
        return f"one of {', '.join(self.options)}"


@dataclass(frozen=True)
class Range:
    """A real parameter in a closed interval (metres for lengths)."""

    lo: float
    """Smallest allowed value."""
    hi: float
    """Largest allowed value."""
    help: str
    """One line for ``activehof shapes list``."""

    def check(self, name: str, value: Any) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}={value!r} is not a number; give a value in "
                             f"[{self.lo}, {self.hi}]") from None
        if not (self.lo <= v <= self.hi):
            raise ValueError(f"{name}={v} is out of range; give a value in [{self.lo}, {self.hi}]")
        return v

    def describe(self) -> str:
        return f"{self.lo:g} to {self.hi:g}"


Spec = Choice | Range


def check_params(class_name: str, specs: dict[str, Spec], given: dict[str, Any]) -> dict:
    """Validate caller parameters against ``specs``; returns them converted (str or float)."""
    unknown = sorted(set(given) - set(specs))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for class {class_name!r}; "
                         f"its parameters are {sorted(specs)}")
    return {name: specs[name].check(name, value) for name, value in given.items()}


def pick(rng: np.random.Generator, options: tuple[str, ...] | list[str],
         given: dict[str, Any], name: str) -> str:
    """Draw one option (always consuming the generator), then let ``given[name]`` override it."""
    drawn = str(options[rng.integers(len(options))])
    return given.get(name, drawn)


def wide_only_flag(rng: np.random.Generator, draw: bool, probability: float,
                   given: dict[str, Any], name: str) -> bool:
    """A yes/no feature that only the wide variety draws: True with ``probability`` when
    ``draw`` (consuming the generator only then, so standard objects keep their draws), else
    False; ``given[name]`` ("yes"/"no") overrides it."""
    drawn = draw and bool(rng.random() < probability)
    return given[name] == "yes" if name in given else drawn


def uniform(rng: np.random.Generator, lo: float, hi: float, given: dict[str, Any],
            name: str) -> float:
    """Draw from [lo, hi] (always consuming the generator); ``given[name]`` overrides it."""
    drawn = float(rng.uniform(lo, hi))
    return float(given.get(name, drawn))


def widened(span: tuple[float, float], allowed: tuple[float, float]) -> tuple[float, float]:
    """The range ``span`` grown by a fifth either way (the wide variety's draw), within the
    range a caller may ask for (``allowed``)."""
    return max(allowed[0], 0.8 * span[0]), min(allowed[1], 1.2 * span[1])
