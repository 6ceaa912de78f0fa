"""Memory estimates checked before work: a size that cannot fit is refused with its figure.

A giant ``--size``, ε, point count or a weights file whose config asks for a huge layer would
otherwise end, minutes later or at once, in a MemoryError traceback (or the kernel's OOM
killer). Callers estimate what the work needs and call :func:`require_memory` first.
"""

from __future__ import annotations

import os
from pathlib import Path

BYTES_PER_RAY = 256
"""Peak bytes per ray of one simulated image (directions, hits, normals, colours, depth: 190
measured with tracemalloc at 256 px, rounded up for Embree's own buffers)."""


class InsufficientMemoryError(ValueError):
    """The work would need more memory than the machine has available."""


def available_bytes() -> int | None:
    """Memory the kernel can give this process now (``MemAvailable``, capped by a container's
    cgroup limit, where the OOM killer strikes first), or None if unknown."""
    free = _mem_available()
    room = _cgroup_room()
    if free is None or room is None:
        return free if room is None else room
    return min(free, room)


def _mem_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _cgroup_room() -> int | None:
    """Bytes left under this process's cgroup memory limit (v2, then v1); None if unlimited."""
    for limit_file, usage_file in (("memory.max", "memory.current"),
                                   ("memory/memory.limit_in_bytes",
                                    "memory/memory.usage_in_bytes")):
        root = Path("/sys/fs/cgroup")
        try:
            limit = (root / limit_file).read_text().strip()
            if limit == "max" or int(limit) >= 1 << 60:  # v1 writes a huge number for "none"
                return None
            return max(0, int(limit) - int((root / usage_file).read_text()))
        except (OSError, ValueError):
            continue
    return None


def format_bytes(n: float) -> str:
    """``n`` bytes as e.g. ``74.5 GiB``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover (the loop returns)


def require_memory(needed: float, what: str, hint: str) -> None:
    """Raise :class:`InsufficientMemoryError` when ``needed`` bytes exceed the available memory.

    what: the argument or file and value that asks for it (``--size 100000``); hint: what to
    do instead. Where the available memory is unknown nothing is checked.
    """
    available = available_bytes()
    if available is not None and needed > available:
        raise InsufficientMemoryError(
            f"{what} needs about {format_bytes(needed)} of memory, but {format_bytes(available)} "
            f"is available; {hint}")
