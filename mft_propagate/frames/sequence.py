"""Image sequences read through OpenImageIO: `shot.%04d.exr`, `shot.####.png`, a folder of
frames, or one frame of a numbered sequence (which stands for all of it)."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..errors import UsageError, one_line
from ..integrity import incompleteness
from .base import DEFAULT_CACHE_BYTES, FrameSource, cache_capacity, select_range
from .display import rgb_channels, to_display_rgb

IMAGE_EXTENSIONS = {".exr", ".png", ".jpg", ".jpeg", ".tif", ".tiff", ".dpx", ".cin", ".tga", ".bmp", ".hdr"}
PRINTF = re.compile(r"%(\d*)d")
HASHES = re.compile(r"#+")
# A numbered frame: the last run of digits right before the extension.
NUMBERED = re.compile(r"^(.*\D)?(\d+)(\.[A-Za-z][A-Za-z0-9]*)$")
FLOAT_TYPES = (oiio.BASETYPE.HALF, oiio.BASETYPE.FLOAT, oiio.BASETYPE.DOUBLE)


def is_pattern(path: str) -> bool:
    """Whether a path names a sequence by pattern (printf %d or #### in the file name)."""
    name = Path(path).name
    return bool(PRINTF.search(name) or "#" in name)


@dataclass
class SequenceFiles:
    """The files of one sequence, ascending by frame number; `pattern` names it for messages
    and `prefix` is the file name before the frame number."""

    pattern: str
    prefix: str
    files: list[Path]
    numbers: list[int]


def _collect(directory: Path, prefix: str, padding: int | None, suffix: str, pattern: str) -> SequenceFiles:
    if not directory.is_dir():
        raise UsageError(f"the folder of {pattern} does not exist; check the path.")
    matcher = re.compile(re.escape(prefix) + r"(\d+)" + re.escape(suffix) + "$")
    found: dict[int, Path] = {}
    for entry in directory.iterdir():
        match = matcher.match(entry.name)
        if match is None or entry.is_dir():
            continue
        if not entry.exists():
            raise UsageError(f"{entry} is a link to a file that does not exist; restore the frame or remove the link.")
        digits = match.group(1)
        if padding is not None and not (len(digits) == padding or (len(digits) > padding and digits[0] != "0")):
            continue
        number = int(digits)
        if number in found:
            raise UsageError(
                f"{found[number].name} and {entry.name} both hold frame {number} of {pattern}; remove one."
            )
        found[number] = entry
    if not found:
        raise UsageError(f"no files match {pattern}; check the name and the frame-number padding.")
    numbers = sorted(found)
    return SequenceFiles(pattern, prefix, [found[n] for n in numbers], numbers)


def find_sequence(path: str | Path) -> SequenceFiles:
    """The files a sequence argument names.

    Accepted: `dir/shot.%04d.exr` (printf, %d for unpadded), `dir/shot.####.png` (one # per
    digit), a folder holding exactly one numbered sequence, or one numbered frame file (its
    siblings with the same prefix and extension, any padding). UsageError otherwise.
    """
    path = Path(path)
    name = path.name
    if "%" in name or "#" in name:
        printf = list(PRINTF.finditer(name))
        hashes = list(HASHES.finditer(name))
        if len(printf) + len(hashes) != 1 or name.count("%") != len(printf):
            raise UsageError(
                f"'{path}' is not a valid sequence pattern; use one frame-number field, e.g. shot.%04d.exr or shot.####.exr."
            )
        field = (printf or hashes)[0]
        if printf:
            padding = int(field.group(1)) if field.group(1) else None
        else:
            padding = len(field.group(0))
        return _collect(path.parent, name[: field.start()], padding, name[field.end():], str(path))
    if path.is_dir():
        groups: dict[tuple[str, str], int] = {}
        for entry in path.iterdir():
            match = NUMBERED.match(entry.name)
            if entry.name.startswith(".") or match is None or match.group(3).lower() not in IMAGE_EXTENSIONS or entry.is_dir():
                continue
            key = (match.group(1) or "", match.group(3))
            groups[key] = groups.get(key, 0) + 1
        if not groups:
            raise UsageError(f"the folder {path} holds no numbered image frames (e.g. shot.0001.exr).")
        if len(groups) > 1:
            names = ", ".join(f"{p}####{s}" for p, s in sorted(groups))
            raise UsageError(
                f"the folder {path} holds several sequences ({names}); pass one as a pattern, e.g. {path}/shot.%04d.exr."
            )
        (prefix, suffix), = groups
        return _collect(path, prefix, None, suffix, str(path / f"{prefix}%d{suffix}"))
    if not path.exists():
        raise UsageError(f"{path} does not exist; pass a video file, an image sequence pattern or a folder of frames.")
    match = NUMBERED.match(name)
    if match is None:
        raise UsageError(
            f"{path} is a single image without a frame number; pass a video, a pattern like shot.%04d.exr or a folder of frames."
        )
    prefix, suffix = match.group(1) or "", match.group(3)
    return _collect(path.parent, prefix, None, suffix, str(path.parent / f"{prefix}%d{suffix}"))


def _open(file: Path) -> oiio.ImageInput:
    image = oiio.ImageInput.open(str(file))
    if image is None:
        raise UsageError(f"cannot read {file} ({one_line(oiio.geterror(), 'unknown format')}); replace or remove it.")
    return image


def _read_pixels(file: Path) -> tuple[np.ndarray, oiio.ImageSpec]:
    """(pixels (h, w, C) float32 of the data window, integer files normalised to [0, 1], spec).
    A truncated file is refused before its decoder sees it (libpng would print its own complaints)."""
    try:
        reason = incompleteness(file)
    except OSError as exc:
        raise UsageError(f"cannot read {file} ({exc.strerror or exc}); replace or remove it.") from None
    if reason is not None:
        raise UsageError(f"cannot read {file}: the file is truncated ({reason}); replace it with the complete frame.")
    image = _open(file)
    try:
        spec = image.spec()
        pixels = image.read_image(0, 0, 0, spec.nchannels, "float")
        if pixels is None:
            raise UsageError(f"cannot read the pixels of {file} ({one_line(image.geterror())}); it may be damaged.")
    finally:
        image.close()
    return np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels), spec


