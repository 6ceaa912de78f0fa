"""Typed reading of the files the project takes in: JSON documents, text rows and .npz archives.

A file that parses but has the wrong structure (a list where an object belongs, a missing
field, a string for a number, a matrix of the wrong size, a file name that leaves its folder)
is refused with one line naming the file, the field and what is wrong, raised as the caller's
own error type (``CaptureError``, ``DatasetError``, ...), never as a ``KeyError`` or
``TypeError`` from deep inside a reader.

>>> doc = Node.load_json(path, CaptureError)
>>> frames = doc.field("frames").items()              # a non-empty list
>>> frames[0].field("transform_matrix").matrix((4, 4))  # finite float64, shape checked
"""

from __future__ import annotations

import json
import math
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

_MISSING: Any = object()


def _kind(value: Any) -> str:
    """A JSON-ish name of ``value``'s type, for messages."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, str):
        return f"the string {value[:40]!r}"
    if value is None:
        return "null"
    if isinstance(value, (int, float, np.number)):
        return f"the number {value}"
    return type(value).__name__


class Node:
    """A value read from ``file`` at ``where`` (``frames[3].transform_matrix``), with checks
    that raise ``error`` naming both; ``hint`` (what to do) ends every message."""

    def __init__(self, value: Any, file: str | Path, where: str = "",
                 error: type[Exception] = ValueError, hint: str = ""):
        self.value, self.file, self.where = value, Path(file), where
        self.error, self.hint = error, hint

    @classmethod
    def load_json(cls, path: str | Path, error: type[Exception] = ValueError,
                  hint: str = "") -> Node:
        """The document of a JSON file; a missing or unparsable file raises ``error``."""
        path = Path(path)
        if not path.is_file():
            raise error(f"{path} not found")
        try:
            return cls(json.loads(path.read_text()), path, "", error, hint)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise error(f"{path} is not valid JSON ({exc})") from None

    def fail(self, problem: str) -> NoReturn:
        """Raise ``error``: FILE: WHERE PROBLEM; HINT."""
        where = f" {self.where}" if self.where else ""
        hint = f"; {self.hint}" if self.hint else ""
        raise self.error(f"{self.file}:{where} {problem}{hint}")

    def _child(self, value: Any, where: str) -> Node:
        return Node(value, self.file, where, self.error, self.hint)

    # --- structure -----------------------------------------------------------------------

    def mapping(self) -> dict:
        """The value as a JSON object (refused otherwise)."""
        if not isinstance(self.value, dict):
            self.fail(f"must be a JSON object, not {_kind(self.value)}")
        return self.value

    def has(self, name: str) -> bool:
        """Whether the object has a non-null field ``name``."""
        return self.mapping().get(name) is not None

    def field(self, name: str, default: Any = _MISSING) -> Node:
        """The field ``name`` of this object; missing (or null) raises unless a default is given."""
        value = self.mapping().get(name)
        where = f"{self.where}.{name}" if self.where else name
        if value is None:
            if default is _MISSING:
                self.fail(f"lacks the field {name!r}")
            value = default
        return self._child(value, where)

    def items(self, min_len: int = 1) -> list[Node]:
        """The elements of this list (at least ``min_len`` of them)."""
        if not isinstance(self.value, list):
            self.fail(f"must be a list, not {_kind(self.value)}")
        if len(self.value) < min_len:
            self.fail(f"has {len(self.value)} entries, at least {min_len} needed")
        return [self._child(v, f"{self.where}[{i}]") for i, v in enumerate(self.value)]

    def entries(self, label: str = "{}") -> list[tuple[str, Node]]:
        """(key, value) of this object, each value's place named ``label.format(key)``."""
        return [(k, self._child(v, label.format(k))) for k, v in self.mapping().items()]

    # --- scalars -------------------------------------------------------------------------

    def number(self, positive: bool = False) -> float:
        """A finite number (a JSON number, or a text token that reads as one); ``positive``:
        above 0."""
        value = self.value
        if isinstance(value, bool) or not isinstance(value, (int, float, str, np.number)):
            self.fail(f"must be a number, not {_kind(value)}")
        try:
            out = float(value)
        except ValueError:
            self.fail(f"must be a number, not {_kind(value)}")
        if not math.isfinite(out):
            self.fail(f"must be a finite number, not {out} (NaN and inf are refused)")
        if positive and out <= 0:
            self.fail(f"must be positive, got {out:g}")
        return out

    def integer(self, minimum: int | None = None) -> int:
        """A whole number (``3`` or ``3.0``), at least ``minimum``."""
        out = self.number()
        if out != int(out):
            self.fail(f"must be a whole number, got {out:g}")
        if minimum is not None and out < minimum:
            self.fail(f"must be at least {minimum}, got {int(out)}")
        return int(out)

    def text(self) -> str:
        """A non-empty string."""
        if not isinstance(self.value, str) or not self.value:
            self.fail(f"must be a non-empty string, not {_kind(self.value)}")
        return self.value

    def matrix(self, shape: tuple[int, ...]) -> np.ndarray:
        """A finite float64 array of ``shape`` (a nested list, or a flat one of the same size)."""
        name = "x".join(map(str, shape))
        bad = _first_non_number(self.value) if isinstance(self.value, list) else self.value
        if bad is not _MISSING:
            self.fail(f"must be a {name} array of numbers, not {_kind(bad)}"
                      + (" inside a list" if bad is not self.value else ""))
        try:
            out = np.asarray(self.value, dtype=np.float64)
        except ValueError:
            self.fail(f"must be a {name} array of numbers, not a ragged list")
        if out.shape != shape:
            if out.size != math.prod(shape):
                self.fail(f"must be a {name} array of numbers, got {out.size} numbers "
                          f"(shape {out.shape})")
            out = out.reshape(shape)
        if not np.all(np.isfinite(out)):
            self.fail("has NaN or inf entries")
        return out

    def relative_path(self, folder: str | Path) -> Path:
        """A file name that stays inside ``folder``: ``folder / name``. Absolute names and
        names that climb out with ``..`` are refused, so a capture or dataset cannot make the
        project read files elsewhere on the machine (symbolic links inside are followed: the
        folder's owner put them there)."""
        name = self.text().replace("\\", "/")
        if os.path.isabs(name):
            self.fail(f"names the absolute path {name!r}; file names must be relative to "
                      f"{folder}")
        if os.path.normpath(name).split(os.sep)[0] == "..":
            self.fail(f"names {name!r}, outside {folder}; file names must stay inside it")
        return Path(folder) / name


