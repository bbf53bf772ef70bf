"""The engine's memory policy: freed memory stays with the process for the next step.

Each step's NLGS solve allocates and frees the same large buffers (the per-contact rows, and
under Anderson acceleration its history: 22 MB a step on the 2,000-grain sample). By default
glibc's malloc hands blocks over its mmap threshold back to the system when they are freed,
and trims the top of its heap, so that every step takes its buffers fresh from the kernel: a
page fault per 4 KB: about 5,500 a step with Anderson on that sample, whose NLGS then takes
113 ms a step instead of 90 (README). With large blocks taken from the heap instead of mapped
one by one, and the heap never trimmed, the next step reuses the same memory; the process keeps
its peak size. (glibc still maps memory when the heap cannot grow.)
"""
from __future__ import annotations

import ctypes
import sys

# glibc's <malloc.h>
M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4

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
                # no block of its own mapping (an mmap threshold cannot exceed 32 MB, less
                # than the rows of a 27,000-grain sample), no trimming of the heap
                _applied = bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, -1))
    return _applied
