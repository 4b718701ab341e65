"""Nodes: carry an IMAGE / MASK drawn on the reference frame to every frame, occlusion-aware,
as IMAGE + MASK (short shots) or streamed to files and a movie (any length)."""
from __future__ import annotations

from pathlib import Path

import torch

from mft_propagate.composite.composite import unpremultiply
from mft_propagate.composite.shot import MODES
from mft_propagate.composite.warp import occlusion_alpha, warp_forward, warp_stmap
from mft_propagate.errors import UsageError
from mft_propagate.output.stmap import stmap_to_pixels

from .comfy import CATEGORY, DEVICES, node_errors, output_folder, torch_device
from .flows import FLOWS_TYPE, FlowSequence
from .progress import Progress
from .source import SOURCE_TYPE, SourceHandle
from .tensors import paint_from_comfy, pick_reference

# What a MASK input means. ComfyUI's LoadImage / LoadImageMask (alpha channel) output
# 1 - alpha, so a logo loaded with LoadImage is 0 on the logo; the default follows that.
MASK_COMFY = "1 - alpha (LoadImage)"
MASK_ALPHA = "alpha (1 = paint)"
MASK_CONVENTIONS = (MASK_COMFY, MASK_ALPHA)
_MASK_TIP = (
    "which parts of the image to carry. '1 - alpha (LoadImage)': the MASK output of ComfyUI's LoadImage, "
    "0 where the loaded picture is opaque (the logo), 1 where it is transparent; 'alpha (1 = paint)': 1 on "
    "what to carry, e.g. a mask drawn or segmented as the subject"
)


def _paint_inputs(extra: dict | None = None) -> dict:
    optional = {
        "image": ("IMAGE", {"tooltip": "the paint / texture drawn on the reference frame: one image, or a batch with one per frame (the reference frame's is used)"}),
        "mask": ("MASK", {"tooltip": "the paint's coverage; see mask_is"}),
        "mask_is": (list(MASK_CONVENTIONS), {"default": MASK_COMFY, "tooltip": _MASK_TIP}),
        "occlusion_threshold": ("FLOAT", {"default": -1.0, "min": -1.0, "max": 1.0, "step": 0.01, "tooltip": "flow mode: occlusion above which the edit is hidden; -1: the tracker's threshold"}),
        "softness": ("FLOAT", {"default": -1.0, "min": -1.0, "max": 1.0, "step": 0.01, "tooltip": "flow mode: width of the fade from visible to hidden; -1: automatic, 0: hard"}),
    }
    optional.update(extra or {})
    return {
        "required": {
            "flows": (FLOWS_TYPE, {"tooltip": "flows from MFT Track or MFT Read Flows"}),
            "mode": (list(MODES), {"default": "flow", "tooltip": "flow: splat reference pixels along the flow; stmap: look up through the STMap, as a compositor does"}),
        },
        "optional": optional,
    }


def _paint(flows: FlowSequence, image: torch.Tensor | None, mask: torch.Tensor | None, mask_is: str) -> torch.Tensor:
    """(4, H, W) premultiplied RGBA of what was drawn on the reference frame, in ComfyUI's
    encoding (display-referred, as IMAGE is)."""
    if mask_is not in MASK_CONVENTIONS:
        raise UsageError(f"mask_is '{mask_is}' is not one of: {', '.join(MASK_CONVENTIONS)}.")
    n = len(flows)
    picked_image = None if image is None else pick_reference(image, flows.reference, n, "image")
    picked_mask = None if mask is None else pick_reference(mask, flows.reference, n, "mask")
    if picked_mask is not None and mask_is == MASK_COMFY:
        picked_mask = 1.0 - picked_mask
    return paint_from_comfy(picked_image, picked_mask, (flows.height, flows.width))


class MFTWarp:
    """Warps what was drawn on the reference frame into every frame of the flows.

    Outputs IMAGE (straight colour, black where nothing shows) and MASK (alpha: 1 where the
    edit shows, 0 where it is hidden or the content is new), ready for ImageCompositeMasked
    over the plate. Both are whole-shot batches in memory (float32: about 15 MB a 720p
    frame); for long shots use MFT Warp To Video, which streams.
    """

    @classmethod
    def INPUT_TYPES(cls):
        return _paint_inputs()

    RETURN_TYPES = ("IMAGE", "MASK")
    RETURN_NAMES = ("image", "alpha")
    OUTPUT_TOOLTIPS = ("the edit in each frame (straight colour)", "where the edit shows in each frame (1 = shown)")
    FUNCTION = "warp"
    CATEGORY = CATEGORY
    DESCRIPTION = "Carry paint / masks drawn on the reference frame through the shot, hidden where occluded."

    def warp(
        self,
        flows: FlowSequence,
        mode: str,
        image: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        mask_is: str = MASK_COMFY,
        occlusion_threshold: float = -1.0,
        softness: float = -1.0,
    ):
        with node_errors():
            flows.folder.require(("stmap",) if mode == "stmap" else ("flow", "occlusion"), f"MFT Warp in {mode} mode")
            paint = _paint(flows, image, mask, mask_is)
            threshold = flows.occlusion_threshold if occlusion_threshold < 0 else float(occlusion_threshold)
            fade = None if softness < 0 else float(softness)
            n = len(flows)
            colour = torch.zeros(n, flows.height, flows.width, 3)
            alpha = torch.zeros(n, flows.height, flows.width)
            progress = Progress(n)
            for index in range(n):
                frame = flows.frame(index)
                if mode == "stmap":
                    warped = warp_stmap(paint, stmap_to_pixels(frame.stmap), frame.stmap_alpha)
                else:
                    warped = warp_forward(paint, frame.result.flow, occlusion_alpha(frame.result.occlusion, threshold, fade))
                straight = unpremultiply(warped)
                colour[index] = straight[:3].permute(1, 2, 0).clamp(0.0, 1.0)
                alpha[index] = straight[3].clamp(0.0, 1.0)
                progress(index + 1, n)
        return (colour, alpha)


