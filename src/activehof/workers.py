"""Set-up shared by the worker processes of the dataset builder and the experiment runner."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager


def ignore_interrupts() -> None:
    """Let only the parent process handle Ctrl-C: it stops the pool and reports once, instead
    of every worker printing a KeyboardInterrupt traceback of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def worker_pool(workers: int, **kwargs) -> Iterator[ProcessPoolExecutor]:
    """A process pool whose workers ignore Ctrl-C; when the caller stops early (an interrupt
    or an error) the queued jobs are cancelled at once and the running ones finish their
    current item (every write is atomic) instead of the whole queue being worked off."""
    pool = ProcessPoolExecutor(workers, initializer=kwargs.pop("initializer", ignore_interrupts),
                               **kwargs)
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
