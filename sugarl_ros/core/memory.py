"""Process memory policy for CPU learning (pure: no rclpy, no torch).

One SUGARL-DrQ update at batch 256 allocates and frees about 1-2 GB of activations and gradients.
glibc serves every block above its mmap threshold with a fresh `mmap` and unmaps it when freed, so
each update page-faults (and the kernel zeroes) all of that memory again: on the 2-core dev machine
about a quarter of an update's time (`bench/update.py` prints both). `retain_freed_memory` makes
glibc serve large blocks from the heap and never trim it, so the next update reuses the same pages.
The price: the process's resident memory stays at its peak instead of shrinking between updates.
"""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1   # glibc mallopt parameters (malloc.h)
M_MMAP_MAX = -4
_NEVER_TRIM = 2**31 - 1


def retain_freed_memory() -> bool:
    """Keep freed memory in the process for reuse (glibc: no mmap for large blocks, no trimming).

    Returns True when it took effect, False where the C library is not glibc (nothing changes there).
    Call it once, before the big allocations (replay, agent); it applies to the whole process.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, _NEVER_TRIM))

