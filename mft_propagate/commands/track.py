"""`mft-propagate track SOURCE --ref N --out DIR` (also `mft-propagate SOURCE ...`): the main job."""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from ..errors import UsageError
from ..output.references import parse_references
from .arguments import Subparsers, add_output_options, path_argument


def parse_frame_range(text: str) -> tuple[int, int]:
    """'A-B' (inclusive source frame numbers, A <= B) or a single 'N'."""
    match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", text)
    if not match:
        raise UsageError(f"--frames '{text}' is not a frame range; write it as A-B, e.g. --frames 10-120.")
    first = int(match.group(1))
    last = int(match.group(2)) if match.group(2) is not None else first
    if last < first:
        raise UsageError(f"--frames {text} ends before it starts; write the smaller frame number first.")
    return first, last


def parse_backend_options(items: list[str]) -> dict:
    """['theta_rho=0.5', 'coarse_resolution=448x448'] -> {'theta_rho': 0.5, 'coarse_resolution': '448x448'}
    (whole numbers become int, decimals float, anything else stays a string for the backend to read)."""
    options: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip() or not text.strip():
            raise UsageError(f"--backend-option '{item}' is not KEY=VALUE, e.g. --backend-option theta_rho=0.5.")
        value: int | float | str = text.strip()
        for kind in (int, float):
            try:
                value = kind(text)
                break
            except ValueError:
                continue
        options[key.strip()] = value
    return options


def add_tracking_options(parser: argparse.ArgumentParser, frames_help: str = "track only source frames A..B (inclusive)") -> None:
    """The options shared by every command that runs the tracker (track, farm stages)."""
    parser.add_argument(
        "source", type=path_argument("the source"), help="a video file, an image sequence (shot.%%04d.exr, shot.####.png) or a folder of frames"
    )
    parser.add_argument(
        "--ref",
        type=parse_references,
        default=[0],
        metavar="N[,M...]",
        help="reference frame number (video: 0-based); default 0. Several, increasing (0,80): each is tracked into OUT/ref0000/, OUT/ref0080/",
    )
    parser.add_argument("--backend", default="classical", help="classical (default, no weights), classical-wide, raft, roma, dkm, ensemble")
    parser.add_argument(
        "--quality",
        default="standard",
        choices=("draft", "standard", "best"),
        help="the backend's preset of settings: draft (fastest), standard (default), best (slowest); see the README's table",
    )
    parser.add_argument("--frames", metavar="A-B", help=frames_help)
    parser.add_argument("--start-number", type=int, metavar="N", help="frame number of a video's first frame (default 0)")
    parser.add_argument("--scale", type=float, default=1.0, metavar="S", help="estimate at this fraction of the resolution the quality would use (EXRs stay at source size)")
    parser.add_argument("--device", default="auto", help="auto (GPU when there is one), cpu or cuda")
    parser.add_argument("--precision", default="fp32", choices=("fp32", "fp16", "bf16"), help="network precision on the GPU")
    parser.add_argument("--weights", type=Path, metavar="DIR", help="folder with the neural backends' checkpoint files")
    parser.add_argument("--strategy", default="mft", help="mft (default), direct (reference to each frame) or chain (consecutive flows)")
    parser.add_argument("--ensemble", default="raft+roma", metavar="A+B", help="with --backend ensemble: A gives occlusion, B position (default raft+roma)")
    parser.add_argument(
        "--ensemble-strategy",
        default="selective",
        help="selective (B's position where B sees the pixel and its sigma is below A's, else A's; A's occlusion; default), position-b, a, b",
    )
    parser.add_argument("--occlusion-threshold", type=float, metavar="P", help="occlusion probability above which a chain is rejected (default: the backend's)")
    parser.add_argument(
        "--backend-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a backend setting, repeatable: e.g. theta_rho=0.5, coarse_resolution=448, iterations=12; prefix it with a backend name (classical-wide.theta_rho=0.5) to set it for one member of an ensemble",
    )


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "track",
        help="track every pixel of the reference frame through the shot and write one EXR per frame",
        description="Track every pixel of the reference frame through the shot (MFT) and write OUT/<name>.<frame>.exr per frame.",
    )
    add_tracking_options(parser)
    parser.add_argument("--out", type=path_argument("--out"), required=True, metavar="DIR", help="output folder for the EXR sequence")
    parser.add_argument("--overwrite", action="store_true", help="replace output files that already exist")
    parser.add_argument("--no-overlap", dest="overlap", action="store_false", help="run decoding, estimation, chaining and writing one after another")
    add_output_options(parser)
    parser.add_argument(
        "--resume",
        action="store_true",
        help="finish an interrupted run: keep frames whose EXR is complete and made with the same settings, reuse the pairs kept in the pair cache",
    )
    parser.add_argument("--cache", type=path_argument("--cache"), metavar="DIR", help="pair cache folder (default with --resume: OUT/.mft-pairs)")
    parser.set_defaults(run=run)


