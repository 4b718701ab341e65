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
        return tracking_inputs(
            {"reference": ("INT", {"default": 0, "min": 0, "max": 1_000_000, "tooltip": "position of the frame the edit is drawn on among the frames given (0 = the first)"})},
            "images only: source frame number of the batch's first image (numbers the EXRs)",
            "where the EXRs go: empty = ComfyUI's temp folder (save them with MFT Write Flows); a relative folder is inside ComfyUI's output folder",
            "replace EXRs already in the folder",
        )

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
        from mft_propagate.pipeline import run_track, shot_frames

        with node_errors():
            frames, numbers, where = frames_given(source, images, first_frame_number, source_name, "MFT Track")
            if not 0 <= reference < len(numbers):
                given = "frames" if source is not None else "images"
                raise UsageError(f"reference {reference} is outside the {len(numbers)} {given} given; use 0 to {len(numbers) - 1}.")
            config = track_config(
                where, numbers[reference], folder, "mft-flows-", source,
                backend, quality, scale, device, precision, occlusion_threshold, strategy, overwrite,
            )
            run_track(config, progress=Progress(len(numbers)), frames=None if frames is None else shot_frames(frames, config))
            return (FlowSequence.open(config.out_dir),)


def tracking_inputs(first: dict, first_frame_tip: str, folder_tip: str, overwrite_tip: str) -> dict:
    """INPUT_TYPES of a tracking node: `first` (its reference input) and the inputs every
    tracking node shares, with its own tooltips for first_frame_number, folder and overwrite."""
    from mft_propagate.tracking.mft import STRATEGIES

    return {
        "required": {
            **first,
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
            "first_frame_number": ("INT", {"default": 0, "min": 0, "max": 10_000_000, "tooltip": first_frame_tip}),
            "source_name": ("STRING", {"default": "", "tooltip": "images only: the clip the batch came from, recorded as mftPropagate/source in the EXRs; empty: 'ComfyUI IMAGE batch'"}),
            "folder": ("STRING", {"default": "", "tooltip": folder_tip}),
            "overwrite": ("BOOLEAN", {"default": False, "tooltip": overwrite_tip}),
        },
    }


def frames_given(
    source: SourceHandle | None, images: torch.Tensor | None, first_frame_number: int, source_name: str, node: str
) -> tuple[ImageBatchSource | None, list[int], Path]:
    """What a tracking node tracks: (the IMAGE batch as a frame source, or None for a
    `source`, which run_track opens from its path; the frame numbers; the path that names the
    shot). UsageError naming `node` when neither is connected."""
    if source is None and images is None:
        raise UsageError(f"{node} needs frames; connect source (from MFT Load Frames) or images.")
    if source is not None:
        return None, list(source.frame_numbers), source.path
    batch = ImageBatchSource(images, first_frame_number, source_name, _stem(source_name))
    return batch, batch.frame_numbers, batch.path


def track_config(
    where: Path,
    reference: int,
    folder: str,
    scratch_prefix: str,
    source: SourceHandle | None,
    backend: str,
    quality: str,
    scale: float,
    device: str,
    precision: str,
    occlusion_threshold: float,
    strategy: str,
    overwrite: bool,
):
    """The TrackConfig of a tracking node's inputs (occlusion_threshold < 0: the backend's;
    device through ComfyUI's model management; weights from ComfyUI's models folder first;
    output in `folder`, or with none in a new scratch folder named from `scratch_prefix`,
    made only once the device is known to be usable)."""
    from mft_propagate.pipeline import TrackConfig

    chosen_device = torch_device(device)
    return TrackConfig(
        source=where,
        reference=reference,
        out_dir=output_folder(folder) if folder.strip() else scratch_folder(scratch_prefix),
        backend=backend,
        quality=quality,
        frames=source.frames if source is not None else None,
        scale=float(scale),
        device=chosen_device,
        precision=precision,
        weights_dir=weights_dir(backend),
        occlusion_threshold=None if occlusion_threshold < 0 else float(occlusion_threshold),
        strategy=strategy,
        overwrite=overwrite,
    )


def _stem(label: str) -> str:
    """The EXR file name stem for an IMAGE batch: the named clip's, else 'shot'."""
    stem = Path(label.strip()).name.split(".")[0] if label.strip() and label.strip() != IMAGE_BATCH else ""
    return stem if stem and stem.isprintable() else "shot"

