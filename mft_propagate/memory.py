"""Large freed buffers given back to the system, so that resident memory stays flat.

Writing a 4K frame allocates and frees planes of 16 to 66 MB in two writer threads. glibc's
allocator raises its mmap threshold after such frees (up to 32 MB) and keeps later buffers in
per-thread heaps it seldom returns, so a long 4K run climbs (1.2 GB more over 150 frames
than over 30, measured). Serving every buffer of LARGE_BUFFER bytes and more from its own
mapping, unmapped when freed, keeps it flat at the cost of a page-fault pass per buffer.
The command line does this for its own process. Inside a host application (ComfyUI), whose
allocator settings are the host's to choose, the nodes instead give the freed pages back
after each frame (release_freed_memory): memory stays as flat, and nothing of the host's
changes.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys

M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter
LARGE_BUFFER = 1 << 20


def return_large_buffers() -> bool:
    """Ask glibc to map buffers of LARGE_BUFFER bytes and more on their own (mallopt); whether
    it took effect (False on other C libraries and platforms, where nothing changes)."""
    mallopt = getattr(_libc(), "mallopt", None)
    return bool(mallopt is not None and mallopt(M_MMAP_THRESHOLD, LARGE_BUFFER))


def release_freed_memory() -> bool:
    """Give the pages of every freed buffer back to the system now (glibc's malloc_trim(0),
    which also releases whole free pages inside the heaps, of every thread's arena); whether
    any were (False on other C libraries and platforms)."""
    malloc_trim = getattr(_libc(), "malloc_trim", None)
    return bool(malloc_trim is not None and malloc_trim(0))


@functools.cache
def _libc() -> ctypes.CDLL | None:
    """glibc, or None where the platform is not Linux or it cannot be loaded."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
