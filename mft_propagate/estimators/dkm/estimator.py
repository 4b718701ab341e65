"""DKMv3 as an MFT estimator: uint8 frames in, PairFlow out, each frame encoded once per shot."""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np
import torch

from ...lru import LRUCache
from ...types import PairFlow
from ..inputs import common_size
from ..dense_matching.adapter import certainty_to_mft, preprocess, warp_to_flow
from ..dense_matching.memory import out_of_memory_as_usage_error
from ..settings import Size, format_size
from .model import DKMv3, Pyramid
from .settings import DKMSettings

def out_of_memory_advice(device: torch.device, settings: DKMSettings) -> str:
    """What a user who ran DKM out of memory can change."""
    up = settings.upsample_resolution
    refined = f" refined at {format_size(up)}" if up else ""
    return (
        f"the dkm backend ran out of {device.type} memory matching at {format_size(settings.coarse_resolution)}{refined}; set a lower "
        "coarse_resolution and upsample_resolution (e.g. 512x384 and none) or a smaller max_batch or cache_size."
    )


@dataclass
class _Encoded:
    """One frame's pyramids: at the coarse resolution (strides 1..32) and, when the
    refinement pass runs, at the upsample resolution (strides 1..8)."""

    coarse: Pyramid
    fine: Pyramid | None


class DKMEstimator:
    """DKMv3 outdoor for MFT (PairEstimator protocol).

    Frames: (H, W, 3) uint8 RGB, all of one size. Results: PairFlow on the source grid, on
    `device`: flow (2, H, W) pixels, x first (DKM's warp resampled from its working grid);
    occlusion (1, H, W) = 1 - certainty; sigma (1, H, W) = 0 where certainty > theta_rho,
    else sqrt(1000) pixels.

    `pairs()` keeps each frame's pyramids by key in an LRU of `settings.cache_size` frames
    and matches the pairs of one target as batches of up to `settings.max_batch` (the target's
    GP system is solved once per batch); `__call__` caches nothing.
    """

    def __init__(self, model: DKMv3, device: torch.device, dtype: torch.dtype = torch.float32, settings: DKMSettings | None = None):
        self.model = model.to(device).eval().requires_grad_(False)
        self.device = device
        self.dtype = dtype
        self.settings = settings or DKMSettings()
        self._cache: LRUCache[int, _Encoded] = LRUCache(self.settings.cache_size)

    def reset(self) -> None:
        """Forget all cached pyramids (keys are only valid within one shot)."""
        self._cache.clear()

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        size = _frame_size(source, target)
        with self._inference():
            return self._match([self._encode(source)], self._encode(target), size)[0]

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]:
        """One PairFlow per (key, image) source, in order, each equal (to float rounding) to
        `self(source_image, target_image)`."""
        if not sources:
            return []
        size = _frame_size(*(image for _, image in sources), target[1])
        results: list[PairFlow] = []
        with self._inference():
            encoded_target = self._cached(target)
            step = self.settings.max_batch
            for start in range(0, len(sources), step):
                batch = [self._cached(source) for source in sources[start:start + step]]
                results += self._match(batch, encoded_target, size)
        return results

    def _cached(self, frame: tuple[int, np.ndarray]) -> _Encoded:
        key, image = frame
        return self._cache.get_or_make(key, lambda: self._encode(image))

    def _encode(self, image: np.ndarray) -> _Encoded:
        coarse = self.model.encode(preprocess(image, self.settings.coarse_resolution, self.device))
        up = self.settings.upsample_resolution
        fine = self.model.encode(preprocess(image, up, self.device), max_stride=8) if up else None
        return _Encoded(coarse, fine)

    def _match(self, sources: list[_Encoded], target: _Encoded, size: Size) -> list[PairFlow]:
        coarse = {s: torch.cat([e.coarse[s] for e in sources]) for s in target.coarse}
        fine = {s: torch.cat([e.fine[s] for e in sources]) for s in target.fine} if target.fine is not None else None
        warp, certainty = self.model.match_pyramids(coarse, target.coarse, fine, target.fine)
        results = []
        for i in range(warp.shape[0]):
            flow, rho = warp_to_flow(warp[i], certainty[i], size, size)
            occlusion, sigma = certainty_to_mft(rho, self.settings.theta_rho)
            results.append(PairFlow(flow.contiguous(), occlusion.contiguous(), sigma.contiguous()))
        return results

    @contextmanager
    def _inference(self) -> Iterator[None]:
        """No autograd; autocast to the chosen precision on the GPU (the GP solve stays float32);
        running out of memory becomes a UsageError."""
        autocast = torch.autocast(self.device.type, dtype=self.dtype, enabled=self.dtype != torch.float32)
        with out_of_memory_as_usage_error(out_of_memory_advice(self.device, self.settings)), torch.inference_mode(), autocast:
            yield


def _frame_size(*images: np.ndarray) -> Size:
    """The (H, W) shared by all frames; ValueError for non-RGB-uint8 or mixed sizes."""
    return common_size("DKM", *images)
