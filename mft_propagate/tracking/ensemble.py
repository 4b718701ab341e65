"""Two MFT trackers over the same frames, combined per pixel ("Dense Matchers for Dense
Tracking", Table 3).

Tracker A is the one trusted for occlusion (published: MFT-RAFT), tracker B the one trusted
for position where it is sure (published: MFT-RoMa). The strategies, by the paper's rows:
    'a'          (1) position and occlusion from A
    'b'          (2) position and occlusion from B
    'position-b' (3) position from B, occlusion from A
    'selective'  (4) position from B where B says visible and is the more certain of the two
                     (lower sigma), else from A; occlusion from A (the paper's best, the default)
The sigma travels with the position it describes.

'selective' compares sigmas because B's "visible" alone does not say that its position is
better than A's. For the paper's MFT-RoMa the two readings agree wherever its chain is
certain (sigma 0 beats any flow's sigma); where a visible chain has an uncertain link (sigma
at least sqrt(1000) px), A keeps the pixel unless it is even less sure. A B whose certain
positions are not exact (classical-wide) states their error as its sigma, so that it takes
only the pixels where A is less precise than that.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Protocol, Sequence

import numpy as np
import torch

from ..types import PairFlow

STRATEGIES = ("selective", "position-b", "a", "b")


class Tracker(Protocol):
    occlusion_threshold: float

    def track(self, frames: Sequence[np.ndarray], reference: int) -> Iterator[tuple[int, PairFlow]]: ...


@dataclass
class EnsembleFlow(PairFlow):
    """A combined result; position_source (1, H, W) float32 is 0 where the flow (and sigma)
    came from tracker A and 1 where it came from tracker B."""

    position_source: torch.Tensor = None  # type: ignore[assignment]


def combine(a: PairFlow, b: PairFlow, b_threshold: float, strategy: str = "selective") -> EnsembleFlow:
    """One frame's combination of tracker A's and tracker B's results on the reference grid.

    b_threshold: tracker B's occlusion threshold; 'selective' takes B's position where
    b.occlusion <= b_threshold (B says visible) and b.sigma < a.sigma (ties go to A).
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown ensemble strategy {strategy!r}; expected one of {STRATEGIES}")
    if strategy == "a":
        use_b = torch.zeros_like(a.occlusion, dtype=torch.bool)
    elif strategy in ("b", "position-b"):
        use_b = torch.ones_like(a.occlusion, dtype=torch.bool)
    else:
        use_b = (b.occlusion <= b_threshold) & (b.sigma < a.sigma)
    occlusion = b.occlusion if strategy == "b" else a.occlusion
    return EnsembleFlow(
        flow=torch.where(use_b, b.flow, a.flow),
        occlusion=occlusion.clone(),
        sigma=torch.where(use_b, b.sigma, a.sigma),
        position_source=use_b.to(torch.float32),
    )


class Ensemble:
    """Runs trackers A and B in lockstep on the same frames and combines each frame.

    The combined occlusion threshold is A's (B's for strategy 'b'), since that is the tracker
    whose occlusion the result carries.
    """

    def __init__(self, a: Tracker, b: Tracker, strategy: str = "selective"):
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown ensemble strategy {strategy!r}; expected one of {STRATEGIES}")
        self.a, self.b, self.strategy = a, b, strategy

    @property
    def occlusion_threshold(self) -> float:
        return self.b.occlusion_threshold if self.strategy == "b" else self.a.occlusion_threshold

    def track(self, frames: Sequence[np.ndarray], reference: int) -> Iterator[tuple[int, EnsembleFlow]]:
        """Yields (frame index, EnsembleFlow) in MFT's order: r, r+1 .. N-1, then r-1 .. 0."""
        for (index_a, a), (index_b, b) in zip(self.a.track(frames, reference), self.b.track(frames, reference), strict=True):
            if index_a != index_b:
                raise RuntimeError(f"ensemble trackers out of step: frame {index_a} vs {index_b}")
            yield index_a, combine(a, b.to(a.flow.device), self.b.occlusion_threshold, self.strategy)
