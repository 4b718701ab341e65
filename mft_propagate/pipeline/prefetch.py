"""Pairs estimated ahead of the tracker, in MFT's own schedule order, so that estimation
overlaps chaining and writing."""
from __future__ import annotations

import queue
import threading
import time
from typing import Iterator, Sequence

import numpy as np

from ..types import Estimator, PairFlow


class _Stop(Exception):
    """Raised in the estimation thread when the run is abandoned."""


class PairPrefetcher:
    """Evaluates MFT's pairs in `plan` order, ahead of the tracker in a background thread
    (`threaded`) or on demand in the tracker's thread.

    `plan` is MFT's schedule: each tracked frame with its lefts in candidate order. At most
    `depth` frames' pairs wait ready. It serves the tracker through the PairEstimator protocol;
    the images the tracker passes are the same frames, so only their keys are used.
    estimate_seconds is the estimator's own time, wait_seconds the time the tracker waited.
    """

    def __init__(
        self,
        estimator: Estimator,
        frames: Sequence[np.ndarray],
        plan: list[tuple[int, list[int]]],
        threaded: bool = True,
        depth: int = 2,
    ):
        self.estimator = estimator
        self.frames = frames
        self.plan = plan
        self.threaded = threaded
        self.estimate_seconds = 0.0
        self.wait_seconds = 0.0
        self._depth = depth
        self._ready: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._steps: Iterator[tuple[int, list[int], list[PairFlow]]] = iter(())
        if hasattr(estimator, "refine"):  # runs in the tracker's thread, on the estimator itself
            self.refine = estimator.refine

    def reset(self) -> None:
        self.close()
        self._stop.clear()
        self._steps = self._evaluate()
        if self.threaded:
            self._ready = queue.Queue(maxsize=self._depth)
            self._thread = threading.Thread(target=self._work, name="mft-estimation", daemon=True)
            self._thread.start()

    def _evaluate(self) -> Iterator[tuple[int, list[int], list[PairFlow]]]:
        if hasattr(self.estimator, "reset"):
            self.estimator.reset()
        for target, lefts in self.plan:
            if not lefts:  # the reference itself: its identity needs no estimate
                continue
            sources = [(left, self.frames[left]) for left in lefts]
            image = self.frames[target]
            start = time.perf_counter()
            if hasattr(self.estimator, "pairs"):
                flows = self.estimator.pairs(sources, (target, image))
            else:
                flows = [self.estimator(source, image) for _, source in sources]
            self.estimate_seconds += time.perf_counter() - start
            yield target, lefts, flows

    def _put(self, item) -> None:
        while not self._stop.is_set():
            try:
                self._ready.put(item, timeout=0.1)
                return
            except queue.Full:
                continue
        raise _Stop

    def _work(self) -> None:
        try:
            for step in self._steps:
                self._put(step)
        except _Stop:
            return
        except BaseException as exc:  # handed to the tracker's thread, which re-raises it
            try:
                self._put(exc)
            except _Stop:
                return

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]:
        start = time.perf_counter()
        item = self._ready.get() if self.threaded else next(self._steps)
        self.wait_seconds += time.perf_counter() - start
        if isinstance(item, BaseException):
            raise item
        planned_target, planned_lefts, flows = item
        asked = [key for key, _ in sources]
        if planned_target != target[0] or planned_lefts != asked:
            raise RuntimeError(f"tracker asked for pairs {asked} -> {target[0]}, plan had {planned_lefts} -> {planned_target}")
        return flows

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        return self.estimator(source, target)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
