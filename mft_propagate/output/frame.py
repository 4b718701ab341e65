"""What one output file holds: the MFT result of a frame, its STMap and its header."""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import torch

from .. import __version__
from ..types import PairFlow
from .stmap import compute_stmap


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
    source frames tracked; backend_settings, JSON of each backend's effective settings.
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
    content_digest: str | None = None

    def run_settings(self) -> dict[str, Any]:
        """The fields that every file of one run shares (all but frame, version and content_digest)."""
        per_file = {"frame", "version", "content_digest"}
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
    """

    result: PairFlow
    stmap: torch.Tensor
    stmap_alpha: torch.Tensor
    info: FrameInfo
    position_source: torch.Tensor | None = None

    @classmethod
    def from_result(cls, result: PairFlow, info: FrameInfo) -> "FlowFrame":
        """The frame to write for an MFT result: computes the STMap layer (on the result's
        device) and moves everything to the CPU."""
        stmap, alpha = compute_stmap(result.flow, result.occlusion, info.occlusion_threshold)
        source = getattr(result, "position_source", None)
        plain = PairFlow(result.flow, result.occlusion, result.sigma).to("cpu")
        return cls(plain, stmap.cpu(), alpha.cpu(), info, None if source is None else source.cpu())

    @property
    def height(self) -> int:
        return self.result.height

    @property
    def width(self) -> int:
        return self.result.width