def _first_non_number(value: list) -> Any:
    """The first leaf of a nested list that is not a number (``_MISSING`` when all are)."""
    for v in value:
        if isinstance(v, list):
            bad = _first_non_number(v)
            if bad is not _MISSING:
                return bad
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            return v
    return _MISSING


def plain_name(node: Node) -> str:
    """A name used as a single folder or file name (an object id): no separators, not . or ..
    — anything else could reach outside the folder that holds it."""
    name = node.text()
    if "/" in name or "\\" in name or name in (".", "..") or "\0" in name:
        node.fail(f"is {name!r}, not a plain name (no slash or backslash, not '.' or '..')")
    return name


def text_rows(path: Path, error: type[Exception] = ValueError, hint: str = "",
              keep_blank: bool = False) -> list[Node]:
    """The data lines of a whitespace-separated text file (``#`` comments skipped, blank lines
    too unless ``keep_blank``), each a :class:`Node` of its tokens placed at ``line N``."""
    if not path.is_file():
        raise error(f"{path} not found")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise error(f"{path} is not a text file") from None
    return [Node(line.split(), path, f"line {n}", error, hint)
            for n, line in enumerate(lines, start=1)
            if (keep_blank or line.strip()) and not line.lstrip().startswith("#")]


def tokens(row: Node, start: int, names: tuple[str, ...]) -> list[Node]:
    """The tokens of ``row`` (a text row) from ``start`` on, one :class:`Node` per name in
    ``names`` (placed as ``line N (NAME)``); too few tokens raise, naming the line."""
    values = row.value
    if len(values) < start + len(names):
        row.fail(f"has {len(values)} fields, {start + len(names)} expected (the last ones: "
                 f"{' '.join(names)})")
    return [Node(values[start + i], row.file, f"{row.where} ({name})", row.error, row.hint)
            for i, name in enumerate(names)]


def load_npz(path: Path, names: tuple[str, ...], error: type[Exception] = ValueError,
             hint: str = "") -> dict[str, np.ndarray]:
    """Every named array of an .npz archive, read in full (never unpickled). A missing,
    truncated or foreign file, or one without an array of ``names``, raises ``error``
    naming the file and, where it is, the array."""
    hint = f"; {hint}" if hint else ""
    if not path.is_file():
        raise error(f"{path} is missing{hint}")
    if not zipfile.is_zipfile(path):
        raise error(f"{path} is damaged (not an .npz archive: truncated, or another kind of "
                    f"file){hint}")
    try:
        with np.load(path, allow_pickle=False) as z:
            files = list(z.files)
            arrays = {name: z[name] for name in names if name in files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        if "pickle" in str(exc):  # numpy's own text would suggest loading it unsafely
            raise error(f"{path} holds pickled (object) arrays, which activehof never loads: "
                        f"it was not written by activehof{hint}") from None
        raise error(f"{path} is damaged ({type(exc).__name__}: {exc}){hint}") from None
    absent = [name for name in names if name not in arrays]
    if absent:
        raise error(f"{path} lacks the array {absent[0]!r} (it has {', '.join(files) or 'none'})"
                    f"{hint}")
    return arrays