def config_from_args(args: argparse.Namespace):
    """The TrackConfig the tracking options describe."""
    from ..output.exr import layer_names
    from ..pipeline import TrackConfig

    return TrackConfig(
        source=args.source,
        reference=args.ref[0],
        out_dir=args.out,
        backend=args.backend,
        quality=args.quality,
        frames=parse_frame_range(args.frames) if args.frames is not None else None,
        start_number=args.start_number,
        scale=args.scale,
        device=args.device,
        precision=args.precision,
        weights_dir=args.weights,
        occlusion_threshold=args.occlusion_threshold,
        strategy=args.strategy,
        ensemble=args.ensemble,
        ensemble_strategy=args.ensemble_strategy,
        overwrite=getattr(args, "overwrite", False),
        overlap=getattr(args, "overlap", True),
        compression=getattr(args, "compression", "zip"),
        layers=layer_names(getattr(args, "layers", None)),
        resume=getattr(args, "resume", False),
        backend_options=parse_backend_options(args.backend_option),
    )


def run(args: argparse.Namespace) -> int:
    from ..pipeline import run_track
    from .progress import FrameProgress

    config = config_from_args(args)
    if len(args.ref) > 1:
        return _run_references(config, args)
    counts = None
    with FrameProgress("tracking") as progress:
        if config.resume or args.cache is not None:
            from ..pipeline.pairs import default_cache, run_cached

            summary, counts = run_cached(config, args.cache or default_cache(config.out_dir), progress=progress, owned=args.cache is None)
        else:
            summary = run_track(config, progress=progress)
    if counts is not None and counts.warning():
        print(f"mft-propagate: warning: {counts.warning()}", file=sys.stderr)
    stages = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in summary.stage_seconds.items())
    print(
        f"wrote {summary.frames_written} frames to {summary.out_dir} in {summary.elapsed:.1f} s "
        f"({summary.frames_written / max(summary.elapsed, 1e-9):.2f} frames/s)\n"
        f"backend {config.backend}, reference frame {config.reference}, mean occluded fraction {summary.mean_occluded:.1%}\n"
        f"stage time: {stages}"
    )
    if counts is not None:
        print(
            f"pairs: {counts.computed} computed, {counts.reused} reused from the cache; "
            f"frames: {summary.frames_written - summary.frames_skipped} written, {summary.frames_skipped} already complete"
        )
    return 0


def _run_references(config, args: argparse.Namespace) -> int:
    """Several references: each into OUT/refNNNN/, shared pairs estimated once (keyframes)."""
    from ..pipeline.pairs import default_cache
    from ..keyframes import run_references
    from .progress import FrameProgress

    cache = args.cache or (default_cache(config.out_dir) if config.resume else None)
    with FrameProgress("tracking") as progress:
        summary = run_references(config, args.ref, progress=progress, cache_dir=cache, owned_cache=args.cache is None)
    if summary.counts.warning():
        print(f"mft-propagate: warning: {summary.counts.warning()}", file=sys.stderr)
    written = sum(run.frames_written for run in summary.runs)
    print(f"wrote {written} frames for {len(summary.references)} reference frames to {config.out_dir} in {summary.elapsed:.1f} s "
          f"({written / max(summary.elapsed, 1e-9):.2f} frames/s), backend {config.backend}")
    for reference, run in zip(summary.references, summary.runs):
        print(f"  reference {reference}: {run.out_dir}, mean occluded fraction {run.mean_occluded:.1%}")
    print(f"pairs: {summary.counts.computed} estimated, {summary.counts.reused} shared between references" + (f" or reused from {cache}" if cache else ""))
    return 0
