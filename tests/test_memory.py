"""Freed large buffers given back to the system: the command line's allocator setting (large
buffers mapped on their own, so freeing one returns it at once) and the nodes' release of
freed pages between frames inside a host process whose allocator settings are not ours."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import mft_propagate.memory

# In a fresh process, as the writer threads do: one 8 MB buffer freed (which, left to itself,
# raises glibc's mmap threshold past 8 MB), then 40 more with a small block allocated after
# them, all freed. Left to itself the heap keeps all 320 MB (the small block pins its top).
SCRIPT = """
import ctypes, importlib.util, resource, sys
# The module alone, without the package (whose torch import changes the allocator's state).
spec = importlib.util.spec_from_file_location("memory", sys.argv[1])
memory = importlib.util.module_from_spec(spec)
spec.loader.exec_module(memory)
way = sys.argv[2]
def rss():
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20
if way == "mallopt":
    assert memory.return_large_buffers()
libc = ctypes.CDLL('libc.so.6')
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
libc.memset.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t]
libc.free(libc.malloc(8 << 20))
start = rss()
blocks = []
for _ in range(40):
    p = libc.malloc(8 << 20)
    libc.memset(p, 1, 8 << 20)
    blocks.append(p)
pin = libc.malloc(64)
peak = rss()
for p in blocks:
    libc.free(p)
if way == "trim":
    assert memory.release_freed_memory()
print(start, peak, rss())
"""


def _run(way: str) -> tuple[float, float, float]:
    """(start, peak, after freeing) resident MiB of SCRIPT run `way` (none, mallopt, trim)."""
    module = Path(mft_propagate.memory.__file__)
    # glibc's allocator variables left out: Dask's Nanny (the farm tests) puts
    # MALLOC_TRIM_THRESHOLD_ into this process's environment, and any of them fixes the mmap
    # threshold, so that the 8 MB buffers would be mapped on their own whatever `way` does.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_TUNABLES"))}
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(module), way], capture_output=True, text=True, check=True, env=env).stdout.split()
    start, peak, after = (float(v) for v in out)
    assert peak - start > 300  # the buffers were really touched
    return start, peak, after


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_left_to_itself_the_heap_keeps_freed_buffers():
    start, _, after = _run("none")
    assert after - start > 300


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_freed_large_buffer_is_returned_to_the_system():
    start, _, after = _run("mallopt")
    assert after - start < 20


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_freed_buffers_kept_in_the_heap_are_released_on_request():
    start, _, after = _run("trim")
    assert after - start < 20
