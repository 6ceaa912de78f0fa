"""Typed configs: frozen dataclasses whose choice fields are ``Literal`` types, checked once.

A config calls :func:`check_choices` in its ``__post_init__``; a string that is not one of its
field's ``Literal`` values is refused with a message that names the config, the field and the
values allowed (``ActiveHOFOptions(visibility='exakt')`` would otherwise run on silently).

Options a user may set are :func:`option` fields: their help line, :class:`Bounds` and flat
name travel with the field, so :func:`check_config` validates them and the CLI derives its flags
from them (:func:`flat_options`; ``activehof.cli.episode_args``) in one place.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal


def literal_values(annotation: Any) -> tuple[Any, ...]:
    """The values a ``Literal`` annotation allows (also inside ``X | None``); () for others."""
    if typing.get_origin(annotation) is Literal:
        return typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return tuple(v for arg in typing.get_args(annotation) for v in literal_values(arg))
    return ()


def _choice_fields(cls: type) -> tuple[tuple[str, tuple[Any, ...], bool], ...]:
    """(field name, allowed values, None allowed) of each Literal field of a dataclass."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        allowed = literal_values(hints[f.name])
        if allowed:
            out.append((f.name, allowed, type(None) in typing.get_args(hints[f.name])))
    return tuple(out)


def check_choices(config: Any) -> None:
    """Raise ValueError for the first ``Literal`` field of a dataclass instance whose value is
    not one of those its annotation allows."""
    for name, allowed, optional in _choice_fields(type(config)):
        value = getattr(config, name)
        if value in allowed or (optional and value is None):
            continue
        choices = ", ".join(repr(v) for v in allowed)
        raise ValueError(f"{type(config).__name__}.{name} = {value!r} is not allowed; choose one "
                         f"of {choices}")


# --- Options a user may set: bounds, help and flat names, read by check_config and the CLI ---

def is_switch(annotation: Any) -> bool:
    """Whether an option is an on/off switch: ``bool``, or ``bool | None`` (None: the
    planner's own default), read from a flag or from ``true`` / ``false`` text."""
    return annotation is bool or annotation == (bool | None)


@dataclasses.dataclass(frozen=True)
class Bounds:
    """The range a number option allows (None: unbounded on that side)."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    """The low end itself is not allowed (``> low``)."""
    high_open: bool = False
    """The high end itself is not allowed (``< high``)."""

    def allows(self, value: float) -> bool:
        """Whether ``value`` lies in the range."""
        above = self.low is None or (value > self.low if self.low_open else value >= self.low)
        below = self.high is None or (value < self.high if self.high_open else value <= self.high)
        return above and below

    def describe(self) -> str:
        """What the range asks for, as the CLI says it: "must be in [0, 1)", "must be at least
        1", "must be positive"."""
        if self.low is not None and self.high is not None:
            return (f"must be in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}"
                    f"{')' if self.high_open else ']'}")
        if self.low is not None:
            if self.low_open:
                return "must be positive" if self.low == 0 else f"must be above {self.low:g}"
            return f"must be at least {self.low:g}"
        if self.high is not None:
            return f"must be {'below' if self.high_open else 'at most'} {self.high:g}"
        return "may be any number"


def option(default: Any, help: str, *, bounds: Bounds | None = None, name: str | None = None,
           cli_choices: tuple[Any, ...] | None = None, metavar: str | None = None,
           cli: bool = True) -> Any:
    """A field of an options dataclass with what :func:`check_config` and the CLI read.

    help: the CLI's help line; bounds: the range of a number (checked by :func:`check_config`
    and by the CLI's argument type); name: its flat name (the CLI flag is ``--`` + the name with
    dashes; default: the field's name, after the names of the options it is nested in);
    cli_choices: the choices the CLI offers where fewer than the ``Literal`` allows (one that
    needs a robot scene); metavar: the CLI's placeholder; cli: False keeps it off the CLI.
    """
    metadata = {"help": help, "bounds": bounds, "name": name, "cli_choices": cli_choices,
                "metavar": metavar, "cli": cli}
    return dataclasses.field(default=default, metadata=metadata)


def check_config(config: Any) -> None:
    """:func:`check_choices`, then the :class:`Bounds` of every :func:`option` field: a
    ValueError names the config, the field and what it must be."""
    check_choices(config)
    for f in dataclasses.fields(config):
        bounds = f.metadata.get("bounds")
        value = getattr(config, f.name)
        if bounds is not None and not bounds.allows(value):
            raise ValueError(f"{type(config).__name__}.{f.name} {bounds.describe()}, got "
                             f"{value!r}")


@dataclasses.dataclass(frozen=True)
class FlatOption:
    """One :func:`option` field of an options dataclass, nested ones included, by flat name."""

    name: str
    """Its flat name: ``resolution``, ``cover_order`` (the field ``order`` of ``cover``)."""
    path: tuple[str, ...]
    """Field names from the outer dataclass down to it: ``("cover", "order")``."""
    annotation: Any
    """Its type (resolved)."""
    default: Any
    """Its default in the dataclass that declares it."""
    metadata: Mapping[str, Any]
    """What :func:`option` recorded (help, bounds, ...)."""

    @property
    def choices(self) -> tuple[Any, ...]:
        """The values the CLI offers (the ``Literal``'s unless ``cli_choices`` says fewer)."""
        return self.metadata.get("cli_choices") or literal_values(self.annotation)


def flat_options(cls: type, prefix: str = "", path: tuple[str, ...] = ()
                 ) -> tuple[FlatOption, ...]:
    """Every :func:`option` field of the options dataclass ``cls``, with the options nested in
    it (a field whose type is a dataclass) flattened under its name: ``cover.order`` is
    ``cover_order``."""
    hints = typing.get_type_hints(cls)
    out: list[FlatOption] = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out += flat_options(typing.cast(type, hint), f"{prefix}{f.name}_", (*path, f.name))
        elif "help" in f.metadata:
            out.append(FlatOption(f.metadata.get("name") or prefix + f.name, (*path, f.name),
                                  hint, f.default, f.metadata))
    return tuple(out)


def flat_values(config: Any) -> dict[str, Any]:
    """The config's :func:`option` values by flat name (:func:`flat_options`)."""
    def value(path: tuple[str, ...]) -> Any:
        node = config
        for part in path:
            node = getattr(node, part)
        return node
    return {o.name: value(o.path) for o in flat_options(type(config))}


def with_flat_values(config: Any, values: Mapping[str, Any]) -> Any:
    """A copy of the config with the options that ``values`` names by flat name replaced (the
    names it does not know are left alone; nested options are rebuilt, so validated again)."""
    changes: dict[str, Any] = {}
    for o in flat_options(type(config)):
        if o.name in values:
            node = changes
            for part in o.path[:-1]:
                node = node.setdefault(part, {})
            node[o.path[-1]] = values[o.name]
    return _replaced(config, changes)


def _replaced(config: Any, changes: dict[str, Any]) -> Any:
    nested = {k: _replaced(getattr(config, k), v) for k, v in changes.items()
              if isinstance(v, dict)}
    return dataclasses.replace(config, **{**changes, **nested}) if changes else config
