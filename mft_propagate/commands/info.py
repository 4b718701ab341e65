"""`mft-propagate info FILE.exr ...`: what an output file holds (channels, size, compression,
value ranges, the mftPropagate header)."""
from __future__ import annotations

import argparse
from pathlib import Path

from .arguments import Subparsers


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "info",
        help="describe EXR files: channels, types, size, compression, mftPropagate attributes",
        description="Print the layers and channels (with types and value ranges), the size, the "
        "compression and the mftPropagate attributes of OpenEXR files.",
    )
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.exr")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..output.info import describe

    for i, path in enumerate(args.files):
        print(("\n" if i else "") + describe(path))
    return 0
