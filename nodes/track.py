"""Node: run MFT from a reference frame over a shot, writing the flows as EXRs read per frame."""
from __future__ import annotations

from pathlib import Path

import torch

from mft_propagate.errors import UsageError
from mft_propagate.estimators.registry import BACKENDS
from mft_propagate.tracking.build import QUALITIES

from .comfy import CATEGORY, DEVICES, node_errors, output_folder, scratch_folder, torch_device, weights_dir
from .flows import FLOWS_TYPE, FlowSequence
from .progress import Progress
from .source import IMAGE_BATCH, SOURCE_TYPE, ImageBatchSource, SourceHandle


class MFTTrack:
    """Tracks every pixel of the reference frame through the shot (MFT) with the command
    line's pipeline: frames are decoded (or, for an IMAGE batch, converted) one at a time and
    each frame's result goes straight to its EXR, so memory stays flat whatever the length.

    Give `source` (from MFT Load Frames: the long-shot path) or `images` (an IMAGE batch).
    The flows (MFT_FLOWS) are a handle on those EXRs, in ComfyUI's temp folder unless
    `folder` names one; MFT Occlusion Mask turns them into MASK."""

    @classmethod
    def INPUT_TYPES(cls):
        from mft_propagate.tracking.mft import STRATEGIES

        return {
            "required": {
                "reference": ("INT", {"default": 0, "min": 0, "max": 1_000_000, "tooltip": "position of the frame the edit is drawn on among the frames given (0 = the first)"}),
                "backend": (sorted(BACKENDS), {"default": "classical", "tooltip": "classical and classical-wide need no weights; raft, roma, dkm look for theirs in ComfyUI's models/mft_propagate folder first"}),
                "device": (list(DEVICES), {"default": "auto", "tooltip": "auto: ComfyUI's device (honours --cpu); or cpu, cuda, mps"}),
                "strategy": (list(STRATEGIES), {"default": "mft", "tooltip": "mft: logarithmic frame gaps; direct: reference to each frame; chain: consecutive flows"}),
            },
            "optional": {
                "source": (SOURCE_TYPE, {"tooltip": "the shot from MFT Load Frames, decoded on demand (use this for long shots)"}),
                "images": ("IMAGE", {"tooltip": "or an IMAGE batch (used when no source is connected)"}),
                "quality": (list(QUALITIES), {"default": "standard", "tooltip": "the backend's preset: draft (fastest), standard, best (slowest)"}),
                "scale": ("FLOAT", {"default": 1.0, "min": 0.05, "max": 1.0, "step": 0.05, "tooltip": "estimate at this fraction of the resolution (faster); the flows still describe the full frame"}),
                "precision": (["fp32", "fp16", "bf16"], {"default": "fp32", "tooltip": "network precision on a GPU (neural backends); the CPU always computes in fp32"}),
                "occlusion_threshold": ("FLOAT", {"default": -1.0, "min": -1.0, "max": 1.0, "step": 0.01, "tooltip": "occlusion probability above which a chain is rejected; -1: the backend's published threshold"}),
                "first_frame_number": ("INT", {"default": 0, "min": 0, "max": 10_000_000, "tooltip": "images only: source frame number of the batch's first image (numbers the EXRs)"}),
                "source_name": ("STRING", {"default": "", "tooltip": "images only: the clip the batch came from, recorded as mftPropagate/source in the EXRs; empty: 'ComfyUI IMAGE batch'"}),
                "folder": ("STRING", {"default": "", "tooltip": "where the EXRs go: empty = ComfyUI's temp folder (save them with MFT Write Flows); a relative folder is inside ComfyUI's output folder"}),
                "overwrite": ("BOOLEAN", {"default": False, "tooltip": "replace EXRs already in the folder"}),
            },
        }

    RETURN_TYPES = (FLOWS_TYPE,)
    RETURN_NAMES = ("flows",)
    OUTPUT_TOOLTIPS = ("per-frame flows, occlusion and STMap as EXRs, read per frame by the nodes that take them",)
    FUNCTION = "track"
    CATEGORY = CATEGORY
    DESCRIPTION = "Dense long-term tracking (MFT) of every pixel of the reference frame."

    def track(
        self,
        reference: int,
        backend: str,
        device: str,
        strategy: str,
        source: SourceHandle | None = None,
        images: torch.Tensor | None = None,
        quality: str = "standard",
        scale: float = 1.0,
        precision: str = "fp32",
        occlusion_threshold: float = -1.0,
        first_frame_number: int = 0,
        source_name: str = "",
        folder: str = "",
        overwrite: bool = False,
    ):
        from mft_propagate.pipeline import TrackConfig, run_track, shot_frames

        with node_errors():
            if source is None and images is None:
                raise UsageError("MFT Track needs frames; connect source (from MFT Load Frames) or images.")
            frames = None
            if source is not None:
                numbers, where = list(source.frame_numbers), source.path
            else:
                name = _stem(source_name)
                frames = ImageBatchSource(images, first_frame_number, source_name, name)
                numbers, where = frames.frame_numbers, frames.path
            if not 0 <= reference < len(numbers):
                given = "frames" if source is not None else "images"
                raise UsageError(f"reference {reference} is outside the {len(numbers)} {given} given; use 0 to {len(numbers) - 1}.")
            config = TrackConfig(
                source=where,
                reference=numbers[reference],
                out_dir=output_folder(folder) if folder.strip() else scratch_folder("mft-flows-"),
                backend=backend,
                quality=quality,
                frames=source.frames if source is not None else None,
                scale=float(scale),
                device=torch_device(device),
                precision=precision,
                weights_dir=weights_dir(backend),
                occlusion_threshold=None if occlusion_threshold < 0 else float(occlusion_threshold),
                strategy=strategy,
                overwrite=overwrite,
            )
            run_track(config, progress=Progress(len(numbers)), frames=None if frames is None else shot_frames(frames, config))
            return (FlowSequence.open(config.out_dir),)


def _stem(label: str) -> str:
    """The EXR file name stem for an IMAGE batch: the named clip's, else 'shot'."""
    stem = Path(label.strip()).name.split(".")[0] if label.strip() and label.strip() != IMAGE_BATCH else ""
    return stem if stem and stem.isprintable() else "shot"

