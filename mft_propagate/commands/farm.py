"""Render-farm and cluster runs: `pairs` (the estimates, in parallel), `chain` (the EXRs from
them) and `farm-plan` (the task list for OpenCue, Deadline, Tractor; see docs/farm.md)."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import UsageError
from .arguments import Subparsers, add_output_options, path_argument
from .track import add_tracking_options, config_from_args

TARGETS_HELP = "target frames A..B whose pairs to compute (source numbers; their earlier frames may lie outside); default all"


def register(subparsers: Subparsers) -> None:
    pairs = subparsers.add_parser(
        "pairs",
        help="farm stage 1: compute the two-frame estimates of a range of target frames into a pair cache",
        description="Compute and store every two-frame estimate MFT needs for the target frames --frames A-B. "
        "Independent per frame: run it for any ranges, in any order, at the same time, then `chain`.",
    )
    add_tracking_options(pairs, frames_help=TARGETS_HELP)
    pairs.add_argument("--cache", type=path_argument("--cache"), required=True, metavar="DIR", help="the pair cache folder (created when missing)")
    pairs.add_argument("--workers", type=int, metavar="N", help="run on a local Dask cluster of N worker processes")
    pairs.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask cluster of this scheduler (e.g. tcp://host:8786)")
    pairs.add_argument("--chunk", type=int, default=4, metavar="K", help="target frames per Dask task (default 4)")
    pairs.set_defaults(run=run_pairs, out=None)

    chain = subparsers.add_parser(
        "chain",
        help="farm stage 2: chain the cached estimates with MFT and write one EXR per frame",
        description="Run MFT over the estimates in the pair cache and write OUT/<name>.<frame>.exr, "
        "exactly as the single-process run writes them.",
    )
    add_tracking_options(chain)
    chain.add_argument("--cache", type=path_argument("--cache"), required=True, metavar="DIR", help="the pair cache the pairs stage filled")
    chain.add_argument("--out", type=path_argument("--out"), required=True, metavar="DIR", help="output folder for the EXR sequence")
    chain.add_argument("--overwrite", action="store_true", help="replace output files that already exist")
    chain.add_argument("--resume", action="store_true", help="keep the EXRs that are already complete (a retried task)")
    add_output_options(chain)
    chain.set_defaults(run=run_chain)

    plan = subparsers.add_parser(
        "farm-plan",
        help="print the farm tasks of a shot: pair tasks per chunk of frames, then the dependent chain task",
        description="Print (or write as JSON) the command lines that run the shot on a render farm: one `pairs` task "
        "per chunk of K target frames, any order, and one `chain` task that depends on all of them.",
    )
    add_tracking_options(plan)
    plan.add_argument("--chunk", type=int, required=True, metavar="K", help="target frames per pair task")
    plan.add_argument("--out", type=path_argument("--out"), metavar="DIR", help="output folder of the chain task (default ./<name>_flows)")
    plan.add_argument("--cache", type=path_argument("--cache"), metavar="DIR", help="pair cache folder, visible to every task (default OUT/.mft-pairs)")
    add_output_options(plan)
    plan.add_argument("--json", type=path_argument("--json"), metavar="FILE", help="write the plan as JSON to FILE instead of printing it")
    plan.set_defaults(run=run_plan)


def run_pairs(args: argparse.Namespace) -> int:
    from ..farm.stages import compute_pairs, target_frames
    from .progress import FrameProgress

    config = config_from_args(args)
    start = time.perf_counter()
    total = len(target_frames(config, config.frames, args.ref))
    if args.workers is None and args.scheduler is None:
        with FrameProgress("pairs", total=total) as progress:
            counts = compute_pairs(config, args.cache, config.frames, progress=progress, references=args.ref)
    else:
        from ..farm.distributed import compute_pairs_distributed, dask_client

        with dask_client(args.workers, args.scheduler) as client, FrameProgress("pairs", total=total) as progress:
            counts = compute_pairs_distributed(config, args.cache, client, config.frames, args.chunk, progress=progress, references=args.ref)
    if counts.warning():
        print(f"mft-propagate: warning: {counts.warning()}", file=sys.stderr)
    print(
        f"pairs of {total} target frames in {args.cache}: {counts.computed} computed, {counts.reused} reused, "
        f"in {time.perf_counter() - start:.1f} s"
    )
    return 0


def run_chain(args: argparse.Namespace) -> int:
    from ..farm.stages import chain
    from .progress import FrameProgress

    config = config_from_args(args)
    if len(args.ref) > 1:  # each reference into OUT/refNNNN/, every one's pairs checked first
        from dataclasses import replace

        from ..farm.stages import missing_pairs
        from ..pipeline.pairs import open_cache
        from ..output.references import reference_folder

        configs = [replace(config, reference=r, out_dir=reference_folder(config.out_dir, r)) for r in args.ref]
        cache = open_cache(config, args.cache, create=False)
        for each in configs:
            missing = missing_pairs(each, cache)
            if missing:
                _, left, target = missing[0]
                raise UsageError(f"pair {left}->{target} (reference {each.reference}) is not in the cache {args.cache}; run the pairs stage with --ref {','.join(map(str, args.ref))} first.")
    else:
        configs = [config]
    for each in configs:
        with FrameProgress("chaining") as progress:
            summary = chain(each, args.cache, progress)
        print(
            f"wrote {summary.frames_written - summary.frames_skipped} frames to {summary.out_dir} "
            f"({summary.frames_skipped} already complete) from the pairs in {args.cache} in {summary.elapsed:.1f} s"
        )
    return 0


def _forwarded_options(args: argparse.Namespace) -> list[str]:
    """The tracking options given on this command line, as arguments for the farm tasks
    (paths absolute, a repeated option once per value); --ref and --frames are placed by the
    plan itself."""
    probe = argparse.ArgumentParser(add_help=False)
    add_tracking_options(probe)
    tokens: list[str] = []
    for action in probe._actions:  # argparse has no public listing of a parser's options
        if not action.option_strings or action.dest in ("ref", "frames"):
            continue
        value = getattr(args, action.dest)
        if value is None or value == action.default:
            continue
        for item in value if isinstance(action, argparse._AppendAction) else [value]:
            tokens += [action.option_strings[0], str(Path(item).resolve()) if isinstance(item, Path) else str(item)]
    return tokens


def run_plan(args: argparse.Namespace) -> int:
    from ..farm.plan import make_plan
    from ..output.exr import LAYERS
    from ..farm.stages import target_frames
    from ..pipeline.pairs import default_cache
    from ..frames import open_source
    from ..output.atomic import atomic_write
    from ..output.folder import refuse_input_files

    if args.chunk < 1:
        raise UsageError(f"--chunk {args.chunk} is not a frame count; use 1 or more target frames per pair task.")
    args.out = args.out or Path(f"{open_source(args.source, start_number=args.start_number).name}_flows")
    config = config_from_args(args)
    shot = config.frames
    outside = [r for r in args.ref if shot is not None and not shot[0] <= r <= shot[1]]
    if outside:
        raise UsageError(f"--ref {outside[0]} is outside --frames {args.frames}; choose reference frames inside the shot.")
    targets = target_frames(config, shot, args.ref)
    chain_options = (
        (["--frames", args.frames] if args.frames else [])
        + (["--compression", args.compression] if args.compression != "zip" else [])
        + (["--layers", ",".join(config.layers)] if config.layers != tuple(LAYERS) else [])
    )
    plan = make_plan(
        config.source,
        args.ref,
        targets,
        args.chunk,
        config.out_dir,
        args.cache or default_cache(config.out_dir),
        _forwarded_options(args),
        chain_options,
    )
    if args.json is None:
        sys.stdout.write(plan.to_shell())
        return 0
    refuse_input_files([args.json], open_source(args.source, start_number=args.start_number).files, "--json")
    text = plan.to_json_text()
    atomic_write(args.json, lambda temporary: temporary.write_text(text))
    chains = sum(task.kind == "chain" for task in plan.tasks)
    print(f"wrote {len(plan.tasks)} tasks ({len(plan.tasks) - chains} pair tasks and {chains} chain task{'s' if chains > 1 else ''}) to {args.json}")
    return 0
