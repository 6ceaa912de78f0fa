"""File output helpers: plain-JSON conversion and atomic writes (temporary file + rename).

Nothing half-written is ever left under a final name: every writer goes through here."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

_UMASK = os.umask(0)
os.umask(_UMASK)


def to_jsonable(value: Any) -> Any:
    """Numpy scalars/arrays and paths -> plain JSON types."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


class CorruptFileError(ValueError):
    """A file the project wrote earlier that cannot be read back (truncated, edited, damaged)."""


def read_json(path: str | Path, what: str = "file") -> Any:
    """Parse a JSON file, naming the file and what to do when it is damaged."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CorruptFileError(f"{path} is not valid JSON ({exc}): the {what} is damaged; "
                               "restore it, or delete it so that it is rebuilt") from None


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path`` and rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_bytes(path, json.dumps(to_jsonable(obj), indent=2).encode())


def atomic_savez(path: str | Path, compressed: bool = True, **arrays: np.ndarray) -> None:
    """Save arrays as an .npz through a temporary file and a rename."""
    import io as _io

    buf = _io.BytesIO()
    # Typed loosely: numpy's stubs read an array named "allow_pickle" as that flag of theirs.
    save: Callable[..., None] = np.savez_compressed if compressed else np.savez
    save(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def atomic_save_png(path: str | Path, image: np.ndarray) -> None:
    """Save an image array (uint8 RGB/gray, or uint16 gray) as a PNG, atomically."""
    import io as _io

    from PIL import Image

    buf = _io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


class LockedError(ValueError):
    """Another process holds the folder's lock."""


@contextlib.contextmanager
def folder_lock(folder: str | Path, what: str) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (its ``.lock`` file) or raise :class:`LockedError`
    at once: two writers of one folder would silently replace each other's files.

    The lock is the kernel's (``fcntl.flock``), so it is released however the holder ends; on
    systems without ``fcntl`` (Windows) no lock is taken.
    """
    try:
        import fcntl
    except ImportError:
        yield
        return
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "a+") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            raise LockedError(f"{folder} is being written by {holder} ({what}); wait for it to "
                              "finish, or choose another folder") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"process {os.getpid()}")
        fh.flush()
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
