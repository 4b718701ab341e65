"""A quick-look H.264 movie of the warped edit, written through PyAV."""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from ..errors import UsageError
from ..output.atomic import AtomicFile


class PreviewWriter:
    """Encodes (H, W, 3) uint8 RGB frames to an H.264 MP4 (yuv420p, so any player shows it).

    The movie is written under a temporary name in the same folder (output.atomic) and renamed by `close()`;
    an interrupted run leaves no file that looks complete. yuv420p needs even sizes, so an odd
    last row / column is repeated. Use as a context manager; an exception discards the file.
    """

    def __init__(self, path: Path | str, width: int, height: int, fps: float | Fraction | None = None, crf: int = 20):
        self.path = Path(path)
        self._file = AtomicFile(self.path)
        self._size = (height, width)
        rate = Fraction(fps).limit_denominator(1001) if fps else Fraction(25)
        try:
            self._container = av.open(str(self._file.temporary), mode="w", format="mp4")
        except OSError as exc:
            raise UsageError(f"cannot write the preview {self.path}: {exc.strerror or exc}; check the folder.") from None
        self._stream = self._container.add_stream("libx264", rate=rate)
        self._stream.width = width + width % 2
        self._stream.height = height + height % 2
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": str(crf), "preset": "veryfast"}

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame: (H, W, 3) uint8 RGB of the size given at construction."""
        if rgb.shape != (*self._size, 3) or rgb.dtype != np.uint8:
            raise ValueError(f"preview frame must be {(*self._size, 3)} uint8, got {rgb.shape} {rgb.dtype}")
        pad = ((0, self._size[0] % 2), (0, self._size[1] % 2), (0, 0))
        frame = av.VideoFrame.from_ndarray(np.pad(rgb, pad, mode="edge"), format="rgb24")
        self._container.mux(self._stream.encode(frame))

    def close(self) -> Path:
        """Flush the encoder and move the finished movie into place; returns its path."""
        try:
            self._container.mux(self._stream.encode(None))
            self._container.close()
        except OSError as exc:
            self._file.discard()
            raise UsageError(f"cannot write the preview {self.path}: {exc.strerror or exc}; check free disk space.") from None
        return self._file.commit()

    def discard(self) -> None:
        """Abandon the movie: nothing is left at `path` or under the temporary name."""
        self._container.close()
        self._file.discard()

    def __enter__(self) -> "PreviewWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.discard()
