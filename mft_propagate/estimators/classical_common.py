"""Helpers shared by the weights-free estimators: working resolution, warping, their frame
cache and packing numpy fields into a `PairFlow`.

Convention for every field here: numpy (H, W) or (H, W, C) float32 on a pixel grid whose
pixel centres sit at integer coordinates; flows are (H, W, 2), pixels, x first (the numpy
form of mft_propagate.coordinates).
"""
from __future__ import annotations

from typing import Callable, Hashable, TypeVar

import cv2
import numpy as np
import torch

from .. import coordinates
from ..errors import UsageError
from ..lru import LRUCache
from ..types import PairFlow

V = TypeVar("V")


class DenseFlow:
    """OpenCV's DIS optical flow as a pure function of its two images.

    DIS lowers its finest pyramid scale in place when an image is too small for the preset,
    so one object would give the same pair different flows depending on what it computed
    before; the preset's scale is restored before every call, so that every pair (and every
    farm task computing it) gets the same result.
    Call with two (H, W) uint8 grey images, and optionally an initial (H, W, 2) float32 flow
    to start from (DIS then refines it through its whole pyramid instead of starting at zero);
    returns (H, W, 2) float32, pixels, x first.
    """

    def __init__(
        self,
        preset: int,
        variational_iterations: int = -1,
        patch_stride: int = -1,
        descent_iterations: int = -1,
        finest_scale: int = -1,
    ):
        self._dis = cv2.DISOpticalFlow_create(preset)
        if finest_scale >= 0:
            self._dis.setFinestScale(finest_scale)
        if variational_iterations >= 0:
            self._dis.setVariationalRefinementIterations(variational_iterations)
        if patch_stride > 0:
            self._dis.setPatchStride(patch_stride)
        if descent_iterations > 0:
            self._dis.setGradientDescentIterations(descent_iterations)
        self._finest_scale = self._dis.getFinestScale()

    def __call__(self, source: np.ndarray, target: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        self._dis.setFinestScale(self._finest_scale)
        start = None if initial is None else np.array(initial, dtype=np.float32, order="C")  # DIS writes into it
        return self._dis.calc(source, target, start)


def check_finest_scale(value: int, backend: str) -> None:
    """UsageError unless `value` is a DIS finest pyramid level the backends accept: -1 (the
    preset's own) or 0..4."""
    if not -1 <= value <= 4:
        raise UsageError(f"{backend} finest_scale {value} must be -1 (the preset's) or 0..4.")


def working_size(height: int, width: int, max_side: int) -> tuple[int, int]:
    """(h, w) of the internal grid: the input shrunk so that its longer side is <= max_side
    (never enlarged). UsageError below 16 pixels a side, where DIS fails or even crashes."""
    scale = min(1.0, max_side / max(height, width))
    size = max(1, round(height * scale)), max(1, round(width * scale))
    if min(size) < 16:
        raise UsageError(f"frames of {width}x{height} shrink to {size[1]}x{size[0]} on the working grid (longest side {max_side}), too thin for optical flow; crop them or raise --scale.")
    return size


def scaled_side(max_side: int, scale: float) -> int:
    """A working-grid cap lowered by --scale (never below 16 pixels)."""
    return max(16, round(max_side * scale))


def to_grey(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (h, w) uint8 luma, area-averaged down to size = (h, w)."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if grey.shape != size:
        grey = cv2.resize(grey, (size[1], size[0]), interpolation=cv2.INTER_AREA)
    return grey


def pixel_grid(height: int, width: int) -> np.ndarray:
    """(2, H, W) float32 numpy pixel-centre coordinates, x first (coordinates.pixel_grid)."""
    return coordinates.pixel_grid(height, width).numpy()


def sample_at(field: np.ndarray, flow: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """`field` bilinearly sampled at p + flow(p); beyond the border the edge value is repeated.

    field: (H', W') or (H', W', C) float32; flow: (H, W, 2) on the grid `grid`. Returns (H, W[, C]).
    """
    x, y = grid
    return cv2.remap(field, x + flow[..., 0], y + flow[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def lands_outside(flow: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(H, W) bool: p + flow(p) leaves the image (coordinates.outside: not in [0, W) x [0, H));
    flow (H, W, 2) on `grid` (pixel_grid)."""
    x, y = grid
    h, w = flow.shape[:2]
    return coordinates.outside(x + flow[..., 0], y + flow[..., 1], w, h)


def resize_to(field: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bilinear resize of an (h, w[, C]) float32 field to size = (H, W), pixel-area aligned
    (half-pixel centres), values unchanged; the caller rescales displacements."""
    if field.shape[:2] == size:
        return field
    return cv2.resize(field, (size[1], size[0]), interpolation=cv2.INTER_LINEAR)


def to_pair_flow(flow: np.ndarray, occlusion: np.ndarray, sigma: np.ndarray, device: torch.device) -> PairFlow:
    """Pack (H, W, 2) flow, (H, W) occlusion and (H, W) sigma into a float32 PairFlow on `device`."""
    return PairFlow(
        flow=torch.from_numpy(np.ascontiguousarray(flow.transpose(2, 0, 1), dtype=np.float32)).to(device),
        occlusion=torch.from_numpy(np.ascontiguousarray(occlusion[None], dtype=np.float32)).to(device),
        sigma=torch.from_numpy(np.ascontiguousarray(sigma[None], dtype=np.float32)).to(device),
    )


# Frames the classical estimators keep prepared (lru.LRUCache): MFT reuses the reference at
# every frame and each frame for the next max(deltas) frames, so 80 covers the default deltas
# (2 * 32 and the reference) with room to spare.
PREPARED_FRAMES = 80


def prepared(cache: LRUCache[Hashable, V], frame: tuple[Hashable, np.ndarray], prepare: Callable[[np.ndarray], V]) -> V:
    """prepare(image) of a (key, image) frame, kept in `cache` by key."""
    key, image = frame
    return cache.get_or_make(key, lambda: prepare(image))
