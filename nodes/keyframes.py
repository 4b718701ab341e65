"""Nodes: track from several reference frames (keyframes) and warp one paint per keyframe,
each pixel taking the paint of the keyframe whose content is visible there with the lowest
sigma (the rule of mft_propagate.composite.keyframes).

Streaming, as MFT Track: the tracking node runs the command line's several-reference job
(`mft-propagate SOURCE --ref 0,80`: each reference into OUT/refNNNN/, a pair two references
need estimated once) and outputs MFT_KEYFRAMES, a handle on those folders; the warp node reads
each keyframe's flows one frame at a time."""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import torch

from mft_propagate.composite.composite import unpremultiply
from mft_propagate.composite.shot import MODES
from mft_propagate.errors import UsageError
from mft_propagate.estimators.registry import BACKENDS
from mft_propagate.output.frame import FlowFrame
from mft_propagate.output.stmap import stmap_to_pixels
from mft_propagate.tracking.build import QUALITIES

from .comfy import CATEGORY, DEVICES, node_errors, output_folder, scratch_folder, torch_device, weights_dir
from .flows import FlowSequence
from .progress import Progress
from .source import SOURCE_TYPE, ImageBatchSource, SourceHandle
from .tensors import paint_from_comfy
from .track import _stem
from .warp import MASK_COMFY, MASK_CONVENTIONS, _MASK_TIP

KEYFRAMES_TYPE = "MFT_KEYFRAMES"


@dataclass(frozen=True)
class KeyframeSequences:
    """MFT_KEYFRAMES: the flows of one shot tracked from several references, a handle on the
    folders OUT/ref0000/, OUT/ref0080/ ... (nothing of the shot is held: each FlowSequence
    reads its EXRs per frame).

    folder: OUT; flows: reference source frame number -> its FlowSequence, ascending; all cover
    the same frames at the same size.
    """

    folder: Path
    flows: dict[int, FlowSequence]

    @classmethod
    def open(cls, folder: Path | str, references: list[int]) -> "KeyframeSequences":
        """The reference folders of `references` under `folder` (UsageError when one is not a complete run)."""
        from mft_propagate.output.references import reference_folder

        return cls(Path(folder), {r: FlowSequence.open(reference_folder(folder, r)) for r in references})

    @property
    def references(self) -> list[int]:
        return list(self.flows)

    @property
    def first(self) -> FlowSequence:
        return next(iter(self.flows.values()))

    def __len__(self) -> int:
        return len(self.first)


