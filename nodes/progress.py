"""Progress and cancellation the ComfyUI way when running inside ComfyUI, silent otherwise."""
from __future__ import annotations


class Progress:
    """The `progress(done, total)` callback of a long node run, as the library's long jobs take it.

    Inside ComfyUI each report advances `comfy.utils.ProgressBar` (the bar on the node) and
    honours the user's Cancel (`comfy.model_management.throw_exception_if_processing_interrupted`);
    outside ComfyUI (tests, scripts) it does nothing. `total` is the bar's length.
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
        if self._check is not None:
            self._check()
        if self._bar is not None:
            self._bar.update(done - self._done)  # ComfyUI's bar counts increments
        self._done = done
