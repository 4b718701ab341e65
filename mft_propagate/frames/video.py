"""Videos decoded lazily through PyAV (FFmpeg): H.264, HEVC, ProRes, VP9, ... in mp4, mov,
mkv, avi, 8 to 12 bit, all delivered as (H, W, 3) uint8 RGB (swscale's conversion with the
stream's own YUV matrix), turned upright as players show them when the stream carries a
rotation (its display matrix)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from ..errors import UsageError
from .base import DEFAULT_CACHE_BYTES, MIN_CACHED_FRAMES, FrameSource, cache_capacity, select_range

# Going forward, decoding on is cheaper than seeking up to this many frames ahead.
READ_AHEAD = 64
# Cache slots a backward chunk leaves alone: the frames MFT re-reads (up to 32 behind) stay.
RESERVED_FRAMES = 40


@dataclass
class VideoIndex:
    """What a packet scan learns about a video stream.

    pts: presentation timestamp of each frame position (ascending), None when the stream has
    no usable timestamps (then positions are counted in decode order from the start);
    keyframes: ascending positions where decoding can start (always includes 0).
    """

    count: int
    pts: list[int] | None
    keyframes: list[int]


def scan(container: av.container.InputContainer, stream: av.video.stream.VideoStream, path: Path) -> VideoIndex:
    """Count the frames of `stream` from its packets (fast: nothing is decoded), since the
    container's frame count is often missing (mkv, webm) or wrong. Packets before the first
    keyframe cannot be decoded and are left out."""
    timestamps: list[int | None] = []
    keys: list[int | None] = []
    try:
        for packet in container.demux(stream):
            # Empty packets flush the decoder; discarded ones fall before an edit list's start.
            if packet.size == 0 or packet.is_discard or (not keys and not packet.is_keyframe):
                continue
            timestamps.append(packet.pts)
            if packet.is_keyframe:
                keys.append(packet.pts)
    except (av.FFmpegError, OSError) as exc:
        raise UsageError(f"cannot read the packets of {path} ({exc}); the file may be truncated or damaged.") from exc
    if not timestamps:
        raise UsageError(f"{path} holds no decodable video frames.")
    if None in timestamps or len(set(timestamps)) != len(timestamps):
        return VideoIndex(len(timestamps), None, [0])
    ordered = sorted(timestamps)
    position = {pts: i for i, pts in enumerate(ordered)}
    return VideoIndex(len(ordered), ordered, sorted({0} | {position[pts] for pts in keys}))


def quarter_turns(frame: av.VideoFrame, path: Path) -> int:
    """Counter-clockwise quarter turns that show `frame` as players do (its display matrix);
    UsageError for a mirrored picture or an angle that is not a multiple of 90 degrees."""
    matrix = frame.side_data.get(av.sidedata.sidedata.Type.DISPLAYMATRIX)
    if matrix is None:
        return 0
    a, b, _, c, d = np.frombuffer(memoryview(matrix), np.int32)[:5].astype(np.int64)
    if a * d - b * c < 0:
        raise UsageError(f"{path} asks players to mirror its picture, which mft-propagate does not do; remux it without the mirror flag.")
    if frame.rotation % 90:
        raise UsageError(
            f"{path} asks players to rotate its picture by {frame.rotation} degrees, which mft-propagate does not do; "
            "remux it with a rotation of 0, 90, 180 or 270 degrees."
        )
    return frame.rotation // 90 % 4


def _open(path: Path) -> tuple[av.container.InputContainer, av.video.stream.VideoStream]:
    try:
        container = av.open(str(path))
    except (av.FFmpegError, OSError) as exc:
        raise UsageError(f"cannot open {path} as a video ({exc}); check that it is a complete video file.") from exc
    if not container.streams.video:
        container.close()
        raise UsageError(f"{path} has no video stream.")
    stream = container.streams.video[0]
    stream.thread_type = "AUTO"
    return container, stream


class VideoSource(FrameSource):
    """A video file as a FrameSource, decoded on demand.

    Frame numbers are the 0-based decode (presentation) order plus `start_number` (0 or more:
    they name the output files). Reading forward decodes on; any other access seeks to the
    keyframe at or before the frame and decodes a chunk forward, caching it, so walking
    backwards costs about one decode per frame as long as a keyframe interval fits in the
    cache. A stream's rotation is applied (quarter_turns). Decode errors, and a resolution
    that changes mid-stream, become UsageError naming the frame.
    """

    def __init__(
        self,
        path: str | Path,
        frames: tuple[int, int] | None = None,
        start_number: int = 0,
        cache_bytes: int = DEFAULT_CACHE_BYTES,
    ):
        self.path = Path(path)
        if not self.path.is_file():
            raise UsageError(f"{self.path} does not exist; pass a video file, an image sequence pattern or a folder of frames.")
        if start_number < 0:
            raise UsageError(f"--start-number {start_number} is negative; frame numbers name the output files, so give 0 or more.")
        self.files = [self.path]
        self._container, self._stream = _open(self.path)
        self._index = scan(self._container, self._stream, self.path)
        numbers = list(range(start_number, start_number + self._index.count))
        first, last = select_range(numbers, frames, self.path)
        self._offset = first
        self.frame_numbers = numbers[first : last + 1]
        self.name = self.path.stem
        rate = self._stream.average_rate
        self.fps = float(rate) if rate else None
        if self._index.pts is not None:
            self._position = {pts: i for i, pts in enumerate(self._index.pts)}
        self._frames = None  # the live decode iterator
        self._last = -1  # position of the frame it yielded last
        self._valid_from = 0  # after a seek, frames before the target keyframe are skipped
        self._turns: int | None = None  # the stream's rotation, read from its first frame
        self._size: tuple[int, int] | None = None  # (height, width) of the first frame, upright
        # Sized for real once the first decoded frame gives the true frame size.
        super().__init__(MIN_CACHED_FRAMES)
        first_frame = self._load(0)
        self.height, self.width = first_frame.shape[:2]
        self._cache.capacity = cache_capacity(self.height, self.width, cache_bytes)

    def close(self) -> None:
        """Release the file; the source cannot be read afterwards."""
        self._container.close()

    def _restart(self, keyframe: int) -> None:
        """Position the decoder so that the next frames start at or before `keyframe`."""
        if self._index.pts is None:
            self._container.close()
            self._container, self._stream = _open(self.path)
        else:
            self._container.seek(self._index.pts[keyframe], stream=self._stream, backward=True)
        self._frames = self._container.decode(self._stream)
        self._last = -1
        self._valid_from = keyframe if self._index.pts is not None else 0

    def _decode_until(self, target: int, keep_from: int) -> np.ndarray | None:
        """Decode on to position `target`; frames from `keep_from` on that lie in the selected
        range are cached. None when the decoder passed the target without producing it."""
        end = self._offset + len(self.frame_numbers)
        while True:
            try:
                frame = next(self._frames, None)
            except (av.FFmpegError, OSError) as exc:
                self._frames = None
                raise UsageError(
                    f"cannot decode frame {self._number(target)} of {self.path} ({exc}); the file may be damaged."
                ) from exc
            if frame is None:
                self._frames = None
                return None
            if self._index.pts is None:
                position = self._last + 1
            else:
                position = self._position.get(frame.pts, -1)
                if position < self._valid_from:
                    continue
            self._last = position
            if position >= keep_from and self._offset <= position < end:
                rgb = self._upright(frame, position)
                self._cache.put(position - self._offset, rgb)
                if position == target:
                    return rgb
            if position >= target:
                return None

    def _upright(self, frame: av.VideoFrame, position: int) -> np.ndarray:
        """The frame as RGB, turned as players show it, checked to have the first frame's size."""
        if self._turns is None:
            self._turns = quarter_turns(frame, self.path)
        rgb = frame.to_ndarray(format="rgb24")
        if self._turns:
            rgb = np.ascontiguousarray(np.rot90(rgb, self._turns))
        if self._size is None:
            self._size = rgb.shape[:2]
        elif rgb.shape[:2] != self._size:
            raise UsageError(
                f"frame {self._number(position)} of {self.path} is {rgb.shape[1]}x{rgb.shape[0]} but the video starts at "
                f"{self._size[1]}x{self._size[0]}: its resolution changes mid-stream; split it where it changes and track each part."
            )
        return rgb

    def _number(self, position: int) -> int:
        return self.frame_numbers[0] + position - self._offset

    def _load(self, index: int) -> np.ndarray:
        target = index + self._offset
        if self._frames is not None and self._last < target <= self._last + READ_AHEAD:
            frame = self._decode_until(target, keep_from=self._last + 1)
            if frame is not None:
                return frame
        keyframes = self._index.keyframes
        nearest = keyframes[int(np.searchsorted(keyframes, target, side="right")) - 1]
        # A small cache (large frames) keeps half of itself for the frames re-read behind.
        keep = max(1, self._cache.capacity - min(RESERVED_FRAMES, self._cache.capacity // 2))
        # The decoder may land past a keyframe that the container indexes badly; then start over.
        for keyframe in dict.fromkeys((nearest, 0)):
            self._restart(keyframe)
            frame = self._decode_until(target, keep_from=max(keyframe, target - keep + 1))
            if frame is not None:
                return frame
        raise UsageError(
            f"cannot decode frame {self._number(target)} of {self.path}: the video ends before it or it is damaged."
        )
