"""The shot as the tracker sees it: frames resized to the grid the backend estimates on, read
safely from several threads, with the content digest of every source frame."""
from __future__ import annotations

import hashlib
import threading
import time
from typing import TYPE_CHECKING, Sequence

import cv2
import numpy as np

from ..errors import UsageError
from ..frames import FrameSource
from ..frames.base import frame_digest
from ..lru import LRUCache

if TYPE_CHECKING:  # config imports this module
    from .config import TrackConfig

# Frames smaller than this on either side (after --scale) give optical flow nothing to work on,
# and OpenCV's DIS fails or crashes on them.
MIN_ESTIMATION_SIDE = 16


def estimation_size(source: FrameSource, scale: float, working_side: int | None = None) -> tuple[int, int]:
    """(height, width) the frames of `source` are tracked at: the source size times `scale`
    (--scale), shrunk further so that the longer side is at most `working_side` (the
    backend's working grid, already lowered by --scale; None: no cap). UsageError for a scale
    outside (0, 1] or a size too small to estimate flow on."""
    if not scale > 0 or scale > 1:
        raise UsageError(f"--scale {scale} must be in (0, 1]; 1 estimates at the source resolution.")
    factor = scale if working_side is None else min(scale, working_side / max(source.height, source.width))
    height, width = max(1, round(source.height * factor)), max(1, round(source.width * factor))
    if min(height, width) < MIN_ESTIMATION_SIDE and factor < scale:
        raise UsageError(
            f"the frames of {source.path} are {source.width}x{source.height}, which the working grid (longest side "
            f"{working_side}) shrinks to {width}x{height}, too thin for optical flow: crop or pad them, or raise the backend's max_side."
        )
    if min(height, width) < MIN_ESTIMATION_SIDE:
        shrunk = f", at --scale {scale} {width}x{height}," if scale != 1 else ""
        raise UsageError(
            f"the frames of {source.path} are {source.width}x{source.height}{shrunk} too small to track: optical flow needs "
            f"at least {MIN_ESTIMATION_SIDE} pixels a side, so use a larger --scale or larger frames."
        )
    return height, width


class ScaledFrames(Sequence[np.ndarray]):
    """A frame source resized for tracking (estimation_size), safe to read from several threads.

    Keeps the most recently read `capacity` frames, which covers MFT's window of lefts, so the
    chaining thread finds the frames the estimation thread has just decoded. digest(i) is the
    content digest of source frame i (at the source resolution), taken when it is first decoded.
    """

    def __init__(self, source: FrameSource, scale: float, working_side: int | None = None, capacity: int = 40):
        self.source = source
        self.height, self.width = estimation_size(source, scale, working_side)
        self.decode_seconds = 0.0
        self._frames: LRUCache[int, np.ndarray] = LRUCache(capacity)
        self._digests: dict[int, bytes] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, index: int) -> np.ndarray:  # type: ignore[override]
        with self._lock:
            cached = self._frames.get(index)
            if cached is not None:
                return cached
            start = time.perf_counter()
            image = self.source[index]
            if index not in self._digests:
                self._digests[index] = frame_digest(image)
            if (self.height, self.width) != image.shape[:2]:
                image = cv2.resize(image, (self.width, self.height), interpolation=cv2.INTER_AREA)
            self.decode_seconds += time.perf_counter() - start
            self._frames.put(index, image)
            return image

    def digest(self, index: int) -> bytes:
        """The content digest (frames.base.frame_digest) of source frame `index`."""
        with self._lock:
            known = self._digests.get(index)
        if known is None:
            self[index]
            known = self._digests[index]
        return known


def shot_frames(source: FrameSource, config: TrackConfig) -> ScaledFrames:
    """The frames of `source` on the grid the tracker of `config` works on:
    --scale, and the working grid of its backends (TrackerSpec.working_side)."""
    return ScaledFrames(source, config.scale, config.tracker_spec().working_side())


class ContentDigests:
    """For each tracked frame, a digest of the decoded frames its result depends on: the
    frames from the reference through it (MFT's lefts always lie between the two)."""

    def __init__(self, frames: ScaledFrames, reference: int):
        self.frames = frames
        self.reference = reference
        self._chained: dict[int, bytes] = {}

    def __call__(self, index: int) -> str:
        if self.reference not in self._chained:
            self._chained[self.reference] = self._link(b"", self.reference)
        step = 1 if index > self.reference else -1
        known = index
        while known not in self._chained:
            known -= step
        while known != index:
            known += step
            self._chained[known] = self._link(self._chained[known - step], known)
        return self._chained[index].hex()

    def _link(self, previous: bytes, index: int) -> bytes:
        return hashlib.blake2b(previous + self.frames.digest(index), digest_size=16).digest()


def frame_index(source: FrameSource, frame_number: int, what: str) -> int:
    """The position in `source` of a source frame number; UsageError naming `what` (e.g.
    '--ref') when the shot does not hold it."""
    numbers = list(source.frame_numbers)
    if frame_number not in numbers:
        raise UsageError(
            f"{what} {frame_number} is outside the shot, whose frames are {numbers[0]}-{numbers[-1]}; choose a frame in that range."
        )
    return numbers.index(frame_number)
