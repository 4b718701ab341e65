"""`mft-propagate info FILE.exr ...`: what an output file holds (channels, size, compression,
value ranges, the mftPropagate header)."""
from __future__ import annotations

import argparse
from pathlib import Path

PREFIX = "mftPropagate/"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "info",
        help="describe EXR files: channels, types, size, compression, mftPropagate attributes",
        description="Print the layers and channels (with types and value ranges), the size, the "
        "compression and the mftPropagate attributes of OpenEXR files.",
    )
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.exr")
    parser.set_defaults(run=run)


def describe(path: Path) -> str:
    """A readable summary of one EXR file; UsageError when it is missing, not an EXR or
    unreadable (e.g. truncated)."""
    import numpy as np
    import OpenImageIO as oiio

    from ..errors import UsageError, one_line

    if path.is_dir():
        raise UsageError(f"{path} is a folder; pass the .exr files in it, e.g. {path / '*.exr'}.")
    if not path.is_file():
        raise UsageError(f"{path} does not exist.")
    image = oiio.ImageInput.open(str(path))
    if image is None:
        oiio.geterror()  # clear the pending message
        raise UsageError(f"{path} is not an image file OpenImageIO can read; pass an .exr file.")
    try:
        if image.format_name() != "openexr":
            raise UsageError(f"{path} is a {image.format_name()} file, not OpenEXR.")
        spec = image.spec()
        pixels = image.read_image(0, 0, 0, spec.nchannels, "float")
        if pixels is None:
            raise UsageError(f"{path} is damaged: its pixels cannot be read ({one_line(image.geterror())}).")
        parts = 1
        while image.seek_subimage(parts, 0):
            parts += 1
    finally:
        image.close()
    pixels = np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels)

    data = (spec.x, spec.y, spec.width, spec.height)
    display = (spec.full_x, spec.full_y, spec.full_width, spec.full_height)
    window = "data window = display window" if data == display else f"data window {data}, display window {display}"
    storage = "tiled" if spec.tile_width else "scanline"
    lines = [
        str(path),
        f"  size         {spec.full_width} x {spec.full_height} ({window})",
        f"  storage      {storage}, {spec.get_string_attribute('compression') or 'no'} compression"
        + (f", {parts} parts (only the first is described)" if parts > 1 else ""),
        "  channels",
    ]
    formats = list(spec.channelformats) or [spec.format] * spec.nchannels
    for i, (name, kind) in enumerate(zip(spec.channelnames, formats)):
        values = pixels[..., i]
        finite = values[np.isfinite(values)]
        spread = f"{finite.min():.6g} .. {finite.max():.6g}" if finite.size else "no finite values"
        if finite.size < values.size:
            spread += f" ({values.size - finite.size} non-finite)"
        lines.append(f"    {name:<14} {str(kind):<6} {spread}")
    ours = [(a.name[len(PREFIX):], a.value) for a in spec.extra_attribs if a.name.startswith(PREFIX)]
    lines.append("  mftPropagate" + ("" if ours else "  (none: not written by mft-propagate)"))
    lines.extend(f"    {key:<19} {value}" for key, value in ours)
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    for i, path in enumerate(args.files):
        print(("\n" if i else "") + describe(path))
    return 0
