"""Keep the memory one relaxation step frees for the next step (glibc's malloc).

A Morse-Witten step allocates its working arrays afresh: the packed Green blocks, the
inner solve's vectors, the contact table, the preconditioner. They are freed at the end
of the step. With glibc's default settings the heap is then trimmed back to the
operating system (the free top of the heap exceeds M_TRIM_THRESHOLD), and the next step
touches the same amount of fresh memory again: every page is a page fault and a page of
zeros written by the kernel: thousands of page faults and milliseconds of system CPU time
a step on large packings (docs/engine.md "Threads, memory order and the heap").

:func:`retain_freed_memory` raises the trim threshold to TRIM_THRESHOLD and fixes the
mmap threshold at MMAP_THRESHOLD (glibc's largest allowed value; fixing it also stops
glibc's own adjustment of both thresholds), so arrays up to 32 MiB come from the heap
and up to 256 MiB of freed heap stay in the process for the next step. Nothing is
computed differently: the same bits, fewer system calls. Arrays above 32 MiB (the
Green blocks of N ≳ 40 000 bubbles) are still mapped afresh each time.

The settings are process-wide: a process that ran a relaxation keeps up to 256 MiB of
freed memory it would otherwise have returned. Set the environment variable
``MWSIM_RETAIN_HEAP=0`` to leave malloc as it is. Elsewhere than on glibc (macOS,
Windows, musl) the function does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

#: mallopt parameter numbers (glibc malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: freed heap kept for reuse before glibc trims it (bytes)
TRIM_THRESHOLD = 256 << 20
#: allocations below this come from the heap, not from a fresh mapping (bytes; glibc's
#: maximum on 64-bit, HEAP_MAX_SIZE / 2)
MMAP_THRESHOLD = 32 << 20
#: environment variable that turns the tuning off when set to 0
ENV_VAR = "MWSIM_RETAIN_HEAP"

_state: dict = {"done": False, "applied": False}


def _glibc():
    """The C library as a ctypes handle when it is glibc, else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version      # glibc only
        libc.mallopt
    except (OSError, AttributeError):
        return None
    libc.mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    libc.mallopt.restype = ctypes.c_int
    return libc


def retain_freed_memory() -> bool:
    """Apply the malloc settings of the module docstring once per process.

    Returns True when they are in force (applied now or by an earlier call), False when
    they are not: ``MWSIM_RETAIN_HEAP=0``, not glibc, or mallopt refused a value."""
    if _state["done"]:
        return _state["applied"]
    _state["done"] = True
    if os.environ.get(ENV_VAR, "1").strip() == "0":
        return False
    libc = _glibc()
    if libc is None:
        return False
    ok = (libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
          and libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1)
    _state["applied"] = ok
    return ok
