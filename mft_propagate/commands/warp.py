"""`mft-propagate warp FLOWS_DIR --paint PAINT --out DIR`: carry reference-frame paint through the shot."""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from .arguments import path_argument


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "warp",
        help="carry paint / a mask / a texture drawn on the reference frame to every frame of tracked flows",
        description="Warp what was drawn on the reference frame to every frame of FLOWS_DIR (the output of "
        "`mft-propagate track`), hidden where occluded; writes OUT/<paint>.<frame>.exr (premultiplied RGBA) "
        "and, with --plate, OUT/<paint>_over.<frame>.<ext> composited over the shot.",
    )
    parser.add_argument("flows", type=Path, metavar="FLOWS_DIR", help="folder with the per-frame flow EXRs of one shot")
    parser.add_argument("--paint", type=Path, required=True, metavar="PAINT", help="RGBA paint layer, single-channel mask, or RGB texture (with --matte); PNG, TIFF or EXR at the shot's size")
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
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AlphaWarning)
        try:
            with FrameProgress("warp") as progress:
                summary = warp_shot(args.flows, args.paint, args.out, plate=args.plate, preview=args.preview, options=options, progress=progress)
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
    print(f"  paint shown per frame (relative to the reference): min {shown[0]:.2f}, median {shown[len(shown) // 2]:.2f}")
    return 0
