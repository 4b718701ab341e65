"""Large buffers reused within a frame and given back after it, so that resident memory stays
flat without paying a page fault for every buffer.

Writing a 4K frame allocates and frees planes of 16 to 133 MB in two writer threads, and
tracking allocates frames and fields of several MB. Left to itself, glibc's allocator keeps
them in per-thread heaps it seldom returns, so a long 4K run climbs (1.2 GB more over 150
frames than over 30, measured). The command line therefore
    - serves every buffer up to 32 MiB (glibc's largest mmap threshold: a 4K float plane is
      just under it) from one heap, where a freed plane is reused by the next allocation of its
      size instead of being mapped and faulted in again (reuse_large_buffers), and
    - gives that heap's free pages back after every written frame (release_freed_memory,
      called by the writer).
On a 300-frame 4K pan this runs 0.83 frames/s instead of 0.56 (2.36 CPU-s a frame instead of
3.52) at a peak of 2091 MiB after 30 frames and 2418 after 300; mapping every buffer of 1 MiB
and more on its own, as before, peaked at 1954 and 2204 (README, "Production resolutions").
Inside a host application (ComfyUI), whose allocator settings are the host's to choose, only
the release after each frame happens: memory stays as flat, and nothing of the host's changes.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys

# glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8
HEAP_BUFFERS = 32 << 20  # the largest mmap threshold glibc accepts on 64-bit systems
# Free memory at the top of the heap that may stay there between two releases.
TRIM_THRESHOLD = 256 << 20


def reuse_large_buffers() -> bool:
    """Ask glibc to serve buffers of up to HEAP_BUFFERS bytes from one heap (mallopt), so that a
    freed buffer is reused; whether it took effect (False on other C libraries and platforms,
    where nothing changes). Call it before other threads start: they would make heaps of
    their own."""
    mallopt = getattr(_libc(), "mallopt", None)
    if mallopt is None:
        return False
    return all([mallopt(M_ARENA_MAX, 1), mallopt(M_MMAP_THRESHOLD, HEAP_BUFFERS), mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)])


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
