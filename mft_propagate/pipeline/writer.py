"""Results brought to the source grid and written as EXRs on a small pool of threads, or kept
when --resume finds them finished."""
from __future__ import annotations

import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Callable, Iterator

from ..errors import UsageError
from ..frames import FrameSource
from ..output.exr import frame_path, read_header, write_frame
from ..output.frame import FlowFrame, FrameInfo
from ..types import PairFlow


class FrameWriter:
    """Writes each frame's result on a pool of `workers` threads (0: in the calling thread),
    at most 2 * workers + 1 frames waiting.

    A result arrives on the tracking grid; the writer brings it (and its STMap, inverted on
    that grid) to the source grid, so a waiting frame costs little memory at any resolution
    and only the `workers` frames being written are at full size. `digests(index)` is the
    content digest of the frames a result depends on (pipeline.frames.ContentDigests).
    occluded_sum adds up, over the frames other than the reference, the share of reference
    pixels hidden there, measured on the tracking grid. seconds / cpu_seconds: the writers'
    wall and CPU time (resampling, STMap, compression and the write itself).
    """

    def __init__(
        self,
        out_dir: Path,
        source: FrameSource,
        info: FrameInfo,
        digests: Callable[[int], str],
        workers: int,
        compression: str = "zip",
        resume: bool = False,
    ):
        self.out_dir = out_dir
        self.source = source
        self.info = info
        self.digests = digests
        self.compression = compression
        self.resume = resume
        self.pool = ThreadPoolExecutor(workers, thread_name_prefix="mft-writer") if workers else None
        self.limit = 2 * workers + 1
        self.pending: list[Future] = []
        self.done = 0
        self.skipped = 0
        self.occluded_sum = 0.0
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self._lock = threading.Lock()

    def _write(self, result: PairFlow, info: FrameInfo) -> None:
        start, cpu = time.perf_counter(), time.thread_time()
        path = frame_path(self.out_dir, self.source.name, info.frame)
        kept = self.resume and self._finished(path, info)
        if not kept:
            frame = FlowFrame.from_result(result, info, (self.source.height, self.source.width))
            write_frame(path, frame, compression=self.compression)
        occluded = float((result.occlusion > self.info.occlusion_threshold).float().mean())
        with self._lock:
            self.seconds += time.perf_counter() - start
            self.cpu_seconds += time.thread_time() - cpu
            self.skipped += kept
            if info.frame != self.info.reference_frame:
                self.occluded_sum += occluded

    def _finished(self, path: Path, info: FrameInfo) -> bool:
        """Whether the file at `path` is complete, of the source's size and written with
        `info`'s settings (this version's among them) from the same frames (by an earlier,
        interrupted run of this job), so it need not be written again; its header tells, its
        pixels need not be read."""
        if not path.is_file():
            return False
        try:
            found, size = read_header(path)
        except UsageError:
            return False
        return size == (self.source.height, self.source.width) and found == info

    def submit(self, index: int, result: PairFlow) -> None:
        """Queues one frame (in tracking order), first waiting while `limit` frames are in flight."""
        info = replace(self.info, frame=int(self.source.frame_numbers[index]), content_digest=self.digests(index))
        if self.pool is None:
            self._write(result, info)
            self.pending.append(_finished())
            return
        if len(self.pending) >= self.limit:
            self.pending[0].exception()  # waits for the oldest; collect() pops it and re-raises
        self.pending.append(self.pool.submit(self._write, result, info))

    def collect(self, wait: bool = False) -> Iterator[None]:
        """Yields once per frame finished since the last call; re-raises a writer's error."""
        while self.pending and (wait or self.pending[0].done()):
            self.pending.pop(0).result()
            self.done += 1
            yield None

    def shutdown(self) -> None:
        if self.pool is not None:
            for future in self.pending:
                future.cancel()
            self.pool.shutdown(wait=True)


def _finished() -> Future:
    future: Future = Future()
    future.set_result(None)
    return future