class MFTWarpToVideo:
    """Warps what was drawn on the reference frame through the shot and streams the result to
    files, one frame at a time (memory stays flat for any length): the edit per frame
    (EXR: scene-linear, premultiplied; PNG: `colorspace`, straight alpha), with a plate the
    edit over the plate, and an H.264 movie of it. The same files as `mft-propagate warp`."""

    @classmethod
    def INPUT_TYPES(cls):
        from mft_propagate.composite.colour import DISPLAY_DEFAULT
        from mft_propagate.composite.images import FORMATS

        return _paint_inputs(
            {
                "plate": (SOURCE_TYPE, {"tooltip": "the shot from MFT Load Frames: also write the edit over it"}),
                "folder": ("STRING", {"default": "mft_warp", "tooltip": "output folder; a relative folder is inside ComfyUI's output folder"}),
                "name": ("STRING", {"default": "paint", "tooltip": "file name stem: <name>.<frame>.<format>, <name>_over.<frame>.<format>, <name>.mp4"}),
                "format": (list(FORMATS), {"default": "exr", "tooltip": "exr: scene-linear half float for compositing; png: 16-bit in the colorspace"}),
                "colorspace": ("STRING", {"default": DISPLAY_DEFAULT, "tooltip": "colour space of the image and plate (ComfyUI images are sRGB), an OpenColorIO name; EXRs are written in scene-linear Rec.709"}),
                "save_video": ("BOOLEAN", {"default": True, "tooltip": "also write <name>.mp4 (H.264) of the edit over the plate (or over grey)"}),
                "device": (list(DEVICES), {"default": "auto", "tooltip": "auto: ComfyUI's device; or cpu, cuda, mps"}),
                "overwrite": ("BOOLEAN", {"default": False, "tooltip": "replace output files that already exist"}),
            }
        )

    RETURN_TYPES = ("STRING", "STRING")
    RETURN_NAMES = ("folder", "video")
    OUTPUT_TOOLTIPS = ("the folder of the per-frame files", "the movie's path (empty when save_video is off)")
    FUNCTION = "warp"
    CATEGORY = CATEGORY
    OUTPUT_NODE = True
    DESCRIPTION = "Carry the edit through the shot and save it per frame and as a movie, streaming (long shots)."

    def warp(
        self,
        flows: FlowSequence,
        mode: str,
        image: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        mask_is: str = MASK_COMFY,
        occlusion_threshold: float = -1.0,
        softness: float = -1.0,
        plate: SourceHandle | None = None,
        folder: str = "mft_warp",
        name: str = "paint",
        format: str = "exr",
        colorspace: str = "sRGB",
        save_video: bool = True,
        device: str = "auto",
        overwrite: bool = False,
    ):
        from mft_propagate.composite.paint import Paint
        from mft_propagate.composite.shot import WarpOptions, warp_shot

        with node_errors():
            stem = name.strip()
            if not stem or "/" in stem or "." in stem:
                raise UsageError(f"the name '{name}' cannot be a file name stem; use letters, digits, '_' or '-'.")
            out = output_folder(folder)
            rgba = _paint(flows, image, mask, mask_is)
            paint = Paint(rgba.numpy(), "rgba", Path(stem), linear=False)
            options = WarpOptions(
                mode=mode,
                occlusion_threshold=None if occlusion_threshold < 0 else float(occlusion_threshold),
                softness=None if softness < 0 else float(softness),
                format=format,
                overwrite=overwrite,
                device=torch_device(device),
                colorspace=colorspace,
            )
            summary = warp_shot(
                flows.path,
                paint,
                out,
                plate=plate.path if plate is not None else None,
                preview=out / f"{stem}.mp4" if save_video else None,
                options=options,
                progress=Progress(len(flows)),
            )
        return (str(out.resolve()), str(summary.preview.resolve()) if summary.preview else "")
