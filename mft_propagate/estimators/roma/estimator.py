"""RoMa as an MFT estimator: frames in, PairFlow (flow, occlusion, sigma) on the source grid out.

Per frame, the projected feature pyramids (coarse: VGG + DINOv2 at the coarse resolution;
fine: VGG at the upsample resolution) are computed once and kept in an LRU cache by frame key,
so every pair a frame takes part in reuses them; pairs sharing a target are decoded as a batch
and share the target's GP solve.

Cache memory per frame, float32: about 4 * (49 * h * w + 512 * (h/14) * (w/14)) bytes for the
coarse h x w pyramid plus 4 * 49 * H * W for the fine H x W one, i.e. ~65 MB + ~146 MB at the
default 560 / 864, ~7 GB for 34 frames (half that under fp16 / bf16 autocast, where the cache
is kept in that precision).
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np
import torch

from ...lru import LRUCache
from ...types import PairFlow
from ..dense_matching.adapter import certainty_to_mft, preprocess, warp_to_flow
from ..dense_matching.memory import out_of_memory_as_usage_error
from ..settings import format_size
from .model import MatchResult, Pyramid, RoMa
from .settings import RoMaSettings

@dataclass
class FrameFeatures:
    """The projected pyramids of one frame (batch size 1) and its size (H, W) in pixels."""

    coarse: Pyramid
    fine: Pyramid | None
    size: tuple[int, int]


def out_of_memory_advice(settings: RoMaSettings, device: torch.device) -> str:
    """What a user who ran RoMa out of memory can change."""
    fine = f" and upsample {format_size(settings.upsample_resolution)}" if settings.upsample_resolution else ""
    return (
        f"RoMa ran out of memory on {device} at coarse {format_size(settings.coarse_resolution)}{fine}; "
        "use a lower resolution (e.g. coarse_resolution 448 and upsample_resolution 672), a smaller max_batch, or --scale."
    )


class RoMaEstimator:
    """Estimator and PairEstimator over a loaded RoMa (outdoor).

    Frames: (H, W, 3) uint8 RGB; results: PairFlow on the source grid, on `device`.
    occlusion = 1 - rho; sigma = 0 where rho > theta_rho, else sqrt(1000) pixels.
    """

    def __init__(self, model: RoMa, settings: RoMaSettings, device: torch.device, dtype: torch.dtype = torch.float32) -> None:
        self.model = model.to(device).eval()
        self.settings = settings
        self.device = device
        self.dtype = dtype
        self._cache: LRUCache[int, FrameFeatures] = LRUCache(settings.cache_size)

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        with self._running():
            source_features, target_features = self._encode([source, target])
            return self._match([source_features], target_features)[0]

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]:
        """One PairFlow per (key, image) source towards the target, reusing cached features by key."""
        with self._running():
            features = self._features([target, *sources])
            target_features = features[target[0]]
            source_features = [features[key] for key, _ in sources]
            results: list[PairFlow] = []
            for start in range(0, len(source_features), self.settings.max_batch):
                results += self._match(source_features[start : start + self.settings.max_batch], target_features)
            return results

    def reset(self) -> None:
        """Forget the cached frames (keys are only valid within one shot)."""
        self._cache.clear()

    @contextlib.contextmanager
    def _running(self) -> Iterator[None]:
        autocast = torch.autocast(device_type=self.device.type, dtype=self.dtype, enabled=self.dtype != torch.float32)
        with out_of_memory_as_usage_error(out_of_memory_advice(self.settings, self.device)), torch.inference_mode(), autocast:
            yield

    def _features(self, frames: Sequence[tuple[int, np.ndarray]]) -> dict[int, FrameFeatures]:
        """key -> features of these frames: cached ones reused, the others encoded together."""
        found = {key: features for key, _ in frames if (features := self._cache.get(key)) is not None}
        missing = list({key: image for key, image in frames if key not in found}.items())
        batch = self.settings.max_batch
        for start in range(0, len(missing), batch):
            chunk = missing[start : start + batch]
            found.update(zip((key for key, _ in chunk), self._encode([image for _, image in chunk])))
        for key, _ in frames:  # missing ones encoded in batches, so stored afterwards
            self._cache.put(key, found[key])
        return found

    def _encode(self, images: list[np.ndarray]) -> list[FrameFeatures]:
        """Frames encoded as one batch (the network's weights are read once for all of them)."""

        def pyramids(size: tuple[int, int], coarse: bool) -> list[Pyramid]:
            x = torch.cat([preprocess(image, size, self.device) for image in images])
            encoded = {scale: f.to(self.dtype) for scale, f in self.model.encode(x, coarse=coarse).items()}
            # clone: a cached frame must not keep its whole batch alive after the others are evicted
            return [{scale: f[i : i + 1].clone() for scale, f in encoded.items()} for i in range(len(images))]

        coarse = pyramids(self.settings.coarse_resolution, coarse=True)
        fine = pyramids(self.settings.upsample_resolution, coarse=False) if self.settings.upsample_resolution else [None] * len(images)
        return [FrameFeatures(c, f, (image.shape[0], image.shape[1])) for c, f, image in zip(coarse, fine, images)]

    def _match(self, sources: list[FrameFeatures], target: FrameFeatures) -> list[PairFlow]:
        def stack(pyramids: list[Pyramid]) -> Pyramid:
            return {scale: torch.cat([p[scale] for p in pyramids]) for scale in pyramids[0]}

        fine = (stack([s.fine for s in sources]), target.fine) if target.fine is not None else (None, None)
        result = self.model.match_pyramids(
            stack([s.coarse for s in sources]),
            target.coarse,
            *fine,
            gp_target=self.model.prepare_target(target.coarse),
        )
        return [pair_flow(result, i, s.size, target.size, self.settings.theta_rho) for i, s in enumerate(sources)]


def pair_flow(
    result: MatchResult, index: int, source_size: tuple[int, int], target_size: tuple[int, int], theta_rho: float
) -> PairFlow:
    """Match `index` of a batch as MFT's PairFlow on the source grid (source_size = (H, W) pixels).

    flow: target position - source position in pixels, pixel centres at integers, the warp and
    certainty resampled bilinearly from the matcher grid; occlusion = 1 - rho; sigma = 0 where
    rho > theta_rho, else sqrt(1000).
    """
    flow, rho = warp_to_flow(result.warp[index], result.certainty[index], source_size, target_size)
    occlusion, sigma = certainty_to_mft(rho, theta_rho)
    return PairFlow(flow, occlusion, sigma)
