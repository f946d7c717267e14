"""Independent posterior fits spread over the machine's cores.

The fits of one attribution (one per unit of a measured file, one per simulated unit of a
validation) are independent: each has its own random stream, so the results are the same
whatever the number of workers (tests/test_inference.py). Workers are a ``multiprocessing``
pool: forked on Linux (no re-import, about 10 ms to start), started by ``forkserver`` or
``spawn`` elsewhere (fork is unsafe on macOS, absent on Windows); with one worker the fits run
in this process.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence


def available_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def resolve_workers(workers: int | str) -> int:
    """``'auto'`` -> the available CPUs; an integer as given."""
    return available_cpus() if workers == "auto" else int(workers)


def pmap(
    fn: Callable,
    items: Sequence,
    workers: int,
    progress: Callable[[int, int], None] | None = None,
) -> list:
    """``[fn(x) for x in items]``, in order, on up to ``workers`` processes.

    ``fn`` must be a module-level function; items and results are pickled. ``progress(done,
    total)`` is called as results arrive. On Ctrl-C (or any error) the workers are stopped at
    once — they ignore SIGINT themselves, so only this process reports it.
    """
    return list(pimap(fn, items, workers, progress))


def new_pool(workers: int):
    """A worker pool of this platform's start method (workers ignore Ctrl-C)."""
    return multiprocessing.get_context(start_method()).Pool(workers, initializer=_ignore_interrupts)


def pimap(
    fn: Callable,
    items: Sequence,
    workers: int,
    progress: Callable[[int, int], None] | None = None,
    window: int | None = None,
    pool=None,
) -> Iterator:
    """:func:`pmap` as an iterator, with at most ``window`` items in flight (default: all):
    results that are large (per-sample frames) are then consumed before more are made, so
    memory stays bounded when this process is slower than the workers. ``pool``: an open
    pool to use (kept open after; a run's many engine calls share one).
    """
    items = list(items)
    n = min(workers, len(items))
    if n <= 1:
        for k, x in enumerate(items):
            yield fn(x)
            if progress is not None:
                progress(k + 1, len(items))
        return
    gate = threading.Semaphore(window) if window else None

    def feed():
        for x in items:
            if gate is not None:
                gate.acquire()
            yield x

    own = pool is None
    if own:
        pool = new_pool(n)
    try:
        for k, r in enumerate(pool.imap(fn, feed(), chunksize=1)):
            yield r
            if gate is not None:
                gate.release()
            if progress is not None:
                progress(k + 1, len(items))
    except BaseException:
        pool.terminate()
        raise
    else:
        if own:
            pool.close()
    finally:
        if own:
            pool.join()


def start_method() -> str:
    """Fork on Linux; forkserver where it exists, else spawn (safe on every platform)."""
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


def _ignore_interrupts() -> None:
    """Workers leave Ctrl-C to the parent, which stops them (no traceback from each)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


__all__ = ["available_cpus", "pimap", "pmap", "resolve_workers", "start_method"]
