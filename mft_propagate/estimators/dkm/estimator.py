"""DKMv3 as an MFT estimator: uint8 frames in, PairFlow out, each frame encoded once per shot."""
from __future__ import annotations

import re
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

import numpy as np
import torch

from ...errors import UsageError
from ...lru import LRUCache
from ...types import PairFlow
from ..inputs import common_size
from ..dense_matching.adapter import certainty_to_mft, preprocess, warp_to_flow
from .model import DKMv3, Pyramid

Resolution = tuple[int, int]
# The coarsest stride is 32: below this a working resolution has no coarse grid left to match.
MIN_RESOLUTION = 32


@dataclass
class DKMSettings:
    """How the estimator runs DKM (names as in EstimatorOptions.extra).

    coarse_resolution: (h, w) of the full matching pass; DKMv3 outdoor's 540 x 720.
    upsample_resolution: (h, w) of the refinement-only pass (strides 8..1) that starts from the
        upsampled coarse warp, as DKM's `upsample_preds`; 864 x 1152, or None to skip it.
    theta_rho: certainty above which a match counts as exact (sigma 0), else sigma**2 = 1000.
        The paper leaves its value open; 0.5 is the certainty sigmoid's own decision boundary
        (DKM trains it with binary cross-entropy on whether the match agrees with the scene's
        depth), so a link counts as exact when DKM deems it more likely right than wrong. Far lower values (towards DKM's
        0.05 sampling threshold, which MFT's occlusion threshold 0.95 already mirrors) make
        every visible link exact and reduce MFT to always taking the direct match.
    cache_size: frames whose pyramids are kept (LRU); MFT's 32-frame window plus the
        reference and the current frame is 34.
    max_batch: most pairs of one target matched together.
    Frames are stretched to these resolutions whatever their aspect ratio, as DKM does.
    """

    coarse_resolution: Resolution = (540, 720)
    upsample_resolution: Resolution | None = (864, 1152)
    theta_rho: float = 0.5
    cache_size: int = 34
    max_batch: int = 4

    @classmethod
    def from_extra(cls, extra: dict[str, Any]) -> "DKMSettings":
        """The settings named in EstimatorOptions.extra (unknown names are other backends').

        Resolutions: '540x720', (540, 720) or [540, 720], height first; upsample_resolution
        also None, 'none' or 'off' to skip the refinement pass. UsageError for bad values."""
        settings = cls()
        if "coarse_resolution" in extra:
            settings.coarse_resolution = _resolution("coarse_resolution", extra["coarse_resolution"])
        if "upsample_resolution" in extra:
            value = extra["upsample_resolution"]
            off = value is None or value is False or (isinstance(value, str) and value.strip().lower() in ("none", "off", ""))
            settings.upsample_resolution = None if off else _resolution("upsample_resolution", value)
        if "theta_rho" in extra:
            theta = extra["theta_rho"]
            if isinstance(theta, bool) or not isinstance(theta, (int, float)) or not 0.0 <= theta <= 1.0:
                raise UsageError(f"the DKM setting theta_rho={theta!r} must be a certainty between 0 and 1.")
            settings.theta_rho = float(theta)
        for name in ("cache_size", "max_batch"):
            if name in extra:
                value = extra[name]
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise UsageError(f"the DKM setting {name}={value!r} must be a whole number of at least 1.")
                setattr(settings, name, value)
        up = settings.upsample_resolution
        if up is not None and (up[0] < settings.coarse_resolution[0] or up[1] < settings.coarse_resolution[1]):
            raise UsageError(
                f"the DKM upsample_resolution {up[0]}x{up[1]} is below the coarse_resolution "
                f"{settings.coarse_resolution[0]}x{settings.coarse_resolution[1]}; raise it or set it to none."
            )
        return settings


def _resolution(name: str, value: Any) -> Resolution:
    """(h, w) from 'HxW' or a pair of whole numbers, each at least MIN_RESOLUTION."""
    if isinstance(value, str):
        match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", value)
        pair = (int(match[1]), int(match[2])) if match else None
    elif isinstance(value, (tuple, list)) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        pair = (int(value[0]), int(value[1]))
    else:
        pair = None
    if pair is None or min(pair) < MIN_RESOLUTION:
        raise UsageError(f"the DKM setting {name}={value!r} must be HEIGHTxWIDTH in pixels, each at least {MIN_RESOLUTION}, e.g. 540x720.")
    return pair


@contextmanager
def out_of_memory_as_usage_error(device: torch.device, settings: DKMSettings) -> Iterator[None]:
    """Turn running out of GPU or CPU memory into a UsageError that says how to need less."""
    try:
        yield
    except RuntimeError as exc:  # torch.OutOfMemoryError is a RuntimeError; the CPU allocator raises a plain one
        message = str(exc)
        if not (isinstance(exc, torch.OutOfMemoryError) or "out of memory" in message or "can't allocate memory" in message):
            raise
        h, w = settings.coarse_resolution
        up = settings.upsample_resolution
        refined = f" refined at {up[0]}x{up[1]}" if up else ""
        raise UsageError(
            f"the dkm backend ran out of {device.type} memory matching at {h}x{w}{refined}; set a lower "
            "coarse_resolution and upsample_resolution (e.g. 384x512 and none) or a smaller max_batch or cache_size."
        ) from None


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

    def _match(self, sources: list[_Encoded], target: _Encoded, size: Resolution) -> list[PairFlow]:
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
        with out_of_memory_as_usage_error(self.device, self.settings), torch.inference_mode(), autocast:
            yield


def _frame_size(*images: np.ndarray) -> Resolution:
    """The (H, W) shared by all frames; ValueError for non-RGB-uint8 or mixed sizes."""
    return common_size("DKM", *images)
