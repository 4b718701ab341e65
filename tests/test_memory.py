"""Large buffers reused and given back to the system: the command line's allocator setting (one
heap for buffers up to 32 MiB, so a freed buffer is reused without new page faults) and the
release of freed pages after each frame (the writer's, and the nodes' inside a host process
whose allocator settings are not ours)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import mft_propagate.memory

# In a fresh process with the command line's setting, as the writer threads do: 40 buffers of
# 8 MB with a small block allocated after them, all freed. The heap keeps all 320 MB for
# reuse (the small block pins its top) until its free pages are released.
SCRIPT = """
import ctypes, importlib.util, resource, sys
# The module alone, without the package (whose torch import changes the allocator's state).
spec = importlib.util.spec_from_file_location("memory", sys.argv[1])
memory = importlib.util.module_from_spec(spec)
spec.loader.exec_module(memory)
way = sys.argv[2]
assert memory.reuse_large_buffers()
def rss():
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20
libc = ctypes.CDLL('libc.so.6')
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
libc.memset.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t]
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
    """(start, peak, after freeing) resident MiB of SCRIPT run `way` (keep, trim)."""
    module = Path(mft_propagate.memory.__file__)
    # glibc's allocator variables left out: Dask's Nanny (the farm tests) puts
    # MALLOC_TRIM_THRESHOLD_ into this process's environment, which would change the heap's
    # behaviour under test.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_TUNABLES"))}
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(module), way], capture_output=True, text=True, check=True, env=env).stdout.split()
    start, peak, after = (float(v) for v in out)
    assert peak - start > 300  # the buffers were really touched
    return start, peak, after


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_the_heap_keeps_freed_buffers_for_reuse():
    start, _, after = _run("keep")
    assert after - start > 300


# In a fresh process: a 24 MiB buffer touched, freed, allocated and touched again; prints the
# page faults of the second touch. 'reuse' is the command line's setting, 'map' maps every
# buffer of 1 MiB and more on its own (the setting before it).
REUSE_SCRIPT = """
import ctypes, importlib.util, resource, sys
spec = importlib.util.spec_from_file_location("memory", sys.argv[1])
memory = importlib.util.module_from_spec(spec)
spec.loader.exec_module(memory)
libc = ctypes.CDLL('libc.so.6')
if sys.argv[2] == "reuse":
    assert memory.reuse_large_buffers()
else:
    assert libc.mallopt(memory.M_MMAP_THRESHOLD, 1 << 20)
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
libc.memset.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t]
size = 24 << 20
p = libc.malloc(size)
libc.memset(p, 1, size)
libc.free(p)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
p = libc.malloc(size)
libc.memset(p, 1, size)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
@pytest.mark.parametrize("way, reused", [("reuse", True), ("map", False)])
def test_the_command_lines_setting_reuses_a_freed_buffer_without_page_faults(way: str, reused: bool):
    module = Path(mft_propagate.memory.__file__)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_TUNABLES"))}
    out = subprocess.run([sys.executable, "-c", REUSE_SCRIPT, str(module), way], capture_output=True, text=True, check=True, env=env)
    faults = int(out.stdout)
    pages = (24 << 20) // os.sysconf("SC_PAGE_SIZE")
    assert (faults < pages // 20) if reused else (faults > pages // 2), faults


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_freed_buffers_kept_in_the_heap_are_released_on_request():
    start, _, after = _run("trim")
    assert after - start < 20
