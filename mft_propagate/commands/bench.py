"""`mft-propagate bench`: end-to-end frames/s per backend, time per stage, peak memory, and
peak memory against shot length."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..errors import UsageError
from .arguments import parse_size


def _int_list(text: str, what: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{what} '{text}' is not a comma-separated list of whole numbers.") from None
    if any(v < 2 for v in values):
        raise UsageError(f"{what} must all be at least 2 frames.")
    return values


def _scales(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"--scale '{text}' is not a comma-separated list of numbers.") from None
    if not values or any(not 0 < v <= 1 for v in values):
        raise UsageError(f"--scale '{text}': every scale must be in (0, 1].")
    return values


def _qualities(text: str) -> list[str]:
    from ..tracking.build import QUALITIES

    values = [v.strip() for v in text.split(",") if v.strip()]
    unknown = [v for v in values if v not in QUALITIES]
    if not values or unknown:
        raise UsageError(f"--qualities '{text}': choose from {', '.join(QUALITIES)}.")
    return values


def _outputs(text: str) -> list[tuple[str, str]]:
    """'zip,zstd,zip:stmap,zip:flow+occlusion' -> [(compression, layers)], layers
    comma-separated as --layers takes them (all when not given)."""
    from ..output.exr import COMPRESSIONS, layer_names

    outputs = []
    for item in (v.strip() for v in text.split(",") if v.strip()):
        compression, _, layers = item.partition(":")
        if compression not in COMPRESSIONS:
            raise UsageError(f"--outputs '{item}': the compression must be one of {', '.join(COMPRESSIONS)}.")
        outputs.append((compression, ",".join(layer_names(layers.replace("+", ",") if layers else None))))
    if not outputs:
        raise UsageError("--outputs is empty; give e.g. zip or zip,zstd,zip:stmap.")
    return outputs


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "bench",
        help="measure end-to-end frames/s per backend, time per stage and peak memory",
        description="Measure the main job end to end in fresh processes on a generated shot (or --source).",
    )
    parser.add_argument("--backends", default="classical", help="comma-separated backends (default classical)")
    parser.add_argument("--size", default="1280x720", help="WIDTHxHEIGHT of the generated shot (default 1280x720)")
    parser.add_argument("--frames", type=int, default=30, help="length of the generated shot (default 30)")
    parser.add_argument("--source", type=Path, help="benchmark on this clip instead of a generated shot")
    parser.add_argument("--scale", default="1", help="estimation scale(s), as for the main job; a comma-separated list is measured side by side (e.g. 1,0.5)")
    parser.add_argument("--qualities", default="standard", help="comma-separated quality presets to measure side by side (default standard)")
    parser.add_argument(
        "--outputs",
        default="zip",
        help="EXR outputs to measure side by side, COMPRESSION[:LAYER+LAYER] comma-separated (e.g. zip,zstd,zip:stmap); the first is used for every other run",
    )
    parser.add_argument("--lengths", default="100,400,1600", help="shot lengths for the memory figures ('' to skip)")
    parser.add_argument("--memory-size", default="320x180", help="WIDTHxHEIGHT of the memory-vs-length shots")
    parser.add_argument("--no-overlap-compare", dest="compare", action="store_false", help="skip the runs without overlap")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..benchmark import run_benchmark

    if args.source is not None and not args.source.is_file():
        raise UsageError(f"{args.source} does not exist; pass a video file to --source.")
    if args.frames < 2:
        raise UsageError("--frames must be at least 2.")
    figures = run_benchmark(
        backends=[b.strip() for b in args.backends.split(",") if b.strip()],
        size=parse_size(args.size, "--size"),
        n_frames=args.frames,
        lengths=_int_list(args.lengths, "--lengths") if args.lengths else [],
        memory_size=parse_size(args.memory_size, "--memory-size"),
        source=args.source,
        scales=_scales(args.scale),
        qualities=_qualities(args.qualities),
        outputs=_outputs(args.outputs),
        compare_overlap=args.compare,
    )
    if args.json:
        from ..output.atomic import atomic_write

        text = json.dumps(figures, indent=2)
        atomic_write(args.json, lambda temporary: temporary.write_text(text))
    return 0
