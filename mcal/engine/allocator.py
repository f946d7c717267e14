"""Keep glibc from returning the engine's chunk-sized work arrays to the OS after each chunk.

The engine allocates and frees arrays of about 0.8 MB per chunk. glibc serves allocations above
its mmap threshold (128 kB at start) with fresh ``mmap`` pages and trims the heap top on free,
so every chunk pays page faults for memory it just released; measured here, two live 0.8 MB
arrays cost 45 ns per sample instead of 9. Raising the mmap threshold to 32 MB and the trim
threshold to 64 MB lets freed chunks be reused. Memory use stays bounded by the chunk size (at
most 64 MB more is kept for reuse). On other C libraries this does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3


@functools.cache
def tune_allocator() -> bool:
    """Set the glibc thresholds once per process; True if it took effect."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024) == 1
    return bool(mallopt(M_TRIM_THRESHOLD, 64 * 1024 * 1024) == 1 and ok)
