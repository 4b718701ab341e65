"""Option values shared by several commands."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

from ..errors import UsageError


def parse_size(text: str, option: str) -> tuple[int, int]:
    """'WxH' -> (height, width)."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"{option} '{text}' is not WIDTHxHEIGHT; write it like 256x256.") from None
    if width < 16 or height < 16:
        raise UsageError(f"{option} '{text}' is too small; use at least 16x16.")
    return height, width


def path_argument(what: str) -> Callable[[str], Path]:
    """An argparse type for a path option (`what`: '--out', 'the source'): an empty value
    (`--out ""`, which would mean the current folder) is a UsageError."""

    def convert(text: str) -> Path:
        if not text.strip():
            raise UsageError(f"{what} is empty; give a path (an empty one would mean the current folder).")
        return Path(text)

    return convert


def add_output_options(parser: argparse.ArgumentParser) -> None:
    """--compression (exactly the EXR compressions the writer accepts) and --layers."""
    from ..output.exr import COMPRESSIONS, LAYERS

    parser.add_argument(
        "--compression",
        default="zip",
        choices=tuple(COMPRESSIONS),
        help="lossless EXR compression: zip (default, read everywhere), zstd (about half the CPU time and size, read by OpenEXR 3.5+ only), zips, piz, rle, none",
    )
    parser.add_argument(
        "--layers",
        default=",".join(LAYERS),
        metavar="LIST",
        help=f"EXR layers to write, comma-separated (default all: {','.join(LAYERS)}); e.g. 'stmap' for a warp in Nuke, 'flow,occlusion' without the STMap and variance",
    )
