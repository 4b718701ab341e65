"""Node: run MFT from a reference frame over an IMAGE batch."""
from __future__ import annotations

import torch

from mft_propagate.errors import UsageError
from mft_propagate.estimators.registry import BACKENDS
from mft_propagate.tracking.build import QUALITIES

from .flows import FLOWS_TYPE, FlowSequence
from .progress import Progress
from .tensors import image_to_frames

class MFTTrack:
    """Tracks every pixel of the reference frame through the batch (MFT, in memory).

    Outputs the flows (MFT_FLOWS) and the per-frame occlusion on the reference grid (MASK:
    1 where the reference pixel is hidden or outside in that frame)."""

    @classmethod
    def INPUT_TYPES(cls):
        from mft_propagate.tracking.mft import STRATEGIES

        return {
            "required": {
                "images": ("IMAGE",),
                "reference": ("INT", {"default": 0, "min": 0, "max": 1_000_000, "tooltip": "index in the batch of the frame the edit is drawn on"}),
                "backend": (sorted(BACKENDS), {"default": "classical"}),
                "device": (["auto", "cpu", "cuda"], {"default": "auto"}),
                "strategy": (list(STRATEGIES), {"default": "mft", "tooltip": "mft: logarithmic frame gaps; direct: reference to each frame; chain: consecutive flows"}),
            },
            "optional": {
                "quality": (list(QUALITIES), {"default": "standard", "tooltip": "the backend's preset: draft (fastest), standard, best (slowest)"}),
                "occlusion_threshold": ("FLOAT", {"default": -1.0, "min": -1.0, "max": 1.0, "step": 0.01, "tooltip": "-1: the backend's published threshold"}),
                "first_frame_number": ("INT", {"default": 0, "min": 0, "max": 10_000_000, "tooltip": "source frame number of the batch's first image (names the EXRs)"}),
            },
        }

    RETURN_TYPES = (FLOWS_TYPE, "MASK")
    RETURN_NAMES = ("flows", "occlusion")
    FUNCTION = "track"
    CATEGORY = "MFT"
    DESCRIPTION = "Dense long-term tracking (MFT) of every pixel of the reference frame."

    def track(
        self,
        images,
        reference: int,
        backend: str,
        device: str,
        strategy: str,
        quality: str = "standard",
        occlusion_threshold: float = -1.0,
        first_frame_number: int = 0,
    ):
        from mft_propagate.estimators.registry import EstimatorOptions
        from mft_propagate.tracking.build import TrackerSpec, build_tracker

        frames = image_to_frames(images)
        if not 0 <= reference < len(frames):
            raise UsageError(f"reference {reference} is outside the batch of {len(frames)} images; use 0 to {len(frames) - 1}.")
        spec = TrackerSpec(
            backend=backend,
            quality=quality,
            strategy=strategy,
            occlusion_threshold=None if occlusion_threshold < 0 else float(occlusion_threshold),
            options=EstimatorOptions(device=device),
        )
        tracker = build_tracker(spec)
        threshold = tracker.occlusion_threshold

        n, (height, width) = len(frames), frames[0].shape[:2]
        flow = torch.zeros(n, 2, height, width)
        occlusion = torch.zeros(n, 1, height, width)
        sigma = torch.zeros(n, 1, height, width)
        progress = Progress(n)
        for done, (index, result) in enumerate(tracker.track(frames, reference=reference), start=1):
            flow[index], occlusion[index], sigma[index] = result.flow.cpu(), result.occlusion.cpu(), result.sigma.cpu()
            progress(done, n)
        flows = FlowSequence(
            flow=flow,
            occlusion=occlusion,
            sigma=sigma,
            reference=reference,
            frame_numbers=[first_frame_number + i for i in range(n)],
            backend=backend,
            occlusion_threshold=threshold,
            source="ComfyUI IMAGE batch",
        )
        return (flows, occlusion[:, 0].clone())
