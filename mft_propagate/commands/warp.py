"""`mft-propagate warp FLOWS_DIR --paint PAINT --out DIR`: carry reference-frame paint through the shot."""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from ..errors import UsageError
from .arguments import Subparsers, path_argument


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "warp",
        help="carry paint / a mask / a texture drawn on the reference frame to every frame of tracked flows",
        description="Warp what was drawn on the reference frame to every frame of FLOWS_DIR (the output of "
        "`mft-propagate track`), hidden where occluded; writes OUT/<paint>.<frame>.exr (premultiplied RGBA) "
        "and, with --plate, OUT/<paint>_over.<frame>.<ext> composited over the shot.",
    )
    parser.add_argument("flows", type=Path, metavar="FLOWS_DIR", help="folder with the per-frame flow EXRs of one shot")
    parser.add_argument(
        "--paint",
        action="append",
        required=True,
        metavar="[K=]PAINT",
        help="RGBA paint layer, single-channel mask, or RGB texture (with --matte); PNG, TIFF or EXR at the shot's size. "
        "With flows tracked from several references: K=PAINT for each painted keyframe K (repeat the option)",
    )
    parser.add_argument("--out", type=path_argument("--out"), required=True, metavar="DIR", help="output folder for the warped frames")
    parser.add_argument("--plate", type=Path, metavar="SOURCE", help="the shot (video or image sequence): also write the edit composited over it")
    parser.add_argument("--preview", type=path_argument("--preview"), metavar="MOVIE.mp4", help="also write an H.264 preview movie")
    parser.add_argument("--mode", default="flow", choices=("flow", "stmap"), help="flow: splat along the flows (default); stmap: look up through the STMap layer like a compositor")
    parser.add_argument("--alpha", default="auto", choices=("auto", "straight", "premultiplied"), help="the paint's alpha convention; auto: the file format's (PNG straight, EXR premultiplied)")
    parser.add_argument("--matte", type=Path, metavar="MATTE", help="separate matte (alpha) for an RGB texture")
    parser.add_argument("--occlusion-threshold", type=float, metavar="P", help="occlusion above which the paint is hidden (default: the tracker's, from the files)")
    parser.add_argument("--softness", type=float, metavar="S", help="width of the fade from visible to hidden above the threshold (default: automatic; 0: hard)")
    parser.add_argument("--format", default="exr", choices=("exr", "png"), help="exr: premultiplied half RGBA (default); png: 16-bit straight RGBA")
    parser.add_argument(
        "--colorspace",
        default="sRGB",
        metavar="NAME",
        help="colour space of 8/16-bit paint, video and PNG/JPEG plates and of PNG / preview outputs (an OpenColorIO name; "
        "default sRGB); EXR outputs are scene-linear Rec.709, EXR paint and plates are read as scene-linear",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace output files that exist")
    parser.add_argument("--device", default="auto", help="auto (GPU when there is one), cpu or cuda")
    parser.add_argument("--seam", type=float, default=2.0, metavar="R", help="several keyframes: the sigma ratio at which the surer keyframe takes 90%% of a pixel (default 2; docs/compositing.md)")
    parser.add_argument("--smoothing", type=int, default=2, metavar="H", help="several keyframes: frames on each side over which sigma is averaged before choosing (default 2)")
    parser.add_argument("--reach", type=int, default=4, metavar="PX", help="several keyframes: pixels within which a keyframe's paint gives it a say in the paint (default 4)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..composite.paint import AlphaWarning
    from ..composite.shot import WarpOptions, warp_shot
    from .progress import FrameProgress

    options = WarpOptions(
        mode=args.mode,
        alpha=args.alpha,
        matte=args.matte,
        occlusion_threshold=args.occlusion_threshold,
        softness=args.softness,
        format=args.format,
        overwrite=args.overwrite,
        device=args.device,
        colorspace=args.colorspace,
    )
    from ..composite.keyframes import BlendRule, KeyframeFlows, parse_paint_items, warp_keyframes

    paints = parse_paint_items(args.paint)
    keyframes = KeyframeFlows.open(args.flows)
    if keyframes is None and isinstance(paints, dict):
        paints = _single_reference_paint(args.flows, paints)
    elif keyframes is not None and not isinstance(paints, dict):
        raise UsageError(
            f"{args.flows} holds flows from several reference frames ({', '.join(map(str, keyframes.folders))}); "
            f"say which keyframe the paint was made on: --paint K={paints}."
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AlphaWarning)
        try:
            with FrameProgress("warp") as progress:
                if keyframes is not None:
                    rule = BlendRule(seam_ratio=args.seam, smoothing=args.smoothing, reach=args.reach)
                    summary = warp_keyframes(keyframes, paints, args.out, args.plate, args.preview, options, rule, progress)
                else:
                    summary = warp_shot(args.flows, paints, args.out, plate=args.plate, preview=args.preview, options=options, progress=progress)
        finally:
            for warning in caught:
                print(f"mft-propagate: warning: {warning.message}", file=sys.stderr)

    shown = sorted(summary.mean_alpha)
    print(f"warped {len(summary.edits)} frames in {summary.elapsed:.1f} s ({args.mode} mode)")
    print(f"  edit:      {summary.edits[0].parent / summary.edits[0].name.rsplit('.', 2)[0]}.####.{args.format}")
    if summary.composites:
        print(f"  composite: {summary.composites[0].parent / summary.composites[0].name.rsplit('.', 2)[0]}.####.{args.format}")
    if summary.preview:
        print(f"  preview:   {summary.preview}")
    relative = "the reference" if keyframes is None else "the keyframes' mean paint"
    print(f"  paint shown per frame (relative to {relative}): min {shown[0]:.2f}, median {shown[len(shown) // 2]:.2f}")
    return 0


def _single_reference_paint(flows_dir: Path, paints: dict[int, Path]) -> Path:
    """--paint K=PAINT for flows of one reference: fine when K is that reference."""
    from ..output.flows import FlowsFolder

    reference = FlowsFolder.open(flows_dir).reference_frame
    wrong = [k for k in paints if k != reference]
    if wrong:
        raise UsageError(
            f"--paint {wrong[0]}=... names a keyframe that was not tracked in {flows_dir} (its reference is {reference}); "
            f"paint on frame {reference} or track from frame {wrong[0]} too (--ref {','.join(map(str, sorted({reference, *paints})))})."
        )
    return paints[reference]
