"""The `warp` job: paint made on the reference frame, carried to every frame of a tracked shot,
written per frame, optionally over the plate and as a preview movie."""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..device import resolve_device
from ..errors import UsageError
from ..frames import FrameSource, ImageSequence, open_source
from ..output.folder import refuse_input_files, refuse_input_folder
from ..output.stmap import stmap_to_pixels
from ..output.flows import FlowsFolder
from .colour import DISPLAY_DEFAULT, check_colorspace, linear_paint, to_linear
from .composite import over
from .images import FORMATS, display_uint8, image_path, write_layers, write_rgb, write_rgba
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
    options = checked_options(options)
    device = resolve_device(options.device)
    flows = FlowsFolder.open(flows_dir)
    flows.require(("stmap",) if options.mode == "stmap" else ("flow", "occlusion"), f"warp --mode {options.mode}")
    threshold = warp_threshold(flows.occlusion_threshold, options)
    paint = paint_for(paint, options, flows)
    rgba = torch.from_numpy(linear_rgba(paint, options.colorspace)).to(device)

    def carry(number: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        frame = flows.read(number)
        if options.mode == "stmap":
            return warp_stmap(rgba, stmap_to_pixels(frame.stmap.to(device)), frame.stmap_alpha.to(device)), {}
        seen = occlusion_alpha(frame.result.occlusion.to(device), threshold, options.softness)
        return warp_forward(rgba, frame.result.flow.to(device), seen), {}

    shot = ShotOutputs(flows.folder, flows.frame_numbers, (flows.height, flows.width), [flows.path(n) for n in flows.frame_numbers])
    return write_shot(shot, carry, [paint], paint.path.stem, out_dir, plate, preview, options, progress)


def checked_options(options: WarpOptions | None) -> WarpOptions:
    """The options (default WarpOptions()), UsageError for an unknown mode or format."""
    options = options or WarpOptions()
    if options.mode not in MODES:
        raise UsageError(f"unknown warp mode '{options.mode}'; use flow or stmap.")
    if options.format not in FORMATS:
        raise UsageError(f"unknown output format '{options.format}'; use exr or png.")
    return replace(options, colorspace=check_colorspace(options.colorspace))


def warp_threshold(tracked: float, options: WarpOptions) -> float:
    """The occlusion threshold to warp with (the option, else the tracker's), checked with the softness."""
    threshold = tracked if options.occlusion_threshold is None else options.occlusion_threshold
    if not 0.0 <= threshold <= 1.0 or (options.softness is not None and not 0.0 <= options.softness <= 1.0):
        raise UsageError("--occlusion-threshold and --softness are probabilities; give values in [0, 1].")
    return threshold


def linear_rgba(paint: Paint, colorspace: str) -> np.ndarray:
    """The paint's (4, H, W) premultiplied RGBA in scene-linear light, as the warp carries it:
    float paint as stored, display-referred paint decoded from `colorspace`."""
    return paint.rgba if paint.linear else linear_paint(paint.rgba, colorspace)


def paint_for(paint: Path | str | Paint, options: WarpOptions, flows: FlowsFolder) -> Paint:
    """The paint loaded (load_paint with the options' alpha and matte), checked to have the flows' size."""
    if not isinstance(paint, Paint):
        paint = load_paint(paint, alpha=options.alpha, matte=options.matte)
    if (paint.height, paint.width) != (flows.height, flows.width):
        raise UsageError(
            f"the paint {paint.path} is {paint.width}x{paint.height} but the flows in {flows.folder} are "
            f"{flows.width}x{flows.height}; paint on the reference frame at the shot's size."
        )
    return paint


@dataclass
class ShotOutputs:
    """What write_shot needs to know of the tracked shot: the flows folder (never written
    to), its frame numbers, (height, width), and every flow file (never overwritten)."""

    folder: Path
    frame_numbers: list[int]
    size: tuple[int, int]
    flow_files: list[Path]


# One frame's edit: (4, H, W) premultiplied RGBA and more EXR layers by name ((1, H, W) each).
Carry = Callable[[int], "tuple[torch.Tensor, dict[str, torch.Tensor]]"]


def write_shot(
    shot: ShotOutputs,
    carry: Carry,
    paints: list[Paint],
    stem: str,
    out_dir: Path | str,
    plate: Path | str | None,
    preview: Path | str | None,
    options: WarpOptions,
    progress: Callable[[int, int], None] | None,
    layers: bool = False,
) -> WarpSummary:
    """Write carry(n) for every frame n as OUT/<stem>.<frame>.<ext> (its extra layers in the
    EXR; with --format png in OUT/<stem>_layers.<frame>.exr), with the plate the composites,
    and the preview; everything about the outputs is checked before the first file is written.
    mean_alpha is relative to the mean alpha sum of the paints."""
    height, width = shot.size
    plate_frames, plate_index = _open_plate(plate, shot) if plate is not None else (None, {})
    out_dir = Path(out_dir)
    if out_dir.resolve() == shot.folder.resolve():
        raise UsageError(f"--out {out_dir} is the flows folder; write the warped frames to another folder.")
    inputs = [p.path for p in paints] + ([options.matte] if options.matte else []) + (plate_frames.files if plate_frames is not None else [])
    refuse_input_folder(out_dir, inputs)
    if preview is not None:
        refuse_input_files([preview], inputs + shot.flow_files, "--preview")
    edits = [image_path(out_dir, stem, n, options.format) for n in shot.frame_numbers]
    composites = [image_path(out_dir, f"{stem}_over", n, options.format) for n in shot.frame_numbers] if plate_frames is not None else []
    # with PNG edits, carry's extra layers (`layers`: it has some) go to EXRs beside them
    layer_files = [image_path(out_dir, f"{stem}_layers", n, "exr") for n in shot.frame_numbers] if layers and options.format == "png" else []
    _check_outputs(edits + composites + layer_files + ([Path(preview)] if preview else []), options.overwrite)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"could not create the output folder {out_dir} ({exc.strerror or exc}); choose another --out.") from None

    start = time.perf_counter()
    grey = None
    reference_alpha = max(sum(float(p.rgba[3].sum()) for p in paints) / len(paints), 1e-12)
    mean_alpha = []
    movie = PreviewWriter(preview, width, height, getattr(plate_frames, "fps", None)) if preview else None
    try:
        for done, number in enumerate(shot.frame_numbers, start=1):
            edit, extra = carry(number)
            if options.format == "exr":
                write_rgba(edits[done - 1], edit, options.colorspace, extra)
            else:
                write_rgba(edits[done - 1], edit, options.colorspace)
                if layer_files:
                    write_layers(layer_files[done - 1], extra)
            mean_alpha.append(float(edit[3].sum()) / reference_alpha)
            if plate_frames is not None:
                background = torch.from_numpy(plate_linear(plate_frames, plate_index[number], options.colorspace)).to(edit.device).permute(2, 0, 1)
                shown = over(edit, background)
                write_rgb(composites[done - 1], shown, options.colorspace)
            else:
                if grey is None:
                    display_grey = np.full((height, width, 3), _PREVIEW_BACKGROUND, np.float32)
                    grey = torch.from_numpy(to_linear(display_grey, options.colorspace)).permute(2, 0, 1).to(edit.device)
                shown = over(edit, grey)
            if movie is not None:
                movie.write(display_uint8(shown.permute(1, 2, 0).cpu().numpy(), options.colorspace))
            if progress is not None:
                progress(done, len(shot.frame_numbers))
    except BaseException:
        if movie is not None:
            movie.discard()
        raise
    written_preview = movie.close() if movie is not None else None
    return WarpSummary(edits, composites, written_preview, mean_alpha, time.perf_counter() - start)


def _open_plate(plate: Path | str, flows: ShotOutputs):
    """The plate as a frame source and its index of each of the flows' frame numbers."""
    source = open_source(Path(plate))
    height, width = flows.size
    if (source.height, source.width) != (height, width):
        raise UsageError(
            f"the plate {plate} is {source.width}x{source.height} but the flows are {width}x{height}; "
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
