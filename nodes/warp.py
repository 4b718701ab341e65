"""Node: carry an IMAGE / MASK drawn on the reference frame to every frame, occlusion-aware."""
from __future__ import annotations

import torch

from mft_propagate.composite.composite import unpremultiply
from mft_propagate.composite.shot import MODES
from mft_propagate.composite.warp import occlusion_alpha, warp_forward, warp_stmap

from .flows import FLOWS_TYPE, FlowSequence
from .progress import Progress
from .tensors import paint_from_comfy, pick_reference


class MFTWarp:
    """Warps what was drawn on the reference frame into every frame of the flows.

    image: colour (one entry, or the whole batch: the reference frame's entry is used);
    mask: its alpha, 1 = paint (ComfyUI's LoadImage gives 1 - alpha: set invert_mask).
    Outputs IMAGE (straight colour, black where nothing shows) and MASK (alpha: 0 where the
    edit is hidden or the content is new), ready for ImageCompositeMasked over the plate.
    """

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {
                "flows": (FLOWS_TYPE,),
                "mode": (list(MODES), {"default": "flow", "tooltip": "flow: splat reference pixels along the flow; stmap: look up through the STMap"}),
            },
            "optional": {
                "image": ("IMAGE",),
                "mask": ("MASK",),
                "invert_mask": ("BOOLEAN", {"default": False, "tooltip": "the mask is 1 - alpha (as LoadImage outputs it)"}),
                "occlusion_threshold": ("FLOAT", {"default": -1.0, "min": -1.0, "max": 1.0, "step": 0.01, "tooltip": "flow mode: occlusion above which the edit is hidden; -1: the tracker's threshold"}),
                "softness": ("FLOAT", {"default": -1.0, "min": -1.0, "max": 1.0, "step": 0.01, "tooltip": "flow mode: width of the fade from visible to hidden; -1: automatic, 0: hard"}),
            },
        }

    RETURN_TYPES = ("IMAGE", "MASK")
    RETURN_NAMES = ("image", "alpha")
    FUNCTION = "warp"
    CATEGORY = "MFT"
    DESCRIPTION = "Carry paint / masks drawn on the reference frame through the shot, hidden where occluded."

    def warp(
        self,
        flows: FlowSequence,
        mode: str,
        image: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        invert_mask: bool = False,
        occlusion_threshold: float = -1.0,
        softness: float = -1.0,
    ):
        n = len(flows)
        picked_image = None if image is None else pick_reference(image, flows.reference, n, "image")
        picked_mask = None if mask is None else pick_reference(mask, flows.reference, n, "mask")
        if picked_mask is not None and invert_mask:
            picked_mask = 1.0 - picked_mask
        paint = paint_from_comfy(picked_image, picked_mask, (flows.height, flows.width))
        threshold = flows.occlusion_threshold if occlusion_threshold < 0 else float(occlusion_threshold)
        fade = None if softness < 0 else float(softness)

        colour = torch.zeros(n, flows.height, flows.width, 3)
        alpha = torch.zeros(n, flows.height, flows.width)
        progress = Progress(n)
        for index in range(n):
            if mode == "stmap":
                source_xy, stmap_alpha = flows.source_pixels_at(index)
                warped = warp_stmap(paint, source_xy, stmap_alpha)
            else:
                seen = occlusion_alpha(flows.occlusion[index], threshold, fade)
                warped = warp_forward(paint, flows.flow[index], seen)
            straight = unpremultiply(warped)
            colour[index] = straight[:3].permute(1, 2, 0).clamp(0.0, 1.0)
            alpha[index] = straight[3].clamp(0.0, 1.0)
            progress(index + 1, n)
        return (colour, alpha)
