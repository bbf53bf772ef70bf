"""The engine's memory policy: freed memory stays with the process for the next step.

Each step's NLGS solve allocates and frees the same large buffers (the per-contact rows, and
under Anderson acceleration its history: 22 MB a step on the 2,000-grain sample). By default
glibc's malloc hands blocks over its mmap threshold back to the system when they are freed,
and trims the top of its heap, so that every step takes its buffers fresh from the kernel: a
page fault per 4 KB: about 5,500 a step with Anderson on that sample, whose NLGS then takes
113 ms a step instead of 90 (README). With the mmap threshold at its maximum and no trimming,
the next step reuses the same memory; the process keeps its peak size.
"""
from __future__ import annotations

import ctypes
import sys

# glibc's <malloc.h>
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
# the largest mmap threshold glibc accepts on 64 bits (its DEFAULT_MMAP_THRESHOLD_MAX)
MMAP_THRESHOLD_MAX = 32 * 1024 * 1024

_applied = None


def keep_freed_memory():
    """Set the policy once per process (glibc only: elsewhere nothing is changed). Returns True
    when it is in force."""
    global _applied
    if _applied is None:
        _applied = False
        if sys.platform.startswith("linux"):
            try:
                mallopt = ctypes.CDLL(None).mallopt
            except (OSError, AttributeError):
                mallopt = None
            if mallopt is not None:
                mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
                mallopt.restype = ctypes.c_int
                _applied = (bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX))
                            and bool(mallopt(M_TRIM_THRESHOLD, -1)))
    return _applied
