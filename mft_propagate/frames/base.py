"""The frame-source interface shared by videos and image sequences."""
from __future__ import annotations

import hashlib
from abc import abstractmethod
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..lru import LRUCache

# Decoded frames kept for random access. MFT re-reads frames up to 32 behind the current one,
# and a video decoded backwards is read in chunks from a keyframe, so the cache holds at least
# MIN_CACHED_FRAMES, more only when given a larger byte budget. The default is that minimum:
# a budget in bytes would let a long shot of small frames fill it, so memory would grow with
# the shot's length up to the budget instead of staying flat. Frames so large that the minimum
# would take more than MIN_CACHE_CEILING (48 4K frames are 1.2 GB) get as many as fit in it, at
# least FEWEST_CACHED_FRAMES: the tracker keeps its own window of frames at its working size.
DEFAULT_CACHE_BYTES = 0
MIN_CACHED_FRAMES = 48
MIN_CACHE_CEILING = 512 * 2**20
FEWEST_CACHED_FRAMES = 8
DIGEST_BYTES = 16


def frame_digest(image: np.ndarray) -> bytes:
    """A content digest of a decoded frame (BLAKE2b of its shape and pixels): what tells a
    re-rendered source from the one a cached pair or a finished output was made from."""
    image = np.ascontiguousarray(image)
    return hashlib.blake2b(repr(image.shape).encode() + image.data, digest_size=DIGEST_BYTES).digest()


def cache_capacity(height: int, width: int, cache_bytes: int) -> int:
    """Frames of (height, width, 3) uint8 that fit in cache_bytes, at least MIN_CACHED_FRAMES,
    or for large frames as many as fit in MIN_CACHE_CEILING (at least FEWEST_CACHED_FRAMES)."""
    frame_bytes = max(1, height * width * 3)
    minimum = max(FEWEST_CACHED_FRAMES, min(MIN_CACHED_FRAMES, MIN_CACHE_CEILING // frame_bytes))
    return max(minimum, cache_bytes // frame_bytes)


def select_range(numbers: list[int], frames: tuple[int, int] | None, path: Path | str) -> tuple[int, int]:
    """Positions [first, last] of the source frame numbers frames=(A, B) (inclusive) within the
    ascending `numbers`; the whole list when frames is None. UsageError when A > B or the range
    is not inside the shot."""
    if frames is None:
        return 0, len(numbers) - 1
    first, last = frames
    if first > last:
        raise UsageError(f"frame range {first}-{last} is empty; give the first frame first, e.g. {last}-{first}.")
    if first < numbers[0] or last > numbers[-1]:
        raise UsageError(
            f"frames {first}-{last} are outside {path}, which has frames {numbers[0]}-{numbers[-1]}."
        )
    lo = int(np.searchsorted(numbers, first, side="left"))
    hi = int(np.searchsorted(numbers, last, side="right")) - 1
    return lo, hi


class FrameSource(Sequence):
    """A shot as a sized, indexable sequence of (H, W, 3) uint8 RGB frames.

    Index 0 .. len - 1 runs over the selected frame range; `frame_numbers[i]` is the source's
    own number of index i (video: 0-based decode order plus the start number; sequences: the
    numbers in the file names). Frames are read lazily, kept in a small LRU cache, and each
    access returns a fresh array the caller may modify. Attributes: path, name (stem for
    output file names), height, width, fps (None when unknown), frame_numbers, files (the
    files it reads: the video, or the sequence's frames in the selected range).
    """

    path: Path
    files: list[Path]
    name: str
    height: int
    width: int
    fps: float | None
    frame_numbers: list[int]

    def __init__(self, capacity: int):
        self._cache: LRUCache[int, np.ndarray] = LRUCache(capacity)

    def __len__(self) -> int:
        return len(self.frame_numbers)

    def __getitem__(self, index: int) -> np.ndarray:
        if not isinstance(index, (int, np.integer)):
            raise TypeError(f"frame indices must be integers, not {type(index).__name__}")
        count = len(self)
        if index < 0:
            index += count
        if not 0 <= index < count:
            raise IndexError(f"frame index {index} out of range for {count} frames")
        frame = self._cache.get(int(index))
        if frame is None:
            frame = self._load(int(index))
        return frame.copy()

    def index_of(self, frame_number: int) -> int:
        """The index of a source frame number; UsageError when the shot does not have it."""
        position = int(np.searchsorted(self.frame_numbers, frame_number))
        if position == len(self.frame_numbers) or self.frame_numbers[position] != frame_number:
            raise UsageError(
                f"frame {frame_number} is not in {self.path} "
                f"(frames {self.frame_numbers[0]}-{self.frame_numbers[-1]})."
            )
        return position

    @abstractmethod
    def _load(self, index: int) -> np.ndarray:
        """Read frame `index`, store it (and any neighbours read with it) in the cache."""
