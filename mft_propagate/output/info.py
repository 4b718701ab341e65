"""What an OpenEXR file holds, as `mft-propagate info` prints it: size and windows, storage and
compression, every channel with its type and value range, and the mftPropagate attributes.

Read with OpenEXR, the library every flow file is written and read with (output/exr.py); any
EXR can be described, ours or not.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from ..errors import UsageError, one_line
from ..integrity import EXR_MAGIC, incompleteness
from .exr import PREFIX

STORAGE = {"scanlineimage": "scanline", "tiledimage": "tiled", "deepscanline": "deep scanline", "deeptile": "deep tiled"}


def describe(path: Path) -> str:
    """A readable summary of one EXR file; UsageError when it is missing, a folder, not an
    OpenEXR file, or damaged (e.g. truncated)."""
    if path.is_dir():
        raise UsageError(f"{path} is a folder; pass the .exr files in it, e.g. {path / '*.exr'}.")
    if not path.is_file():
        raise UsageError(f"{path} does not exist.")
    with open(path, "rb") as handle:
        if handle.read(4) != EXR_MAGIC:
            raise UsageError(f"{path} is not an OpenEXR file; pass an .exr file.")
    reason = incompleteness(path)  # before the library, which prints its own complaints
    if reason is not None:
        raise UsageError(f"{path} is damaged: {reason}.")
    try:
        exr = OpenEXR.File(str(path), separate_channels=True)
        part = exr.parts[0]
        header, channels = part.header, part.channels
    except (RuntimeError, ValueError, IndexError) as exc:
        raise UsageError(f"{path} is damaged: its pixels cannot be read ({one_line(str(exc))}).") from None

    low, high = header["dataWindow"]
    full_low, full_high = header["displayWindow"]
    data = (int(low[0]), int(low[1]), int(high[0] - low[0] + 1), int(high[1] - low[1] + 1))
    display = (int(full_low[0]), int(full_low[1]), int(full_high[0] - full_low[0] + 1), int(full_high[1] - full_low[1] + 1))
    window = "data window = display window" if data == display else f"data window {data}, display window {display}"
    compression = header["compression"].name.removesuffix("_COMPRESSION").lower()
    storage = STORAGE.get(header["type"].name, header["type"].name)
    parts = len(exr.parts)
    lines = [
        str(path),
        f"  size         {display[2]} x {display[3]} ({window})",
        f"  storage      {storage}, {'no' if compression == 'no' else compression} compression"
        + (f", {parts} parts (only the first is described)" if parts > 1 else ""),
        "  channels",
    ]
    for name, channel in channels.items():
        values = channel.pixels.astype(np.float64)
        finite = values[np.isfinite(values)]
        spread = f"{finite.min():.6g} .. {finite.max():.6g}" if finite.size else "no finite values"
        if finite.size < values.size:
            spread += f" ({values.size - finite.size} non-finite)"
        lines.append(f"    {name:<14} {channel.type().name.lower():<6} {spread}")
    ours = [(key[len(PREFIX):], value) for key, value in header.items() if key.startswith(PREFIX)]
    lines.append("  mftPropagate" + ("" if ours else "  (none: not written by mft-propagate)"))
    lines.extend(f"    {key:<19} {value}" for key, value in ours)
    return "\n".join(lines)
