"""Process-level speed settings for a learner: glibc's allocator on Linux.

A DREDQ update at the paper's sizes allocates and frees tensors of ~80 MB many times. glibc serves
blocks that large with fresh `mmap`s, so every update page-faults ~2 GB of memory in anew and hands
it back; measured on the 2-core CPU here that is ~30 % of the update time. Keeping large blocks on
the heap (no mmap) and never trimming it makes them reuse the same pages (without it DREDQ does
~25 % fewer updates/s: benchmarks/learner.py). The price: a learner's peak memory stays reserved.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # from <malloc.h>
_DEFAULT_MMAP_MAX = 65536


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc if hasattr(libc, "mallopt") else None  # musl has no mallopt
    except OSError:
        return None


def tune_allocator(enabled: bool = True) -> bool:
    """Keep large allocations on the heap and untrimmed (True), or restore glibc's defaults
    (False). Returns whether the setting was applied (False off glibc)."""
    libc = _libc()
    if libc is None:
        return False
    if enabled:
        ok = libc.mallopt(_M_MMAP_MAX, 0) == 1 and libc.mallopt(_M_TRIM_THRESHOLD, 2**31 - 1) == 1
    else:
        ok = libc.mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX) == 1
        ok = ok and libc.mallopt(_M_TRIM_THRESHOLD, 128 * 1024) == 1
    log.debug("glibc allocator tuning %s: %s", "on" if enabled else "off", ok)
    return ok


def trim_heap() -> bool:
    """Hand the heap's free pages back to the system once (`malloc_trim`): after a one-off
    big transient — a checkpoint read or written — that the tuned allocator would otherwise
    keep for good (a restarted learner held its replay twice). False off glibc."""
    libc = _libc()
    if libc is None or not hasattr(libc, "malloc_trim"):
        return False
    return bool(libc.malloc_trim(0))
