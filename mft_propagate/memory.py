"""Large freed buffers given back to the system, so that resident memory stays flat.

Writing a 4K frame allocates and frees planes of 16 to 66 MB in two writer threads. glibc's
allocator raises its mmap threshold after such frees (up to 32 MB) and keeps later buffers in
per-thread heaps it seldom returns, so a long 4K run climbs (1.2 GB more over 150 frames
than over 30, measured). Serving every buffer of LARGE_BUFFER bytes and more from its own
mapping, unmapped when freed, keeps it flat at the cost of a page-fault pass per buffer.
The command line does this for its own process; a host application (ComfyUI) decides for
its own, e.g. with the environment variable MALLOC_MMAP_THRESHOLD_=1048576.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter
LARGE_BUFFER = 1 << 20


def return_large_buffers() -> bool:
    """Ask glibc to map buffers of LARGE_BUFFER bytes and more on their own (mallopt); whether
    it took effect (False on other C libraries and platforms, where nothing changes)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return False
    mallopt = getattr(libc, "mallopt", None)
    return bool(mallopt is not None and mallopt(M_MMAP_THRESHOLD, LARGE_BUFFER))
