"""`mft-propagate points FLOWS_DIR --at X,Y [--at ...] --out tracks.csv`: a few tracked points."""
from __future__ import annotations

import argparse
import re
from pathlib import Path

from ..errors import UsageError
from .arguments import Subparsers, path_argument

_POINT = re.compile(r"^\s*(?:(?P<name>[A-Za-z_][\w-]*)\s*=)?\s*(?P<x>[-+]?\d+(?:\.\d*)?|[-+]?\.\d+)\s*,\s*(?P<y>[-+]?\d+(?:\.\d*)?|[-+]?\.\d+)\s*$")


def parse_point(text: str, index: int) -> tuple[str, float, float]:
    """'X,Y' or 'NAME=X,Y' (reference-frame pixels, centres at integers) -> (name, x, y); the
    name defaults to p<index>."""
    match = _POINT.match(text)
    if match is None:
        raise UsageError(f"--at '{text}' is not a point; write it as X,Y in reference-frame pixels, e.g. --at 120.5,48 or --at corner1=120.5,48.")
    return match["name"] or f"p{index}", float(match["x"]), float(match["y"])


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "points",
        help="track a few points of the reference frame through the shot, from the flow EXRs (CSV, Nuke, JSON)",
        description="Follow points of the reference frame through the flows of FLOWS_DIR and write, per frame, each point's "
        "position and whether it is visible: CSV, a Nuke script (Tracker4; a CornerPin2D too for four points) or JSON "
        "(Fusion / Resolve), chosen by the --out file's extension.",
    )
    parser.add_argument("flows", type=Path, metavar="FLOWS_DIR", help="folder with the per-frame flow EXRs of one shot")
    parser.add_argument("--at", action="append", required=True, metavar="[NAME=]X,Y", help="a point on the reference frame in pixels (x right, y down, pixel centres at integers); repeatable")
    parser.add_argument("--out", action="append", required=True, type=path_argument("--out"), metavar="FILE", help="tracks.csv, tracks.nk or tracks.json; repeatable")
    parser.add_argument("--occlusion-threshold", type=float, metavar="P", help="occlusion above which a point counts as hidden (default: the tracker's, from the files)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..output.flows import FlowsFolder
    from ..composite.points import track_points
    from ..composite.track_files import FORMATS, write_tracks
    from ..output.folder import refuse_input_files
    from .progress import FrameProgress

    points = [parse_point(text, i) for i, text in enumerate(args.at, start=1)]
    names = [name for name, _, _ in points]
    if len(set(names)) != len(names):
        raise UsageError(f"two points share the name {next(n for n in names if names.count(n) > 1)}; give each --at its own name.")
    for path in args.out:
        if path.suffix.lower() not in FORMATS:
            raise UsageError(f"--out {path} has no known extension; name a .csv, .nk (Nuke) or .json (Fusion / Resolve) file.")
        if not path.parent.is_dir():
            raise UsageError(f"--out {path}: the folder {path.parent} does not exist; create it or choose another path.")
    folder = FlowsFolder.open(args.flows)
    refuse_input_files(args.out, [folder.path(n) for n in folder.frame_numbers], "--out")
    with FrameProgress("points") as progress:
        tracks = track_points(folder, points, args.occlusion_threshold, progress=progress)
    for path in args.out:
        write_tracks(path, tracks)
    for track in tracks.tracks:
        shown = int(track.visible.sum())
        print(f"{track.name}: ({track.reference[0]:g}, {track.reference[1]:g}) visible in {shown} of {len(tracks.frame_numbers)} frames")
    print("wrote " + ", ".join(str(p) for p in args.out))
    return 0
