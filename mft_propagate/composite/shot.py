"""The `warp` job: paint made on the reference frame, carried to every frame of a tracked shot,
written per frame, optionally over the plate and as a preview movie."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..device import resolve_device
from ..errors import UsageError
from ..frames import FrameSource, ImageSequence, open_source
from ..output.folder import refuse_input_files, refuse_input_folder
from ..output.stmap import stmap_to_pixels
from .colour import DISPLAY_DEFAULT, check_colorspace, linear_paint, to_linear
from .composite import over
from .flows import FlowsFolder
from .images import FORMATS, display_uint8, image_path, write_rgb, write_rgba
from .paint import Paint, load_paint
from .preview import PreviewWriter
from .warp import occlusion_alpha, warp_forward, warp_stmap

MODES = ("flow", "stmap")
# Without a plate the preview shows the edit over mid grey (display code value 0.5), where
# black and white paint both show.
_PREVIEW_BACKGROUND = 0.5


@dataclass
class WarpOptions:
    """How `warp_shot` carries the paint.

    mode: 'flow' splats the reference pixels along flow.u/v with the visibility from
        occlusion.Y; 'stmap' looks the paint up through stmap.R/G and multiplies by stmap.A
        (what a compositor's STMap node does; threshold and softness do not apply).
    alpha, matte: the paint's alpha convention and optional separate matte (see load_paint).
    occlusion_threshold: occlusion probability above which a reference pixel counts as
        hidden; None takes the tracker's own (the files' mftPropagate/occlusionThreshold).
    softness: width of the fade from visible to hidden above the threshold; None takes
        min(threshold, 1 - threshold), 0 cuts hard.
    format: 'exr' writes the edit as premultiplied HALF RGBA, 'png' as 16-bit straight RGBA;
        composites over the plate follow it (HALF RGB / 8-bit RGB).
    overwrite: replace output files that exist.
    device: where the warping runs: 'auto' (a CUDA GPU when there is one), 'cpu' or 'cuda'.
    colorspace: the colour space of display-referred inputs (8/16-bit paint, video / PNG /
        JPEG plates) and of the PNG and movie outputs, an OpenColorIO name (composite.colour);
        the warp itself and every EXR it writes are scene-linear Rec.709, float EXR plates
        and paint are read as scene-linear.
    """

    mode: str = "flow"
    alpha: str = "auto"
    matte: Path | None = None
    occlusion_threshold: float | None = None
    softness: float | None = None
    format: str = "exr"
    overwrite: bool = False
    device: str = "auto"
    colorspace: str = DISPLAY_DEFAULT


@dataclass
class WarpSummary:
    """What a run wrote. edits / composites: the files in frame order (composites empty
    without a plate); mean_alpha: the edit's mean alpha per frame, relative to the
    reference frame's (1.0 = all of the paint shows)."""

    edits: list[Path]
    composites: list[Path]
    preview: Path | None
    mean_alpha: list[float]
    elapsed: float


