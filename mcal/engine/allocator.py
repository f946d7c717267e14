"""Keep glibc from returning mcal's work arrays to the OS after each use.

glibc serves allocations above its mmap threshold (128 kB at start) with fresh ``mmap`` pages
and trims the heap top on free (trim threshold, also 128 kB at start), so code that allocates
and frees the same large temporaries over and over pays page faults for memory it just
released. glibc raises both thresholds by itself once a large array has been freed — up to 32
MB and 64 MB — but the first ``mallopt`` call turns that adaptive rule off for good.

:func:`keep_freed_memory` sets the two thresholds to that adaptive ceiling, 32 MB and 64 MB, at
the start of every engine run and every attribution fit, and leaves them so. Measured here:

- the engine allocates and frees arrays of about 0.8 MB per chunk: two live 0.8 MB arrays
  cost 45 ns per sample with glibc's start values, 9 with these;
- one unit's attribution after an engine run (hundreds of temporaries of 0.1-8 MB; worked
  example, ``python scripts/allocator.py``, medians of 4 alternating runs, three runs of the
  script): with fixed 128 kB thresholds — what the previous version set back after every
  engine run, which left a Dask worker that had run a sweep slow for the fleet after it —
  0.98-1.07 s CPU a unit, ~110 000 page faults and 0.15 s of system time; with these
  thresholds 0.81-0.87 s and 24-41 faults; with glibc's own adaptive rule
  (``MCAL_MALLOC_TUNING=0``) 0.78-0.85 s and ~11 700 faults — the same as these within this
  machine's noise. The random-number bound of the benchmark, 2·10⁶ calibrations: 0.362 s with
  the fixed thresholds, 0.304 s with these. Peak RSS 245-247 MB in every case.

The lasting effect on the process: up to 64 MB of freed heap kept for reuse, arrays of up to 32
MB from the heap. It is done only in processes mcal owns — the ``mcal`` command line, its pool
workers, Dask workers running its tasks — never in an API user's interpreter unless asked
(``mcal.options(malloc_tuning=True)``; ``False``, or ``MCAL_MALLOC_TUNING=0`` for the command
line, leaves the allocator untouched everywhere; :mod:`mcal.runtime`). On other C libraries
this does nothing. No number depends on it (tested).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

from .. import runtime

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MB = 1024 * 1024
#: glibc's adaptive ceiling (DEFAULT_MMAP_THRESHOLD_MAX on 64-bit, trim twice it).
THRESHOLDS = {M_MMAP_THRESHOLD: 32 * MB, M_TRIM_THRESHOLD: 64 * MB}


@functools.cache
def _mallopt():
    # glibc's soname first: ctypes.util.find_library runs `ldconfig -p` in a subprocess, 10 ms
    # of each pool worker's first task (it is called there, after the fork)
    try:
        return ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        pass
    try:
        return ctypes.CDLL(ctypes.util.find_library("c")).mallopt
    except (OSError, AttributeError, TypeError):
        return None


def keep_freed_memory() -> bool:
    """Set :data:`THRESHOLDS` in this process where :func:`mcal.runtime.tune_allocator` allows
    it (cheap: called at the start of every run and fit, in whatever process runs it). False
    where nothing was set (not mcal's process and not asked, ``malloc_tuning`` False, not
    glibc).
    """
    if not runtime.tune_allocator():
        return False
    mallopt = _mallopt()
    if mallopt is None:
        return False
    return all([mallopt(param, value) == 1 for param, value in THRESHOLDS.items()])


__all__ = ["THRESHOLDS", "keep_freed_memory"]
