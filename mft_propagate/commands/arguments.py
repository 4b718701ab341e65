"""Option values shared by several commands."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Callable, Protocol

from ..errors import UsageError
from ..estimators.settings import parse_size


class Subparsers(Protocol):
    """What a command's `register(subparsers)` is given: argparse's subparsers action, of which
    the commands use `add_parser` only (its class is private to argparse)."""

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser: ...


# Frames smaller than this a side are too thin to track (see classical_common.working_size).
MIN_FRAME_SIDE = 16


def frame_size(text: str, option: str) -> tuple[int, int]:
    """(height, width) of a frame-size option, written as every size is (estimators.settings.
    parse_size: 'WIDTHxHEIGHT' or N), at least MIN_FRAME_SIDE pixels a side."""
    return parse_size(text, option, minimum=MIN_FRAME_SIDE)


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
        help="lossless EXR compression: zip (default, read everywhere), zstd (at 4K a third of the CPU time and 60 %% of the size, read by OpenEXR 3.5+ only), zips, piz, rle, none",
    )
    parser.add_argument(
        "--layers",
        default=",".join(LAYERS),
        metavar="LIST",
        help=f"EXR layers to write, comma-separated (default all: {','.join(LAYERS)}); e.g. 'stmap' for a warp in Nuke, 'flow,occlusion' without the STMap and variance",
    )
