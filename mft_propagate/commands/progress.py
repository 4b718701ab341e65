"""The progress every long command shows on stderr (frames/s and ETA): a tqdm bar on a
terminal, plain lines in a log (a farm task's output), where a bar's carriage returns
would pile up into one endless line."""
from __future__ import annotations

import sys
import time
from typing import TextIO

# In a log, one line each time another this many percent are done.
LOG_STEP_PERCENT = 5


class FrameProgress:
    """The `progress(done, total)` callback every long job of the library takes.

    The bar appears on the first report, when the total is known, and is closed when the
    `with` block ends, also on an error, so an error sentence starts on a line of its own.
    """

    def __init__(self, desc: str, unit: str = "frame", total: int | None = None, stream: TextIO | None = None):
        self.desc, self.unit, self.total = desc, unit, total
        self.stream = stream or sys.stderr
        self.done = 0
        self._bar = None
        self._start = time.monotonic()
        self._logged = -1  # the last LOG_STEP_PERCENT step written as a line

    def __call__(self, done: int, total: int) -> None:
        self.done, self.total = done, total
        if not self.stream.isatty():
            self._log_line()
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit=self.unit, desc=self.desc, file=self.stream, dynamic_ncols=True)
        self._bar.update(done - self._bar.n)

    def _log_line(self) -> None:
        percent = 100 * self.done // max(1, self.total)
        reached = percent // LOG_STEP_PERCENT
        if reached == self._logged:
            return
        self._logged = reached
        elapsed = time.monotonic() - self._start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        remaining = (self.total - self.done) / rate if rate > 0 else 0.0
        print(
            f"{self.desc}: {self.done}/{self.total} {self.unit}s ({percent}%), {rate:.2f} {self.unit}s/s, "
            f"{elapsed:.0f} s elapsed, about {remaining:.0f} s left",
            file=self.stream,
            flush=True,
        )

    def __enter__(self) -> "FrameProgress":
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.close()