def _display_window(pixels: np.ndarray, spec: oiio.ImageSpec) -> np.ndarray:
    """Data-window pixels (h, w, C) placed in the display window: data outside it cropped, missing data black."""
    if (spec.x, spec.y, spec.width, spec.height) == (spec.full_x, spec.full_y, spec.full_width, spec.full_height):
        return pixels
    canvas = np.zeros((spec.full_height, spec.full_width, pixels.shape[-1]), pixels.dtype)
    x0, y0 = spec.x - spec.full_x, spec.y - spec.full_y
    sx, sy = max(0, -x0), max(0, -y0)
    dx, dy = max(0, x0), max(0, y0)
    w = min(spec.width - sx, spec.full_width - dx)
    h = min(spec.height - sy, spec.full_height - dy)
    if w > 0 and h > 0:
        canvas[dy : dy + h, dx : dx + w] = pixels[sy : sy + h, sx : sx + w]
    return canvas


def read_image(file: Path) -> np.ndarray:
    """One sequence frame as (H, W, 3) uint8 RGB at its display-window size: data outside
    the display window is cropped, missing data is black; float files are linear and get
    the sRGB transfer."""
    pixels, spec = _read_pixels(file)
    rgb = to_display_rgb(pixels, list(spec.channelnames), spec.format.basetype in FLOAT_TYPES)
    return _display_window(rgb, spec)


def read_linear(file: Path) -> np.ndarray:
    """One frame of a float sequence (EXR, float TIFF) as (H, W, 3) float32 as stored:
    scene-linear, unclipped (NaN -> 0), at its display-window size; grey repeated."""
    pixels, spec = _read_pixels(file)
    rgb = np.nan_to_num(pixels[..., rgb_channels(list(spec.channelnames))], nan=0.0)
    return np.ascontiguousarray(_display_window(rgb, spec))


def _display_size(file: Path) -> tuple[int, int]:
    image = _open(file)
    spec = image.spec()
    image.close()
    return spec.full_height, spec.full_width


class ImageSequence(FrameSource):
    """A numbered image sequence as a FrameSource; frame numbers come from the file names.

    At open, the selected range must be gap-free and every frame's header readable and of the
    same size (UsageError naming the file otherwise); pixels are read on access.
    """

    def __init__(
        self,
        sequence: SequenceFiles,
        frames: tuple[int, int] | None = None,
        cache_bytes: int = DEFAULT_CACHE_BYTES,
    ):
        first, last = select_range(sequence.numbers, frames, sequence.pattern)
        numbers = sequence.numbers[first : last + 1]
        gaps = np.flatnonzero(np.diff(numbers) > 1)
        if gaps.size:
            before, after = numbers[gaps[0]], numbers[gaps[0] + 1]
            missing = f"frame {before + 1}" if after == before + 2 else f"frames {before + 1}-{after - 1}"
            raise UsageError(
                f"{sequence.pattern} is missing {missing}; restore it, or pass --frames to track a gap-free range."
            )
        self.files = sequence.files[first : last + 1]
        self.height, self.width = _display_size(self.files[0])
        for file in self.files[1:]:
            size = _display_size(file)
            if size != (self.height, self.width):
                raise UsageError(
                    f"{file.name} is {size[1]} x {size[0]} but {self.files[0].name} is {self.width} x {self.height}; "
                    "all frames of a sequence must have the same size."
                )
        super().__init__(cache_capacity(self.height, self.width, cache_bytes))
        self.path = Path(sequence.pattern)
        self.name = sequence.prefix.rstrip("._- ") or self.files[0].parent.resolve().name
        self.fps = None
        self.frame_numbers = numbers

    def is_float(self, index: int) -> bool:
        """Whether frame `index` is stored as float (then scene-linear; EXR, float TIFF)."""
        image = _open(self.files[index])
        try:
            return image.spec().format.basetype in FLOAT_TYPES
        finally:
            image.close()

    def float_pixels(self, index: int) -> np.ndarray:
        """Frame `index` as (H, W, 3) float32 as stored (read_linear), for float sequences."""
        frame = read_linear(self.files[index])
        if frame.shape[:2] != (self.height, self.width):
            raise UsageError(f"{self.files[index]} changed size while reading; all frames must be {self.width} x {self.height}.")
        return frame

    def _load(self, index: int) -> np.ndarray:
        frame = read_image(self.files[index])
        if frame.shape[:2] != (self.height, self.width):
            raise UsageError(f"{self.files[index]} changed size while reading; all frames must be {self.width} x {self.height}.")
        self._cache.put(index, frame)
        return frame
