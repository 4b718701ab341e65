"""The shared types of estimators and trackers: `PairFlow` and the estimator protocol."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np
import torch


@dataclass
class PairFlow:
    """Dense correspondence from a source grid to a target frame.

    Convention:
        - flow: (2, H, W) float32, pixels, x first; p_target = p_source + flow(p_source),
          pixel centres at integer coordinates
        - occlusion: (1, H, W) float32 in [0, 1], probability that the source pixel is not
          visible in the target
        - sigma: (1, H, W) float32 >= 0, std of the flow error in pixels (variance = sigma**2)
    All three live on the source grid and on the same device.
    """

    flow: torch.Tensor
    occlusion: torch.Tensor
    sigma: torch.Tensor

    @property
    def height(self) -> int:
        return int(self.flow.shape[-2])

    @property
    def width(self) -> int:
        return int(self.flow.shape[-1])

    @classmethod
    def identity(cls, height: int, width: int, device: torch.device | str = "cpu") -> "PairFlow":
        """Zero flow, fully visible, zero sigma: a frame's correspondence with itself."""
        return cls(
            flow=torch.zeros(2, height, width, dtype=torch.float32, device=device),
            occlusion=torch.zeros(1, height, width, dtype=torch.float32, device=device),
            sigma=torch.zeros(1, height, width, dtype=torch.float32, device=device),
        )

    def to(self, device: torch.device | str) -> "PairFlow":
        return PairFlow(self.flow.to(device), self.occlusion.to(device), self.sigma.to(device))


class Estimator(Protocol):
    """Any callable with this signature can drive MFT.

    source, target: (H, W, 3) uint8 RGB of the same size. The result lives on the source grid,
    on the estimator's device.
    """

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow: ...


class PairEstimator(Estimator, Protocol):
    """An estimator that can evaluate several pairs sharing a target at once.

    `sources` and `target` are (key, image) tuples. A key identifies one frame of the shot
    being tracked (its index), so an estimator may cache per-frame encodings under it; keys
    are only valid until `reset()`, which trackers call before each shot. Returns one
    PairFlow per source, in order, each equal to `self(source_image, target_image)`.
    """

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]: ...

    def reset(self) -> None: ...


class RefiningEstimator(Estimator, Protocol):
    """An estimator that can re-estimate a tracked result straight against the reference.

    `reference` and `target` are (key, image) tuples as for PairEstimator; `result` is the
    tracker's current reference -> target result (on the reference grid). Returns a PairFlow
    reference -> target (flow, occlusion, sigma as any pair) estimated starting from
    result.flow, so that large motions need no search and the estimate carries no drift.
    Must be a pure function of its inputs (farm tasks recompute it).
    """

    def refine(self, reference: tuple[int, np.ndarray], target: tuple[int, np.ndarray], result: PairFlow) -> PairFlow: ...
