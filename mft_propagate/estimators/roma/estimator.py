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
from typing import Any, Iterator, Sequence

import numpy as np
import torch

from ...errors import UsageError
from ...lru import LRUCache
from ...types import PairFlow
from ..dense_matching.adapter import certainty_to_mft, preprocess, warp_to_flow
from .model import MatchResult, Pyramid, RoMa

# Working resolutions of "Dense Matchers for Dense Tracking" (RoMa's outdoor defaults).
DEFAULT_COARSE = (560, 560)
DEFAULT_UPSAMPLE = (864, 864)

# theta_rho: the paper gives no value, and no MFT-RoMa code is published to read it from.
# RoMa trains its certainty with binary cross-entropy on "this pixel is covisible and its match
# lies within the scale's tolerance", so rho is a probability of a correct match and 0.5 is
# its decision boundary: a link is exact (sigma 0) when RoMa deems it more likely right than
# wrong. RoMa's own sampling threshold 0.05 (`sample_thresh`) is where MFT's occlusion
# threshold 0.95 already cuts (occlusion = 1 - rho); as theta_rho it would give every usable
# link sigma 0, so MFT would always keep the direct match from the reference and never prefer
# a chain of certain links over an uncertain direct one. (DKM's adapter uses 0.5 as well.)
DEFAULT_THETA_RHO = 0.5

# The reference, the target and the 32 frames behind it: MFT's default deltas (inf, 1 .. 32).
DEFAULT_CACHE_FRAMES = 34
DEFAULT_PAIR_BATCH = 8


@dataclass(frozen=True)
class RoMaSettings:
    """How the RoMa estimator runs.

    coarse: (h, w) of the first pass, multiples of 14 (DINOv2 patches).
    upsample: (H, W) of the refinement pass, or None for the coarse pass only.
    theta_rho: certainty above which a match gets sigma 0 (else sqrt(1000) pixels).
    cache_frames: frames whose feature pyramids are kept (LRU); pair_batch: pairs decoded at once.
    """

    coarse: tuple[int, int] = DEFAULT_COARSE
    upsample: tuple[int, int] | None = DEFAULT_UPSAMPLE
    theta_rho: float = DEFAULT_THETA_RHO
    cache_frames: int = DEFAULT_CACHE_FRAMES
    pair_batch: int = DEFAULT_PAIR_BATCH

    @classmethod
    def from_extra(cls, extra: dict[str, Any]) -> "RoMaSettings":
        """The settings named in EstimatorOptions.extra (other names belong to other backends).

        coarse_resolution / upsample_resolution: 560, '560x560', '560' or (h, w), height first;
        upsample_resolution also None, 'none' or 'off'. UsageError for values that are not these."""
        upsample = extra.get("upsample_resolution", DEFAULT_UPSAMPLE)
        off = upsample is None or (isinstance(upsample, str) and upsample.strip().lower() in ("none", "off", ""))
        return cls(
            coarse=_resolution(extra.get("coarse_resolution", DEFAULT_COARSE), "coarse_resolution"),
            upsample=None if off else _resolution(upsample, "upsample_resolution"),
            theta_rho=_number(extra.get("theta_rho", DEFAULT_THETA_RHO), "theta_rho", float),
            cache_frames=_number(extra.get("cache_frames", DEFAULT_CACHE_FRAMES), "cache_frames", int),
            pair_batch=_number(extra.get("pair_batch", DEFAULT_PAIR_BATCH), "pair_batch", int),
        )

    def __post_init__(self) -> None:
        h, w = self.coarse
        if h <= 0 or w <= 0 or h % 14 or w % 14:
            raise UsageError(f"RoMa's coarse resolution {h}x{w} must be positive multiples of 14 (e.g. 560).")
        if self.upsample is not None and min(self.upsample) < 8:
            raise UsageError(f"RoMa's upsample resolution {self.upsample[0]}x{self.upsample[1]} is too small; use at least 8 (e.g. 864).")
        if not 0.0 <= self.theta_rho <= 1.0:
            raise UsageError(f"theta_rho {self.theta_rho} must lie in [0, 1] (it is a certainty threshold).")
        if self.cache_frames < 1 or self.pair_batch < 1:
            raise UsageError("RoMa's cache_frames and pair_batch must be at least 1.")


