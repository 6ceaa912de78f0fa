"""Typed unit params and results <-> the plain JSON data of the cache, in one place.

A unit's params and its result are frozen dataclasses (fields of plain types, tuples, ``X |
None``, ``Literal`` and nested dataclasses). :func:`to_plain` turns one into JSON data (the
cache file, the params digest); :func:`from_plain` builds it back from its annotations, and
raises :class:`RecordError` for data of another shape (a cache file written by other code).
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import Any, Literal, TypeVar

from activehof.io import to_jsonable

T = TypeVar("T")


class RecordError(ValueError):
    """Plain data that does not fit the record type it is read as."""


NOT_IN_DIGEST = {"digest": False}
"""Metadata of a field that only says where something is that another field identifies (a
file's path beside its sha256): :func:`to_plain` for a digest writes it as None, so that moving
the file or the repository keeps the cached units."""


IN_DIGEST_WHEN_SET = {"digest": "when set"}
"""Metadata of a field added after caches were written: :func:`to_plain` for a digest leaves it
out while it holds its default, so that every unit without it keeps the digest it had."""


def to_plain(value: Any, digest: bool = False) -> Any:
    """A dataclass (nested ones too) as JSON data: dicts of field values, lists for tuples.
    ``digest``: the data a digest is made of (fields marked :data:`NOT_IN_DIGEST` as None,
    those marked :data:`IN_DIGEST_WHEN_SET` left out at their default)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = [f for f in dataclasses.fields(value)
                  if not (digest and f.metadata.get("digest") == "when set"
                          and getattr(value, f.name) == f.default)]
        return {f.name: None if digest and f.metadata.get("digest") is False
                else to_plain(getattr(value, f.name), digest) for f in fields}
    if isinstance(value, (list, tuple)):
        return [to_plain(v, digest) for v in value]
    if isinstance(value, dict):
        return {str(k): to_plain(v, digest) for k, v in value.items()}
    return to_jsonable(value)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def from_plain(kind: Any, data: Any) -> Any:
    """``data`` (JSON data, as :func:`to_plain` writes it) as a value of type ``kind``."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if isinstance(kind, type) and dataclasses.is_dataclass(kind):
        if not isinstance(data, dict):
            raise RecordError(f"{kind.__name__}: expected an object, got {type(data).__name__}")
        names = {f.name for f in dataclasses.fields(kind)}
        if set(data) != names:
            raise RecordError(f"{kind.__name__}: fields {sorted(set(data) ^ names)} differ")
        hints = _hints(kind)
        return kind(**{name: from_plain(hints[name], data[name]) for name in names})
    if origin in (typing.Union, types.UnionType):
        if data is None and type(None) in args:
            return None
        for arg in (a for a in args if a is not type(None)):
            try:
                return from_plain(arg, data)
            except (RecordError, TypeError, ValueError):
                continue
        raise RecordError(f"{data!r} fits none of {kind}")
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(from_plain(args[0], v) for v in data)
        return tuple(from_plain(a, v) for a, v in zip(args, data, strict=True))
    if origin is list:
        return [from_plain(args[0], v) for v in data] if args else list(data)
    if origin is dict:
        return {k: from_plain(args[1], v) for k, v in data.items()} if args else dict(data)
    if origin is Literal:
        if data not in args:
            raise RecordError(f"{data!r} is not one of {args}")
        return data
    return _scalar(kind, data)


def _scalar(kind: Any, data: Any) -> Any:
    if kind is Any:
        return data
    if kind is float and isinstance(data, (int, float)) and not isinstance(data, bool):
        return float(data)
    if isinstance(kind, type) and not isinstance(data, kind):
        raise RecordError(f"expected {kind.__name__}, got {data!r}")
    return data


def round_trip(kind: type[T], value: T) -> T:
    """``value`` as it comes back from the cache (tuples, Python floats): what a unit returns
    in-process equals what a resumed sweep reads."""
    return typing.cast(T, from_plain(kind, to_plain(value)))
