"""What one output file holds: the MFT result of a frame, its STMap and its header."""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import torch

from .. import __version__
from ..errors import UsageError
from ..types import PairFlow
from .resample import labels_to_grid, to_source_resolution
from .stmap import compute_stmap

# The layers a run can write (--layers), by their channels. The ensemble's channel goes with
# the flow it explains.
LAYERS: dict[str, tuple[str, ...]] = {
    "flow": ("flow.u", "flow.v"),
    "occlusion": ("occlusion.Y",),
    "variance": ("variance.Y",),
    "stmap": ("stmap.R", "stmap.G", "stmap.A"),
}


def layer_names(text: str | None) -> tuple[str, ...]:
    """The layers of a comma-separated list (None: all of LAYERS), in LAYERS order; UsageError
    for an unknown or empty list."""
    if text is None:
        return tuple(LAYERS)
    names = {name.strip() for name in text.split(",") if name.strip()}
    unknown = sorted(names - set(LAYERS))
    if unknown or not names:
        raise UsageError(f"--layers '{text}' must list some of: {', '.join(LAYERS)}.")
    return tuple(name for name in LAYERS if name in names)


@dataclass
class FrameInfo:
    """The `mftPropagate/*` header attributes of one output file.

    frame, reference_frame: source frame numbers (video: decode order, 0-based unless a start
    number was given; sequences: the numbers in the file names). backend: the estimator's
    name ('raft', 'roma', 'ensemble(raft+roma,selective)', ...). source: the shot as the user
    named it (path). occlusion_threshold: MFT's threshold for that backend (visible where
    occlusion <= it).

    The run's other settings that change the output (None in files that do not record them,
    e.g. those of older versions): quality, strategy, scale, precision; frame_range 'A-B', the
    source frames tracked; backend_settings, JSON of each backend's effective settings;
    layers, the EXR layers written, comma-separated (output.exr.LAYERS; None: all of them).
    content_digest: a digest of the decoded source frames this frame's result depends on (the
    reference through this frame), so that a changed source is never taken for a finished one.
    """

    frame: int
    reference_frame: int
    backend: str
    source: str
    occlusion_threshold: float
    version: str = __version__
    quality: str | None = None
    strategy: str | None = None
    scale: float | None = None
    precision: str | None = None
    frame_range: str | None = None
    backend_settings: str | None = None
    layers: str | None = None
    content_digest: str | None = None

    def run_settings(self) -> dict[str, Any]:
        """The fields that every file of one run shares (all but frame and content_digest), the
        version of mft-propagate that wrote them among them: another version's results are not
        this one's (its estimators or its file layout may differ)."""
        per_file = {"frame", "content_digest"}
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in per_file}


@dataclass
class FlowFrame:
    """One frame of the output.

    Convention:
        - result: PairFlow reference -> this frame on the REFERENCE grid (flow (2, H, W)
          pixels x first, occlusion (1, H, W), sigma (1, H, W) pixels), float32, CPU
        - stmap: (2, H, W) float32 on THIS frame's grid, Nuke (s, t): s = (x_ref + 0.5) / W,
          t = 1 - (y_ref + 0.5) / H
        - stmap_alpha: (1, H, W) float32 in [0, 1] on this frame's grid
        - position_source: ensembles only, (1, H, W) float32 on the reference grid, 0 where
          tracker A supplied the position, 1 where tracker B did; None otherwise
        - result is None in a file written without the flow, occlusion or variance layer,
          stmap and stmap_alpha are None in one written without the stmap layer (--layers)
    """

    result: PairFlow | None
    stmap: torch.Tensor | None
    stmap_alpha: torch.Tensor | None
    info: FrameInfo
    position_source: torch.Tensor | None = None
    size: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        if self.size == (0, 0):
            known = self.result.flow if self.result is not None else self.stmap
            if known is None:
                raise ValueError("a FlowFrame holds the flow or the STMap layer, or both")
            self.size = tuple(known.shape[-2:])

    @classmethod
    def from_result(cls, result: PairFlow, info: FrameInfo, size: tuple[int, int] | None = None) -> "FlowFrame":
        """The frame to write for an MFT result, on the CPU: the result brought to the output
        grid `size` = (H, W) (None: the result's own) and the STMap layer, each computed only
        when info.layers asks for it (on the result's device)."""
        layers = layer_names(info.layers)
        size = tuple(size) if size is not None else (result.height, result.width)
        stmap = alpha = None
        if "stmap" in layers:
            stmap, alpha = compute_stmap(result.flow, result.occlusion, info.occlusion_threshold, size)
            stmap, alpha = stmap.cpu(), alpha.cpu()
        plain = source = None
        if {"flow", "occlusion", "variance"} & set(layers):
            plain = to_source_resolution(PairFlow(result.flow, result.occlusion, result.sigma), *size).to("cpu")
            source = getattr(result, "position_source", None)
            source = None if source is None else labels_to_grid(source, *size).cpu()
        return cls(plain, stmap, alpha, info, source, size)

    @property
    def height(self) -> int:
        return self.size[0]

    @property
    def width(self) -> int:
        return self.size[1]