def warp_shot(
    flows_dir: Path | str,
    paint: Path | str | Paint,
    out_dir: Path | str,
    plate: Path | str | None = None,
    preview: Path | str | None = None,
    options: WarpOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> WarpSummary:
    """Warp the paint to every frame of `flows_dir` and write OUT/<paint>.<frame>.<ext>.

    With `plate` (the shot: a video or image sequence with the flows' frame numbers) also
    OUT/<paint>_over.<frame>.<ext>, the edit over the plate; with `preview` an H.264 movie of
    the composites (or of the edit over grey). Everything is checked before the first file
    is written: sizes of flows, paint and plate, the flows folder's completeness and
    consistency, the options. progress(done, total) is called after each frame.
    """
    options = options or WarpOptions()
    if options.mode not in MODES:
        raise UsageError(f"unknown warp mode '{options.mode}'; use flow or stmap.")
    if options.format not in FORMATS:
        raise UsageError(f"unknown output format '{options.format}'; use exr or png.")
    device = resolve_device(options.device)
    colorspace = check_colorspace(options.colorspace)
    flows = FlowsFolder.open(flows_dir)
    flows.require(("stmap",) if options.mode == "stmap" else ("flow", "occlusion"), f"warp --mode {options.mode}")
    threshold = flows.occlusion_threshold if options.occlusion_threshold is None else options.occlusion_threshold
    if not 0.0 <= threshold <= 1.0 or (options.softness is not None and not 0.0 <= options.softness <= 1.0):
        raise UsageError("--occlusion-threshold and --softness are probabilities; give values in [0, 1].")
    if not isinstance(paint, Paint):
        paint = load_paint(paint, alpha=options.alpha, matte=options.matte)
    if (paint.height, paint.width) != (flows.height, flows.width):
        raise UsageError(
            f"the paint {paint.path} is {paint.width}x{paint.height} but the flows in {flows.folder} are "
            f"{flows.width}x{flows.height}; paint on the reference frame at the shot's size."
        )
    plate_frames, plate_index = _open_plate(plate, flows) if plate is not None else (None, {})
    out_dir = Path(out_dir)
    if out_dir.resolve() == flows.folder.resolve():
        raise UsageError(f"--out {out_dir} is the flows folder; write the warped frames to another folder.")
    inputs = [paint.path, *([options.matte] if options.matte else []), *(plate_frames.files if plate_frames is not None else [])]
    refuse_input_folder(out_dir, inputs)
    if preview is not None:
        refuse_input_files([preview], inputs + [flows.path(n) for n in flows.frame_numbers], "--preview")
    stem = paint.path.stem
    edits = [image_path(out_dir, stem, n, options.format) for n in flows.frame_numbers]
    composites = [image_path(out_dir, f"{stem}_over", n, options.format) for n in flows.frame_numbers] if plate_frames is not None else []
    _check_outputs(edits + composites + ([Path(preview)] if preview else []), options.overwrite)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"could not create the output folder {out_dir} ({exc.strerror or exc}); choose another --out.") from None

    start = time.perf_counter()
    rgba = torch.from_numpy(paint.rgba if paint.linear else linear_paint(paint.rgba, colorspace)).to(device)
    grey = torch.from_numpy(to_linear(np.full((flows.height, flows.width, 3), _PREVIEW_BACKGROUND, np.float32), colorspace))
    grey = grey.permute(2, 0, 1).to(device)
    reference_alpha = max(float(rgba[3].sum()), 1e-12)
    mean_alpha = []
    movie = PreviewWriter(preview, flows.width, flows.height, getattr(plate_frames, "fps", None)) if preview else None
    try:
        for done, number in enumerate(flows.frame_numbers, start=1):
            frame = flows.read(number)
            if options.mode == "stmap":
                edit = warp_stmap(rgba, stmap_to_pixels(frame.stmap.to(device)), frame.stmap_alpha.to(device))
            else:
                seen = occlusion_alpha(frame.result.occlusion.to(device), threshold, options.softness)
                edit = warp_forward(rgba, frame.result.flow.to(device), seen)
            write_rgba(edits[done - 1], edit, colorspace)
            mean_alpha.append(float(edit[3].sum()) / reference_alpha)
            if plate_frames is not None:
                background = torch.from_numpy(plate_linear(plate_frames, plate_index[number], colorspace)).to(device).permute(2, 0, 1)
                shown = over(edit, background)
                write_rgb(composites[done - 1], shown, colorspace)
            else:
                shown = over(edit, grey)
            if movie is not None:
                movie.write(display_uint8(shown.permute(1, 2, 0).cpu().numpy(), colorspace))
            if progress is not None:
                progress(done, len(flows))
    except BaseException:
        if movie is not None:
            movie.discard()
        raise
    written_preview = movie.close() if movie is not None else None
    return WarpSummary(edits, composites, written_preview, mean_alpha, time.perf_counter() - start)


def _open_plate(plate: Path | str, flows: FlowsFolder):
    """The plate as a frame source and its index of each of the flows' frame numbers."""
    source = open_source(Path(plate))
    if (source.height, source.width) != (flows.height, flows.width):
        raise UsageError(
            f"the plate {plate} is {source.width}x{source.height} but the flows are {flows.width}x{flows.height}; "
            "give the shot that was tracked, at its size."
        )
    index = {int(n): i for i, n in enumerate(source.frame_numbers)}
    absent = [n for n in flows.frame_numbers if n not in index]
    if absent:
        numbers = list(source.frame_numbers)
        raise UsageError(
            f"the plate {plate} has frames {numbers[0]}-{numbers[-1]} but the flows cover "
            f"{flows.frame_numbers[0]}-{flows.frame_numbers[-1]}; give the shot that was tracked."
        )
    return source, index


def _check_outputs(paths: list[Path], overwrite: bool) -> None:
    existing = [p for p in paths if p.exists()]
    if existing and not overwrite:
        raise UsageError(
            f"{existing[0]} already exists ({len(existing)} of the outputs do); pass --overwrite to replace them."
        )



def plate_linear(plate: FrameSource, index: int, colorspace: str = DISPLAY_DEFAULT) -> np.ndarray:
    """Frame `index` of the plate as (H, W, 3) float32 scene-linear Rec.709: a float image
    sequence (EXR) as stored, unclipped; anything else (video, 8/16-bit images, decoded to
    display code values) decoded from `colorspace`."""
    if isinstance(plate, ImageSequence) and plate.is_float(index):
        return plate.float_pixels(index)
    return to_linear(plate[index].astype(np.float32) / 255.0, colorspace)