class MFTTrackKeyframes:
    """Tracks every pixel of each reference frame through the shot (MFT) with the command
    line's several-reference job: each reference's EXRs go into its own folder refNNNN/ (the
    files of a run with that reference alone), frames are decoded (or, for an IMAGE batch,
    converted) one at a time and a pair two references need is estimated once, so memory
    stays flat whatever the length.

    Give `source` (from MFT Load Frames: the long-shot path) or `images` (an IMAGE batch).
    The output (MFT_KEYFRAMES) is a handle on the folders, in ComfyUI's temp folder unless
    `folder` names one; MFT Warp Keyframes' Paint takes it."""

    @classmethod
    def INPUT_TYPES(cls):
        from mft_propagate.tracking.mft import STRATEGIES

        return {
            "required": {
                "references": ("STRING", {"default": "0", "tooltip": "source frame numbers of the keyframes, increasing, e.g. 0,80 (an IMAGE batch: first_frame_number + position in the batch)"}),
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
                "first_frame_number": ("INT", {"default": 0, "min": 0, "max": 10_000_000, "tooltip": "images only: source frame number of the batch's first image (numbers the EXRs and the references)"}),
                "source_name": ("STRING", {"default": "", "tooltip": "images only: the clip the batch came from, recorded as mftPropagate/source in the EXRs; empty: 'ComfyUI IMAGE batch'"}),
                "folder": ("STRING", {"default": "", "tooltip": "where the refNNNN folders of EXRs go: empty = ComfyUI's temp folder; a relative folder is inside ComfyUI's output folder"}),
                "overwrite": ("BOOLEAN", {"default": False, "tooltip": "replace EXRs already in the reference folders"}),
            },
        }

    RETURN_TYPES = (KEYFRAMES_TYPE,)
    RETURN_NAMES = ("keyframes",)
    OUTPUT_TOOLTIPS = ("each keyframe's per-frame flows as EXRs in its own folder, read per frame by MFT Warp Keyframes' Paint",)
    FUNCTION = "track"
    CATEGORY = CATEGORY
    DESCRIPTION = "Dense long-term tracking (MFT) from several keyframes, for MFT Warp Keyframes' Paint."

    def track(
        self,
        references: str,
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
        from mft_propagate.keyframes import run_references
        from mft_propagate.output.references import check_references, parse_references
        from mft_propagate.pipeline import TrackConfig

        with node_errors():
            if source is None and images is None:
                raise UsageError("MFT Track From Several Keyframes needs frames; connect source (from MFT Load Frames) or images.")
            try:
                chosen = parse_references(references)
            except UsageError as exc:  # the library's sentence names --ref; this input is `references`
                raise UsageError(str(exc).replace("--ref", "references")) from None
            batch = None
            if source is not None:
                numbers, where = list(source.frame_numbers), source.path
            else:
                batch = ImageBatchSource(images, first_frame_number, source_name, _stem(source_name))
                numbers, where = batch.frame_numbers, batch.path
            check_references(chosen, numbers)  # before any folder is made
            chosen_device = torch_device(device)
            config = TrackConfig(
                source=where,
                reference=chosen[0],
                out_dir=output_folder(folder) if folder.strip() else scratch_folder("mft-keyframes-"),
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
            progress = Progress(len(numbers) * len(chosen))
            if batch is None:
                run_references(config, chosen, progress=progress)  # what `--ref 0,80` runs
            else:
                _run_references_on(batch, config, chosen, progress)
            return (KeyframeSequences.open(config.out_dir, chosen),)


def _run_references_on(source: ImageBatchSource, config, references: list[int], progress: Callable[[int, int], None]) -> None:
    """mft_propagate.keyframes.run_references (pairs shared in memory) over a frame source
    that is already open, an IMAGE batch, which run_references cannot open from a path: the
    same runs, estimators and SharedPairs, all references reading one ScaledFrames."""
    from mft_propagate.estimators.registry import build_estimator
    from mft_propagate.pipeline.pairs import CachedEstimator, PairCounts
    from mft_propagate.keyframes import DEFAULT_SHARED_BYTES, SharedPairs, shared_uses
    from mft_propagate.output.references import reference_folder
    from mft_propagate.pipeline import run_track, shot_frames

    numbers = list(source.frame_numbers)
    frames = shot_frames(source, config)
    total = len(numbers) * len(references)
    shared = SharedPairs(shared_uses(config, references, numbers), DEFAULT_SHARED_BYTES)
    counts = PairCounts()
    built = {}

    def estimators(name, options, run_frames):
        if name not in built:  # one estimator (and its weights) for all references
            built[name] = build_estimator(name, options)
        return CachedEstimator(shared, name, run_frames, built[name], counts)

    for k, reference in enumerate(references):
        run_config = replace(config, reference=reference, out_dir=reference_folder(config.out_dir, reference))
        step = lambda done, _total, base=k * len(numbers): progress(base + done, total)  # noqa: E731
        run_track(run_config, step, estimators=estimators, frames=frames)


class _SmoothedFrames:
    """One keyframe's flows read in frame order through its FlowSequence, each frame once,
    with log(sigma + s_0) averaged over the frames index - h .. index + h (h = smoothing): at
    most 2h + 1 frames held, whatever the shot's length."""

    def __init__(self, flows: FlowSequence, smoothing: int):
        self.flows = flows
        self.smoothing = smoothing
        self._held: dict[int, tuple[FlowFrame, torch.Tensor]] = {}

    def __call__(self, index: int) -> tuple[FlowFrame, torch.Tensor]:
        """(frame `index`, (1, H, W) smoothed log(sigma + s_0) on the keyframe's grid)."""
        from mft_propagate.composite.keyframes import log_sigma, smoothing_window

        window = smoothing_window(index, 0, len(self.flows) - 1, self.smoothing)
        for held in [i for i in self._held if i < window[0]]:
            del self._held[held]
        for i in window:
            if i not in self._held:
                frame = self.flows.frame(i)
                self._held[i] = (frame, log_sigma(frame.result.sigma))
        return self._held[index][0], torch.stack([self._held[i][1] for i in window]).mean(dim=0)


class MFTWarpKeyframes:
    """Warps one paint per keyframe into every frame: per pixel the paint of the keyframe whose
    content is visible there with the lowest sigma, blended softly where they are about as sure.

    images / masks: one entry per keyframe, in the keyframes' order (or a batch of the whole
    shot: each keyframe's own frame is used). Outputs IMAGE (straight colour), MASK (alpha) and
    MASK keyframe: the chosen keyframe's position in the list divided by (count - 1), so 0 is
    the first and 1 the last (0 where no keyframe's content shows). The flows are read frame by
    frame; the outputs are whole-shot batches in memory, as MFT Warp's.
    """

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {
                "keyframes": (KEYFRAMES_TYPE, {"tooltip": "flows from MFT Track From Several Keyframes"}),
                "mode": (list(MODES), {"default": "flow", "tooltip": "flow: splat keyframe pixels along the flow; stmap: look up through the STMap, as a compositor does"}),
            },
            "optional": {
                "images": ("IMAGE", {"tooltip": "the paint drawn on each keyframe: one image per keyframe in the keyframes' order, or a batch of the whole shot (each keyframe's frame is used)"}),
                "masks": ("MASK", {"tooltip": "the paints' coverage, one per keyframe or one per frame as images; see mask_is"}),
                "mask_is": (list(MASK_CONVENTIONS), {"default": MASK_COMFY, "tooltip": _MASK_TIP}),
                "seam": ("FLOAT", {"default": 2.0, "min": 1.01, "max": 100.0, "step": 0.1, "tooltip": "sigma ratio at which the surer keyframe takes 90 %"}),
                "smoothing": ("INT", {"default": 2, "min": 0, "max": 50, "tooltip": "frames on each side over which sigma is averaged"}),
                "reach": ("INT", {"default": 4, "min": 0, "max": 100, "tooltip": "pixels within which a keyframe's paint gives it a say"}),
            },
        }

    RETURN_TYPES = ("IMAGE", "MASK", "MASK")
    RETURN_NAMES = ("image", "alpha", "keyframe")
    OUTPUT_TOOLTIPS = (
        "the edit in each frame (straight colour)",
        "where the edit shows in each frame (1 = shown)",
        "which keyframe gave each pixel: its position in the list / (count - 1), 0 where none",
    )
    FUNCTION = "warp"
    CATEGORY = CATEGORY
    DESCRIPTION = "Carry paint drawn on several keyframes through the shot, each pixel from the surest keyframe."

    def warp(
        self,
        keyframes: KeyframeSequences,
        mode: str,
        images: torch.Tensor | None = None,
        masks: torch.Tensor | None = None,
        mask_is: str = MASK_COMFY,
        seam: float = 2.0,
        smoothing: int = 2,
        reach: int = 4,
    ):
        from mft_propagate.composite.keyframes import BlendRule, KeyframeView, blend_views

        with node_errors():
            if mask_is not in MASK_CONVENTIONS:
                raise UsageError(f"mask_is '{mask_is}' is not one of: {', '.join(MASK_CONVENTIONS)}.")
            references = keyframes.references
            n, height, width = len(keyframes), keyframes.first.height, keyframes.first.width
            needed = ("variance", "stmap") if mode == "stmap" else ("flow", "occlusion", "variance")
            paints = {}
            for position, (r, flows) in enumerate(keyframes.flows.items()):
                flows.folder.require(needed, f"MFT Warp Keyframes' Paint in {mode} mode")
                image = None if images is None else _entry(images, position, flows.reference, len(references), n, "image")
                mask = None if masks is None else _entry(masks, position, flows.reference, len(references), n, "mask")
                if mask is not None and mask_is == MASK_COMFY:
                    mask = 1.0 - mask
                paints[r] = paint_from_comfy(image, mask, (height, width))
            rule = BlendRule(seam_ratio=float(seam), smoothing=int(smoothing), reach=int(reach))
            readers = {r: _SmoothedFrames(flows, rule.smoothing) for r, flows in keyframes.flows.items()}
            colour = torch.zeros(n, height, width, 3)
            alpha = torch.zeros(n, height, width)
            chosen = torch.zeros(n, height, width)
            progress = Progress(n)
            for index in range(n):
                views = []
                for r, flows in keyframes.flows.items():
                    frame, smoothed = readers[r](index)
                    stmap = mode == "stmap"
                    views.append(
                        KeyframeView(
                            paints[r],
                            frame.result.flow,
                            frame.result.occlusion,
                            smoothed,
                            flows.occlusion_threshold,
                            stmap_to_pixels(frame.stmap) if stmap else None,
                            frame.stmap_alpha if stmap else None,
                        )
                    )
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
    """The keyframe's entry: `position` in a batch of one per keyframe, or its frame (index
    `reference` in the shot) in a batch of the whole shot."""
    if batch.shape[0] == count:
        return batch[position]
    if batch.shape[0] == n_frames:
        return batch[reference]
    raise UsageError(
        f"the {what} batch has {batch.shape[0]} entries; give one {what} per keyframe ({count}) or one per frame ({n_frames})."
    )
