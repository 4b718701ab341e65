"""Nodes: track from several reference frames (keyframes) and warp one paint per keyframe,
each pixel taking the paint of the keyframe whose content is visible there with the lowest
sigma (the rule of mft_propagate.composite.keyframes).

Streaming, as MFT Track: the tracking node runs the command line's several-reference job
(`mft-propagate SOURCE --ref 0,80`: each reference into OUT/refNNNN/, a pair two references
need estimated once) and outputs MFT_KEYFRAMES, a handle on those folders; the warp node reads
each keyframe's flows one frame at a time."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from mft_propagate.composite.composite import unpremultiply
from mft_propagate.composite.shot import MODES
from mft_propagate.errors import UsageError
from mft_propagate.output.frame import FlowFrame
from mft_propagate.output.stmap import stmap_to_pixels

from .comfy import CATEGORY, node_errors
from .flows import FlowSequence
from .progress import Progress
from .source import SourceHandle
from .tensors import paint_from_comfy
from .track import frames_given, track_config, tracking_inputs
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
        return tracking_inputs(
            {"references": ("STRING", {"default": "0", "tooltip": "source frame numbers of the keyframes, increasing, e.g. 0,80 (an IMAGE batch: first_frame_number + position in the batch)"})},
            "images only: source frame number of the batch's first image (numbers the EXRs and the references)",
            "where the refNNNN folders of EXRs go: empty = ComfyUI's temp folder; a relative folder is inside ComfyUI's output folder",
            "replace EXRs already in the reference folders",
        )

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

        with node_errors():
            batch, numbers, where = frames_given(source, images, first_frame_number, source_name, "MFT Track From Several Keyframes")
            try:
                chosen = parse_references(references)
            except UsageError as exc:  # the library's sentence names --ref; this input is `references`
                raise UsageError(str(exc).replace("--ref", "references")) from None
            check_references(chosen, numbers)  # before any folder is made
            config = track_config(
                where, chosen[0], folder, "mft-keyframes-", source,
                backend, quality, scale, device, precision, occlusion_threshold, strategy, overwrite,
            )
            # what `--ref 0,80` runs; an IMAGE batch is the already open source
            run_references(config, chosen, progress=Progress(len(numbers) * len(chosen)), source=batch)
            return (KeyframeSequences.open(config.out_dir, chosen),)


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