def _resolution(value: Any, name: str) -> tuple[int, int]:
    """560 / '560' -> (560, 560); '480x640' / (480, 640) -> (480, 640)."""
    parts = value.lower().split("x") if isinstance(value, str) else value if isinstance(value, (list, tuple)) else [value]
    try:
        sizes = [int(p) for p in parts if not isinstance(p, bool)]
    except (TypeError, ValueError):
        sizes = []
    if len(sizes) not in (1, 2) or len(sizes) != len(parts):
        raise UsageError(f"RoMa's {name} '{value}' is not a size; give pixels such as 560 or 480x640 (height x width).")
    return sizes[0], sizes[-1]


def _number(value: Any, name: str, kind: type) -> Any:
    if isinstance(value, bool):
        raise UsageError(f"RoMa's {name} '{value}' is not a number.")
    try:
        return kind(value)
    except (TypeError, ValueError):
        raise UsageError(f"RoMa's {name} '{value}' is not a number.") from None


@dataclass
class FrameFeatures:
    """The projected pyramids of one frame (batch size 1) and its size (H, W) in pixels."""

    coarse: Pyramid
    fine: Pyramid | None
    size: tuple[int, int]


def is_out_of_memory(exc: BaseException) -> bool:
    """True for the allocation failures of CUDA and of the CPU allocator."""
    if isinstance(exc, torch.cuda.OutOfMemoryError):
        return True
    text = str(exc)
    return isinstance(exc, RuntimeError) and any(
        s in text for s in ("out of memory", "not enough memory", "DefaultCPUAllocator")
    )


@contextlib.contextmanager
def memory_errors_as_usage(settings: RoMaSettings, device: torch.device) -> Iterator[None]:
    """Turn running out of memory into a UsageError that suggests a lower resolution."""
    try:
        yield
    except (RuntimeError, MemoryError) as exc:
        if not (isinstance(exc, MemoryError) or is_out_of_memory(exc)):
            raise
        h, w = settings.coarse
        fine = f" and upsample {settings.upsample[0]}x{settings.upsample[1]}" if settings.upsample else ""
        raise UsageError(
            f"RoMa ran out of memory on {device} at coarse {h}x{w}{fine}; "
            "use a lower resolution (e.g. coarse_resolution 448 and upsample_resolution 672), a smaller pair_batch, or --scale."
        ) from None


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
        self._cache: LRUCache[int, FrameFeatures] = LRUCache(settings.cache_frames)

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
            for start in range(0, len(source_features), self.settings.pair_batch):
                results += self._match(source_features[start : start + self.settings.pair_batch], target_features)
            return results

    def reset(self) -> None:
        """Forget the cached frames (keys are only valid within one shot)."""
        self._cache.clear()

    @contextlib.contextmanager
    def _running(self) -> Iterator[None]:
        autocast = torch.autocast(device_type=self.device.type, dtype=self.dtype, enabled=self.dtype != torch.float32)
        with memory_errors_as_usage(self.settings, self.device), torch.inference_mode(), autocast:
            yield

    def _features(self, frames: Sequence[tuple[int, np.ndarray]]) -> dict[int, FrameFeatures]:
        """key -> features of these frames: cached ones reused, the others encoded together."""
        found = {key: features for key, _ in frames if (features := self._cache.get(key)) is not None}
        missing = list({key: image for key, image in frames if key not in found}.items())
        batch = self.settings.pair_batch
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

        coarse = pyramids(self.settings.coarse, coarse=True)
        fine = pyramids(self.settings.upsample, coarse=False) if self.settings.upsample else [None] * len(images)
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
