"""Progress and cancellation the ComfyUI way when running inside ComfyUI, silent otherwise."""
from __future__ import annotations

from mft_propagate.memory import release_freed_memory


class Progress:
    """The `progress(done, total)` callback of a long node run, as the library's long jobs take it.

    Inside ComfyUI each report advances `comfy.utils.ProgressBar` (the bar on the node) and
    honours the user's Cancel (`comfy.model_management.throw_exception_if_processing_interrupted`);
    outside ComfyUI (tests, scripts) it reports nothing. `total` is the bar's length.

    Each report also gives the memory freed since the last one back to the system: the
    host's allocator (glibc's, whose settings are ComfyUI's, not ours to change) otherwise
    keeps freed frame-sized buffers in its heaps, and a long 720p shot's memory creeps up
    although nothing is kept (mft_propagate/memory.py).
    """

    def __init__(self, total: int):
        self._done = 0
        try:
            from comfy.utils import ProgressBar
        except ImportError:
            self._bar = None
        else:
            self._bar = ProgressBar(total)
        try:
            from comfy.model_management import throw_exception_if_processing_interrupted
        except ImportError:
            self._check = None
        else:
            self._check = throw_exception_if_processing_interrupted

    def __call__(self, done: int, total: int) -> None:
        """`done` of `total` steps done; raises ComfyUI's interruption if the user cancelled."""
        release_freed_memory()
        if self._check is not None:
            self._check()
        if self._bar is not None:
            self._bar.update(done - self._done)  # ComfyUI's bar counts increments
        self._done = done
