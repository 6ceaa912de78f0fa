"""Typed configs: frozen dataclasses whose choice fields are ``Literal`` types, checked once.

A config calls :func:`check_choices` in its ``__post_init__``; a string that is not one of its
field's ``Literal`` values is refused with a message that names the config, the field and the
values allowed (``EpisodeSettings(visibility='exakt')`` would otherwise run on silently).
"""

from __future__ import annotations

import dataclasses
import types
import typing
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
