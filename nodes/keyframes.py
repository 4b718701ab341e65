"""Nodes: track from several reference frames (keyframes) and warp one paint per keyframe,
each pixel taking the paint of the keyframe whose content is visible there with the lowest
sigma (the rule of mft_propagate.composite.keyframes)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from mft_propagate.composite.composite import unpremultiply
from mft_propagate.composite.shot import MODES
from mft_propagate.errors import UsageError
from mft_propagate.estimators.registry import BACKENDS
from mft_propagate.tracking.build import QUALITIES

from .flows import FlowSequence
from .progress import Progress
from .tensors import image_to_frames, paint_from_comfy

KEYFRAMES_TYPE = "MFT_KEYFRAMES"


@dataclass
class KeyframeSequences:
    """MFT_KEYFRAMES: one FlowSequence per reference, by batch index of the reference, ascending."""

    flows: dict[int, FlowSequence]

    def __len__(self) -> int:
        return len(next(iter(self.flows.values())))


class MFTTrackKeyframes:
    """Tracks every pixel of each reference frame through the batch (MFT, in memory); a pair
    two references need is estimated once."""

    @classmethod
    def INPUT_TYPES(cls):
        from mft_propagate.tracking.mft import STRATEGIES

        return {
            "required": {
                "images": ("IMAGE",),
                "references": ("STRING", {"default": "0", "tooltip": "batch indices of the keyframes, increasing, e.g. 0,80"}),
                "backend": (sorted(BACKENDS), {"default": "classical"}),
                "device": (["auto", "cpu", "cuda"], {"default": "auto"}),
                "strategy": (list(STRATEGIES), {"default": "mft"}),
            },
            "optional": {
                "quality": (list(QUALITIES), {"default": "standard"}),
                "first_frame_number": ("INT", {"default": 0, "min": 0, "max": 10_000_000, "tooltip": "source frame number of the batch's first image"}),
            },
        }

    RETURN_TYPES = (KEYFRAMES_TYPE,)
    RETURN_NAMES = ("keyframes",)
    FUNCTION = "track"
    CATEGORY = "MFT"
    DESCRIPTION = "Dense long-term tracking (MFT) from several keyframes, for MFT Warp Keyframes."

    def track(self, images, references: str, backend: str, device: str, strategy: str, quality: str = "standard", first_frame_number: int = 0):
        from mft_propagate.estimators.registry import EstimatorOptions
        from mft_propagate.keyframes import track_references
        from mft_propagate.output.references import parse_references
        from mft_propagate.tracking.build import TrackerSpec

        frames = image_to_frames(images)
        chosen = parse_references(references)
        spec = TrackerSpec(backend=backend, quality=quality, strategy=strategy, options=EstimatorOptions(device=device))
        threshold, results = track_references(frames, chosen, spec)
        n, (height, width) = len(frames), frames[0].shape[:2]
        tensors = {r: (torch.zeros(n, 2, height, width), torch.zeros(n, 1, height, width), torch.zeros(n, 1, height, width)) for r in chosen}
        progress = Progress(n * len(chosen))
        for done, (reference, index, result) in enumerate(results, start=1):
            flow, occlusion, sigma = tensors[reference]
            flow[index], occlusion[index], sigma[index] = result.flow.cpu(), result.occlusion.cpu(), result.sigma.cpu()
            progress(done, n * len(chosen))
        numbers = [first_frame_number + i for i in range(n)]
        flows = {
            r: FlowSequence(*tensors[r], reference=r, frame_numbers=numbers, backend=backend, occlusion_threshold=threshold, source="ComfyUI IMAGE batch")
            for r in chosen
        }
        return (KeyframeSequences(flows),)


class MFTWarpKeyframes:
    """Warps one paint per keyframe into every frame: per pixel the paint of the keyframe whose
    content is visible there with the lowest sigma, blended softly where they are about as sure.

    images / masks: one entry per keyframe, in the keyframes' order (or the whole batch: each
    keyframe's own entry is used). Outputs IMAGE (straight colour), MASK (alpha) and MASK
    keyframe: the chosen keyframe's position in the list divided by (count - 1), so 0 is the
    first and 1 the last (0 where no keyframe's content shows).
    """

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {
                "keyframes": (KEYFRAMES_TYPE,),
                "mode": (list(MODES), {"default": "flow"}),
            },
            "optional": {
                "images": ("IMAGE",),
                "masks": ("MASK",),
                "invert_mask": ("BOOLEAN", {"default": False, "tooltip": "the masks are 1 - alpha (as LoadImage outputs them)"}),
                "seam": ("FLOAT", {"default": 2.0, "min": 1.01, "max": 100.0, "step": 0.1, "tooltip": "sigma ratio at which the surer keyframe takes 90 %"}),
                "smoothing": ("INT", {"default": 2, "min": 0, "max": 50, "tooltip": "frames on each side over which sigma is averaged"}),
                "reach": ("INT", {"default": 4, "min": 0, "max": 100, "tooltip": "pixels within which a keyframe's paint gives it a say"}),
            },
        }

    RETURN_TYPES = ("IMAGE", "MASK", "MASK")
    RETURN_NAMES = ("image", "alpha", "keyframe")
    FUNCTION = "warp"
    CATEGORY = "MFT"
    DESCRIPTION = "Carry paint drawn on several keyframes through the shot, each pixel from the surest keyframe."

    def warp(self, keyframes: KeyframeSequences, mode: str, images=None, masks=None, invert_mask: bool = False, seam: float = 2.0, smoothing: int = 2, reach: int = 4):
        from mft_propagate.composite.keyframes import BlendRule, KeyframeView, blend_views, log_sigma, smoothing_window

        references = list(keyframes.flows)
        n = len(keyframes)
        first = next(iter(keyframes.flows.values()))
        height, width = first.height, first.width
        paints = {}
        for position, r in enumerate(references):
            image = None if images is None else _entry(images, position, r, len(references), n, "image")
            mask = None if masks is None else _entry(masks, position, r, len(references), n, "mask")
            if mask is not None and invert_mask:
                mask = 1.0 - mask
            paints[r] = paint_from_comfy(image, mask, (height, width))
        rule = BlendRule(seam_ratio=float(seam), smoothing=int(smoothing), reach=int(reach))
        logs = {r: log_sigma(flows.sigma) for r, flows in keyframes.flows.items()}
        colour = torch.zeros(n, height, width, 3)
        alpha = torch.zeros(n, height, width)
        chosen = torch.zeros(n, height, width)
        progress = Progress(n)
        for index in range(n):
            window = smoothing_window(index, 0, n - 1, rule.smoothing)
            views = []
            for r, flows in keyframes.flows.items():
                source_xy, stmap_alpha = flows.source_pixels_at(index) if mode == "stmap" else (None, None)
                views.append(KeyframeView(paints[r], flows.flow[index], flows.occlusion[index], logs[r][window].mean(dim=0), flows.occlusion_threshold, source_xy, stmap_alpha))
            edit, keyframe, _ = blend_views(views, references, rule, mode=mode)
            straight = unpremultiply(edit)
            colour[index] = straight[:3].permute(1, 2, 0).clamp(0.0, 1.0)
            alpha[index] = straight[3].clamp(0.0, 1.0)
            position = torch.zeros_like(keyframe[0])
            for k, r in enumerate(references):
                position[keyframe[0] == r] = k / max(1, len(references) - 1)
            chosen[index] = position
            progress(index + 1, n)
        return (colour, alpha, chosen)


def _entry(batch: torch.Tensor, position: int, reference: int, count: int, n_frames: int, what: str) -> torch.Tensor:
    """The keyframe's entry: position in a batch of one per keyframe, or its frame in a batch of the whole shot."""
    if batch.shape[0] == count:
        return batch[position]
    if batch.shape[0] == n_frames:
        return batch[reference]
    raise UsageError(
        f"the {what} batch has {batch.shape[0]} entries; give one {what} per keyframe ({count}) or one per frame ({n_frames})."
    )
