"""Output folders of ``plan``, ``import``, ``train`` and ``experiment``: locked, marked, swept.

:func:`claimed_output` wraps a command's writes into its ``--out`` folder:

* **a lock** (:func:`activehof.io.folder_lock`, the kernel's ``flock`` on ``OUT/.lock``): a
  second command into the same folder is refused at once, naming the folder and the holder's
  pid. The kernel drops the lock however its holder ends, so a lock left by a killed process
  is simply taken over;
* **a marker** ``OUT/.activehof-out.json`` saying which command wrote the folder: a folder of
  another command (``plan`` into an ``import`` folder, one experiment into another's) is
  refused instead of being silently overwritten. Folders written before the marker existed
  are recognised by their files;
* **a sweep**: after the command succeeds, its own products (``products``, globs) that this run
  did not rewrite are deleted, so a rerun with fewer views leaves no stale ``view_07.png``.
  Stale files go only after success: a rerun that fails before writing keeps the earlier output.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from pathlib import Path

from activehof.io import CorruptFileError, atomic_write_json, folder_lock, read_json

MARKER = ".activehof-out.json"

# Files that identify a folder written before markers existed: command -> files it always wrote.
LEGACY_SIGNATURES: dict[str, tuple[str, ...]] = {
    "plan": ("poses.json", "coverage.csv"),
    "import": ("capture.json", "views.npz"),
    "train": ("config.json", "log.jsonl"),
}


class OutputFolderError(ValueError):
    """The output folder belongs to another command."""


def folder_owner(folder: Path) -> str | None:
    """The command that wrote ``folder`` (``plan``, ``experiment coverage``, ...), or None."""
    marker = folder / MARKER
    if marker.is_file():
        try:
            data = read_json(marker, "output-folder marker")
        except CorruptFileError:
            return None  # a torn marker: ours (only we write it), its content unknown
        command = data.get("command") if isinstance(data, dict) else None
        return command if isinstance(command, str) else None
    results = folder / "results.json"
    if results.is_file():
        try:
            data = read_json(results, "experiment results")
        except CorruptFileError:
            data = None
        if isinstance(data, dict) and isinstance(data.get("experiment"), str):
            return f"experiment {data['experiment']}"
    for command, files in LEGACY_SIGNATURES.items():
        if all((folder / name).exists() for name in files):
            return command
    return None


def _snapshot(folder: Path, products: Sequence[str]) -> dict[Path, tuple[int, int]]:
    found = {}
    for pattern in products:
        for path in folder.glob(pattern):
            if path.is_file():
                st = path.stat()
                found[path] = (st.st_ino, st.st_mtime_ns)
    return found


@contextlib.contextmanager
def claimed_output(folder: str | Path, command: str, products: Sequence[str] = ()
                   ) -> Iterator[Path]:
    """Hold ``folder`` for ``command`` while the block writes into it (see the module docstring).

    command: ``plan``, ``import``, ``train`` or ``experiment NAME``; products: globs relative to
    the folder of the files the command writes that a rerun may not rewrite (``images/*.png``).
    Raises :class:`activehof.io.LockedError` when another process writes the folder and
    :class:`OutputFolderError` when another command wrote it. A folder this call created is
    removed again when the block fails before writing anything.
    """
    folder = Path(folder)
    created = not folder.exists()
    owner = None if created else folder_owner(folder)
    if owner is not None and owner != command:
        raise OutputFolderError(
            f"{folder} holds the output of `activehof {owner}`; give `activehof {command}` "
            "another --out folder (or empty this one) instead of mixing the two")
    acquired = False
    try:
        with folder_lock(folder, f"activehof {command}"):
            acquired = True
            # Checked again under the lock: another command may have claimed it meanwhile.
            owner = folder_owner(folder)
            if owner is not None and owner != command:
                raise OutputFolderError(f"{folder} holds the output of `activehof {owner}`; "
                                        f"give `activehof {command}` another --out folder")
            # Only a folder this command wrote before is swept: a folder without a marker may
            # hold a user's own files that merely match a product glob (~/Desktop/episode.html).
            before = _snapshot(folder, products) if owner == command else {}
            if not (folder / MARKER).is_file():  # a folder of ours keeps its marker untouched
                atomic_write_json(folder / MARKER, {"command": command})
            yield folder
            for path, stamp in before.items():
                if path.is_file() and (path.stat().st_ino, path.stat().st_mtime_ns) == stamp:
                    path.unlink()  # not rewritten by this run: a stale product of an earlier one
    except BaseException:
        if created and acquired:  # a run refused by the lock must not remove the holder's lock
            _remove_if_only_ours(folder)
        raise


def _remove_if_only_ours(folder: Path) -> None:
    """Remove a folder that holds nothing but the lock and the marker (a failed first run)."""
    with contextlib.suppress(OSError):
        if {p.name for p in folder.iterdir()} <= {".lock", MARKER}:
            for name in (".lock", MARKER):
                (folder / name).unlink(missing_ok=True)
            folder.rmdir()
