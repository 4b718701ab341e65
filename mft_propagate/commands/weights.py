"""`mft-propagate weights list | download NAME`: the neural backends' published checkpoints."""
from __future__ import annotations

import argparse
from pathlib import Path

from .arguments import Subparsers


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "weights",
        help="list the neural backends' weights files, or download one",
        description="Neural backends load published checkpoints from --weights DIR, then $MFT_PROPAGATE_WEIGHTS, "
        "then ~/.cache/mft_propagate. Nothing is downloaded unless you ask with `weights download`.",
    )
    actions = parser.add_subparsers(dest="weights_action", metavar="ACTION", required=True)

    listing = actions.add_parser("list", help="every backend's files: where they are expected, present or not")
    listing.add_argument("--weights", type=Path, metavar="DIR", help="a weights folder to look in first")
    listing.set_defaults(run=run_list)

    fetch = actions.add_parser("download", help="fetch a published file (or all files of a backend) and verify it")
    fetch.add_argument("name", metavar="NAME", help="a file name from `weights list`, or a backend name (raft, roma, dkm)")
    fetch.add_argument("--weights", type=Path, metavar="DIR", help="the folder to download into (default: the first lookup folder)")
    fetch.set_defaults(run=run_download)


def run_list(args: argparse.Namespace) -> int:
    from ..weights import WEIGHT_FILES, search_dirs

    dirs = search_dirs(args.weights)
    print("weights folders, in lookup order: " + ", ".join(str(d) for d in dirs))
    for spec in sorted(WEIGHT_FILES.values(), key=lambda s: (s.backend, s.name)):
        found = next((d / spec.name for d in dirs if (d / spec.name).is_file()), None)
        state = f"present: {found}" if found else f"missing, expected in {dirs[0]}"
        print(f"{spec.backend:<8} {spec.name}\n         {state}\n         published at {spec.url}")
    return 0


def run_download(args: argparse.Namespace) -> int:
    from ..errors import UsageError
    from ..weights import WEIGHT_FILES, download

    names = [args.name] if args.name in WEIGHT_FILES else [s.name for s in WEIGHT_FILES.values() if s.backend == args.name]
    if not names:
        raise UsageError(f"unknown weights file or backend '{args.name}'; `mft-propagate weights list` shows the known ones.")
    for name in names:
        print(f"downloading {name} from {WEIGHT_FILES[name].url} ...", flush=True)
        print(f"verified and saved {download(name, args.weights)}")
    return 0
