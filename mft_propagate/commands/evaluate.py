"""`mft-propagate eval`: TAP-Vid metrics and native-pixel precision of backends x strategies
on generated scenes with exact ground truth (default: procedural textures; `--scene-set real`:
textures from the shipped example clip) or on TAP-Vid DAVIS (`--davis tapvid_davis.pkl`)."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import UsageError
from ..extras import require
from .arguments import Subparsers, frame_size

STANDARD = "the standard set: 5 scenes of 256x256, 48 frames"
SCENE_SETS: tuple[str, ...] = ("standard", "real")  # see _scene_set


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "eval",
        help="score trackers with TAP-Vid metrics on generated scenes or TAP-Vid DAVIS",
        description="Print a table of TAP-Vid metrics (AJ, <delta_avg, OA, <1..<16, percent) and of the share of "
        "visible points within 0.5, 1 and 2 pixels of the video's own resolution (<0.5px <1px <2px) per backend and "
        f"strategy. Without --davis, runs on generated scenes with exact ground truth ({STANDARD}; "
        "--scene-set real: the same machinery textured with frames of examples/shot.mp4).",
    )
    parser.add_argument("--davis", type=Path, metavar="PKL", help="the official tapvid_davis.pkl: evaluate on TAP-Vid DAVIS")
    parser.add_argument("--davis-size", default="512x512", metavar="WxH", help="size DAVIS is tracked at (default 512x512, as in MFT)")
    parser.add_argument("--max-videos", type=int, metavar="N", help="only the first N DAVIS videos")
    parser.add_argument(
        "--scene-set",
        metavar="SET",
        help="generated scene set: standard (procedural textures, the default) or real (textures from examples/shot.mp4)",
    )
    parser.add_argument(
        "--scenes", metavar="N", help="number of generated scenes (default 5); a set name (--scenes real) is short for --scene-set"
    )
    parser.add_argument("--size", metavar="WxH", help="generated scene size, e.g. 1280x720 (default 256x256)")
    parser.add_argument("--length", type=int, metavar="T", help="generated scene length in frames (default 48)")
    parser.add_argument("--seed", type=int, help="seed of the first generated scene; the others follow (default: the standard seeds)")
    parser.add_argument(
        "--texture-clip",
        type=Path,
        metavar="VIDEO",
        help="with --scene-set real: take the textures from this video instead of the shipped examples/shot.mp4 (e.g. your own footage)",
    )
    parser.add_argument("--backends", default="classical", help="comma-separated backends (default classical)")
    parser.add_argument("--quality", default="standard", choices=("draft", "standard", "best"), help="the backends' quality preset (default standard)")
    parser.add_argument("--strategies", default="mft,chain,direct", help="comma-separated strategies: mft, chain, direct")
    parser.add_argument(
        "--ensembles", default="", metavar="A+B,...", help="also score ensembles (the paper's Table 3), e.g. classical+classical-wide or raft+roma"
    )
    parser.add_argument(
        "--ensemble-strategies", default="selective,position-b,a,b", help="ensemble strategies to score (default all four)"
    )
    parser.add_argument("--query-mode", choices=("first", "strided"), default="first", help="TAP-Vid query mode (default first)")
    parser.add_argument(
        "--occluded-above", type=float, metavar="P", help="predicted occluded where occlusion > P (default: each backend's threshold)"
    )
    parser.add_argument("--visibility", action="store_true", help="add visibility precision and recall columns (the paper's Table 3)")
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument("--precision", default="fp32", choices=("fp32", "fp16", "bf16"))
    parser.add_argument("--weights", type=Path, metavar="DIR", help="folder with the neural backends' checkpoints")
    parser.add_argument("--csv", type=Path, metavar="FILE", help="also write the table as CSV")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write all metrics, per video, as JSON")
    parser.add_argument("--plot", type=Path, metavar="FILE", help="also draw the results as a PNG chart")
    parser.set_defaults(run=run)


def _names(text: str, option: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UsageError(f"{option} is empty; give comma-separated names.")
    return names


def _scene_set(args) -> tuple[str, int | None]:
    """The scene set and the number of scenes (None = the set's own) from --scene-set and
    --scenes, which takes either a count or, for short, a set name."""
    name, count = args.scene_set, None
    if name is not None and name not in SCENE_SETS:
        raise UsageError(f"unknown scene set '{name}' for --scene-set; choose from: {', '.join(SCENE_SETS)}.")
    if args.scenes is not None:
        if args.scenes in SCENE_SETS:
            if name is not None and name != args.scenes:
                raise UsageError(f"--scenes {args.scenes} contradicts --scene-set {name}; give the scene set once.")
            name = args.scenes
        else:
            try:
                count = int(args.scenes)
            except ValueError:
                raise UsageError(
                    f"--scenes '{args.scenes}' is neither a number of scenes nor a scene set ({', '.join(SCENE_SETS)})."
                ) from None
            if count < 1:
                raise UsageError(f"--scenes {count} must be at least 1.")
    return name or SCENE_SETS[0], count


def _scene_configs(args):
    import dataclasses

    from ..evaluation.scenes import real_texture_scenes, standard_scenes

    name, count = _scene_set(args)
    if args.length is not None and args.length < 2:
        raise UsageError(f"--length {args.length} must be at least 2 frames.")
    if name == "standard":
        base = standard_scenes()
    else:
        base = real_texture_scenes(args.texture_clip) if args.texture_clip is not None else real_texture_scenes()
    count = count or len(base)
    if args.seed is not None:
        seeds = [args.seed + i for i in range(count)]
    else:
        seeds = ([config.seed for config in base] + [1000 + i for i in range(count)])[:count]
    height, width = frame_size(args.size, "--size") if args.size else (base[0].height, base[0].width)
    length = args.length or base[0].n_frames
    # From the set's first config, so that the real set keeps its texture clip.
    return [dataclasses.replace(base[0], height=height, width=width, n_frames=length, seed=seed) for seed in seeds]


def run(args: argparse.Namespace) -> int:
    from ..estimators.registry import EstimatorOptions
    from ..evaluation import runner, table
    from ..output.folder import refuse_input_files
    from .progress import FrameProgress

    inputs = [path for path in (args.davis, args.texture_clip) if path is not None]
    for option, path in (("--csv", args.csv), ("--json", args.json), ("--plot", args.plot)):
        if path is not None and not path.parent.is_dir():
            raise UsageError(f"{option}: folder '{path.parent}' does not exist; create it or choose another path.")
        if path is not None:
            refuse_input_files([path], inputs, option)
    if args.plot is not None:  # before the evaluation runs, not after it
        require("matplotlib", "plot")
    backends, strategies = _names(args.backends, "--backends"), _names(args.strategies, "--strategies")
    if args.davis is not None:
        from ..evaluation import davis

        if args.max_videos is not None and args.max_videos < 1:
            raise UsageError(f"--max-videos {args.max_videos} must be at least 1.")
        size = frame_size(args.davis_size, "--davis-size")
        count = len(davis.load_tapvid_davis(args.davis))
        count = min(count, args.max_videos or count)
        videos = runner.davis_pairs(davis.davis_videos(args.davis, args.query_mode, size, args.max_videos))
        dataset = str(args.davis)
        title = (
            f"TAP-Vid DAVIS, {count} videos at {size[1]}x{size[0]}, '{args.query_mode}' mode, thresholds at 256x256, "
            f"px columns at {size[1]}x{size[0]}"
        )
    else:
        configs = _scene_configs(args)
        count = len(configs)
        videos = runner.scene_videos(configs)
        c = configs[0]
        dataset = "scenes" if c.texture_clip is None else "real-scenes"
        kind = "generated scenes" if c.texture_clip is None else f"real-texture scenes ({Path(c.texture_clip).name})"
        title = f"{kind}: {count} x {c.width}x{c.height}, {c.n_frames} frames, '{args.query_mode}' mode"
    options = EstimatorOptions(device=args.device, precision=args.precision, weights_dir=args.weights)
    rows = runner.mft_rows(backends, strategies, options, args.occluded_above, args.quality)
    if args.ensembles:
        ensembles = _names(args.ensembles, "--ensembles")
        rows += runner.ensemble_rows(
            ensembles, _names(args.ensemble_strategies, "--ensemble-strategies"), options, args.occluded_above, args.quality
        )
    with FrameProgress("eval", unit="run") as progress:
        results = runner.run_rows(rows, videos, args.query_mode, progress=progress, n_videos=count)
    print(table.format_table(results, title, args.visibility))
    settings = {"dataset": dataset, "title": title, "query_mode": args.query_mode}
    if args.csv:
        table.write_csv(results, args.csv)
    if args.json:
        table.write_json(results, args.json, settings)
    if args.plot:
        table.plot(results, args.plot, title)
    return 0
