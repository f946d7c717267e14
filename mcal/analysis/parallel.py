"""Independent posterior fits spread over the machine's cores.

The fits of one attribution (two explanations per unit, many units per file, many simulated
units in a validation) are independent: each has its own seed, so the results are the same
whatever the number of workers (tests/test_inference.py). Workers are forked processes
(``ProcessPoolExecutor`` with the ``fork`` start method: no re-import, about 10 ms to start);
where fork is not available, or with one worker, the fits run in this process.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor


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
    total)`` is called as results arrive.
    """
    items = list(items)
    n = min(workers, len(items))
    out = []
    if n <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        results = map(fn, items)
        ex = None
    else:
        ex = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("fork"))
        results = ex.map(fn, items)
    try:
        for r in results:
            out.append(r)
            if progress is not None:
                progress(len(out), len(items))
    finally:
        if ex is not None:
            ex.shutdown(cancel_futures=True)
    return out


__all__ = ["available_cpus", "pmap", "resolve_workers"]
