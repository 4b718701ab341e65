"""RAFT as an MFT estimator: uint8 frames in, PairFlow out, each frame encoded once per shot."""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ...errors import UsageError
from ...lru import LRUCache
from ...types import PairFlow
from ..inputs import common_size
from .model import RAFT, Context, RaftOutput
from .settings import RaftSettings

# The coarsest correlation level pools 64x64 padded pixels into one; smaller frames leave it
# empty.
MIN_PADDED_SIZE = 64


class Padding:
    """Replicate padding to multiples of 8, split evenly (RAFT's Sintel mode): the extra row or
    column of an odd padding goes to the bottom / right."""

    def __init__(self, height: int, width: int):
        pad_h, pad_w = -height % 8, -width % 8
        self.top, self.left = pad_h // 2, pad_w // 2
        self.pads = (self.left, pad_w - self.left, self.top, pad_h - self.top)
        self.height, self.width = height, width
        self.padded_height, self.padded_width = height + pad_h, width + pad_w

    def pad(self, images: torch.Tensor) -> torch.Tensor:
        return F.pad(images, self.pads, mode="replicate")

    def unpad(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., self.top : self.top + self.height, self.left : self.left + self.width]


class RaftEstimator:
    """MFT's RAFT estimator (PairEstimator protocol).

    Frames: (H, W, 3) uint8 RGB, all of one size. Results: PairFlow on the source grid, on
    `device`: flow (2, H, W) pixels, x first; occlusion (1, H, W) = softmax of the occlusion
    logits, channel 1; sigma (1, H, W) = sqrt(exp(log-variance)), pixels.

    `pairs()` keeps each frame's matching features and (for source frames) context encoding
    by key in an LRU of `settings.cache_size` frames, and refines the pairs of one target as
    one batch of up to `settings.max_batch`; `__call__` caches nothing.
    """

    def __init__(self, model: RAFT, device: torch.device, dtype: torch.dtype = torch.float32, settings: RaftSettings | None = None):
        self.model = model.to(device).eval().requires_grad_(False)
        self.device = device
        self.dtype = dtype
        self.settings = settings or RaftSettings()
        self._features: LRUCache[int, torch.Tensor] = LRUCache(self.settings.cache_size)
        self._contexts: LRUCache[int, Context] = LRUCache(self.settings.cache_size)

    def reset(self) -> None:
        """Forget all cached encodings (keys are only valid within one shot)."""
        self._features.clear()
        self._contexts.clear()

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        padding = self._padding(source, target)
        with self._inference():
            images = padding.pad(self._tensor(np.stack([source, target])))
            features = self.model.features(images)
            output = self.model.refine(features[:1], features[1:], self.model.context(images[:1]), self.settings.iterations)
        return self._results(output, padding)[0]

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]:
        """One PairFlow per (key, image) source, in order, each equal (to float rounding) to
        `self(source_image, target_image)`."""
        if not sources:
            return []
        padding = self._padding(*(image for _, image in sources), target[1])
        results: list[PairFlow] = []
        with self._inference():
            right = self._cached_features(target, padding)
            for batch in self._batches(list(sources), padding):
                left = torch.cat([self._cached_features(source, padding) for source in batch])
                contexts = [self._cached_context(source, padding) for source in batch]
                context = Context(torch.cat([c.hidden for c in contexts]), torch.cat([c.features for c in contexts]))
                results += self._results(self.model.refine(left, right, context, self.settings.iterations), padding)
        return results

    def _cached_features(self, frame: tuple[int, np.ndarray], padding: Padding) -> torch.Tensor:
        key, image = frame
        return self._features.get_or_make(key, lambda: self.model.features(padding.pad(self._tensor(image[None]))))

    def _cached_context(self, frame: tuple[int, np.ndarray], padding: Padding) -> Context:
        key, image = frame
        return self._contexts.get_or_make(key, lambda: self.model.context(padding.pad(self._tensor(image[None]))))

    def _batches(self, sources: list, padding: Padding) -> list[list]:
        cells = padding.padded_height * padding.padded_width // 64
        per_pair_mb = cells * cells * 4 * 4 / 3 / 2**20  # float32 volume plus its pooled levels
        size = max(1, min(self.settings.max_batch, int(self.settings.batch_memory_mb // per_pair_mb)))
        return [sources[i : i + size] for i in range(0, len(sources), size)]

    @contextmanager
    def _inference(self) -> Iterator[None]:
        """No autograd (no_grad, not inference_mode: callers may update the results in place);
        autocast to the chosen precision on the GPU (the correlation stays float32)."""
        with torch.no_grad(), torch.autocast(self.device.type, dtype=self.dtype, enabled=self.dtype != torch.float32):
            yield

    def _tensor(self, images: np.ndarray) -> torch.Tensor:
        """(N, H, W, 3) uint8 -> (N, 3, H, W) float32 0..255 on the device."""
        return torch.from_numpy(np.ascontiguousarray(images)).to(self.device).permute(0, 3, 1, 2).float()

    @staticmethod
    def _padding(*images: np.ndarray) -> Padding:
        shape = common_size("RAFT", *images)
        padding = Padding(*shape)
        if min(padding.padded_height, padding.padded_width) < MIN_PADDED_SIZE:
            raise UsageError(
                f"frames of {shape[1]}x{shape[0]} are too small for the RAFT backend (it needs {MIN_PADDED_SIZE - 7} pixels "
                "or more on each side); use a larger --scale or another backend."
            )
        return padding

    @staticmethod
    def _results(output: RaftOutput, padding: Padding) -> list[PairFlow]:
        flow = padding.unpad(output.flow)
        occlusion = torch.softmax(padding.unpad(output.occlusion_logits), dim=1)[:, 1:2]
        sigma = torch.sqrt(torch.exp(padding.unpad(output.log_variance)))
        return [PairFlow(flow[i].contiguous(), occlusion[i].contiguous(), sigma[i].contiguous()) for i in range(flow.shape[0])]
