"""Keep freed heap memory in the process, so training does not page-fault its buffers in again.

A gradient step allocates and frees tens of MB of tensors (the autograd graph of a batch).
glibc returns large freed blocks to the system (``munmap``, heap trimming), so the next step
touches fresh pages: about 14,000 page faults and ~18 ms of a 150 ms step on the simple
layout. Raising glibc's mmap and trim thresholds keeps those blocks for reuse. It changes no
arithmetic; the cost is that the process keeps its peak heap size.
"""

from __future__ import annotations

import ctypes
import ctypes.util

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: Largest block glibc may serve from the heap (its mmap threshold cap is 32 MB by default).
_KEEP_BYTES = 1 << 30


def retain_freed_memory() -> bool:
    """Ask glibc to keep freed memory (process-wide); True if it did, False off glibc.

    Call it once before training (``benchmarks/bench_train.py`` does). It affects every
    allocation of the process, not only QMIX's.
    """
    path = ctypes.util.find_library("c")
    if path is None:
        return False
    try:
        libc = ctypes.CDLL(path)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _KEEP_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, 2 * _KEEP_BYTES))
