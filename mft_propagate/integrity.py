"""Whether an image file is complete, told from its structure without decoding it.

A truncated file is found before anything is written (and before a decoding library prints
its own complaints): a PNG must end with its IEND chunk, a JPEG with its end-of-image marker,
and every chunk a single-part scanline OpenEXR file lists in its offset table must lie inside
the file. Other formats (and EXR layouts this does not parse) are left to their readers.
"""
from __future__ import annotations

import math
import os
import struct
from pathlib import Path

_PNG_END = b"IEND\xaeB`\x82"
_JPEG_END = b"\xff\xd9"
# Decoders ignore bytes after the end marker; some writers leave a few.
_TAIL = 1024
EXR_MAGIC = b"v/1\x01"
_EXR_UNPARSED_FLAGS = 0x200 | 0x800 | 0x1000  # tiled, deep, multi-part
# Scanlines per chunk of each compression (OpenEXR's numbering).
_EXR_LINES = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}


def incompleteness(path: str | os.PathLike) -> str | None:
    """Why the file at `path` is incomplete (e.g. 'it ends inside its last scanlines'), or None
    when it is complete or its format is not checked here. OSError when it cannot be read."""
    path = Path(path)
    suffix = path.suffix.lower()
    with open(path, "rb") as handle:
        if suffix == ".png":
            return _ends_with(handle, _PNG_END, "PNG")
        if suffix in (".jpg", ".jpeg"):
            return _ends_with(handle, _JPEG_END, "JPEG")
        if suffix == ".exr":
            return _exr(handle)
    return None


def _ends_with(handle, marker: bytes, kind: str) -> str | None:
    size = handle.seek(0, os.SEEK_END)
    handle.seek(max(0, size - _TAIL))
    if marker in handle.read():
        return None
    return f"it ends before its {kind} end marker"


def _exr(handle) -> str | None:
    data = handle.read(64 * 1024)  # the header of a flow file is well under 1 KB
    size = handle.seek(0, os.SEEK_END)
    if data[:4] != EXR_MAGIC:
        return None  # not OpenEXR at all: its reader will say so
    (version,) = struct.unpack_from("<i", data, 4)
    if version & _EXR_UNPARSED_FLAGS:
        return None
    position, attributes = 8, {}
    while True:
        name_end = data.find(b"\0", position)
        if name_end < 0:
            return "it ends inside its header"
        if name_end == position:  # the empty name that closes the header
            position += 1
            break
        type_end = data.find(b"\0", name_end + 1)
        if type_end < 0 or type_end + 5 > len(data):
            return "it ends inside its header"
        (length,) = struct.unpack_from("<i", data, type_end + 1)
        start = type_end + 5
        if length < 0 or start + length > len(data):
            return "it ends inside its header"
        attributes[data[position:name_end]] = data[start : start + length]
        position = start + length
    window, compression = attributes.get(b"dataWindow"), attributes.get(b"compression")
    if window is None or len(window) != 16 or compression is None or compression[0] not in _EXR_LINES:
        return None
    _, y_min, _, y_max = struct.unpack("<4i", window)
    chunks = math.ceil((y_max - y_min + 1) / _EXR_LINES[compression[0]])
    table_end = position + 8 * chunks
    if table_end > size:
        return "it ends inside its offset table"
    handle.seek(position)
    offsets = struct.unpack(f"<{chunks}Q", handle.read(8 * chunks))
    last = max(offsets, default=table_end)
    if min(offsets, default=table_end) < table_end or last + 8 > size:
        return "it ends before its last scanlines"
    handle.seek(last)
    (_, length) = struct.unpack("<ii", handle.read(8))
    if length < 0 or last + 8 + length > size:
        return "it ends inside its last scanlines"
    return None
