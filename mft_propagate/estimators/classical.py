"""The `classical` backend (the default): OpenCV's DIS optical flow with a forward-backward
consistency check, no weights and no GPU.

Per pair it computes the forward flow source->target and the backward flow target->source
on an internal grid (the frame shrunk to at most `max_side` pixels) at DIS's finest pyramid
level, then
    - occlusion: a logistic of the evidence against the link: the forward-backward error over
      a tolerance that grows with the flow length, plus the photometric mismatch of the
      warped target relative to the local contrast; 1 where the flow leaves the image;
    - sigma: a floor plus the locally averaged forward-backward error and the photometric
      error expressed in pixels (divided by the local image gradient),
and resizes all three to the source grid. `refine` computes the same for reference -> frame
with DIS started from MFT's tracked result, which MFT lets compete as one more candidate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import cv2
import numpy as np

from ..device import resolve_device
from ..errors import UsageError
from ..lru import LRUCache
from ..types import PairFlow
from .classical_common import (
    DenseFlow,
    PREPARED_FRAMES,
    check_finest_scale,
    lands_outside,
    pixel_grid,
    prepared,
    resize_to,
    sample_at,
    scaled_side,
    to_grey,
    to_pair_flow,
    working_size,
)
from .registry import EstimatorOptions
from .settings import parse_settings

# The occlusion is a logistic centred (value 0.5) where the evidence reaches 1, e.g. the
# forward-backward error equals its tolerance: 0.5 rejects exactly the links that fail the
# consistency check. It is not a calibrated probability like RAFT's (threshold 0.02 there).
# Along a chain MFT keeps the largest occlusion, so a lower threshold would compound the
# logistic's tails over long chains.
OCCLUSION_THRESHOLD = 0.5

# The sigma ranks chains by their actual error (Spearman 0.63 on real-photograph scenes), also
# where every chain is occluded: MFT takes the most certain one there, not the direct flow.
FALLBACK = "lowest-sigma"

# MFT's chaining reads a pair's edge values beyond its last pixel centres rather than zeros, which
# fade a chain's sigma and occlusion there and hold content that leaves the frame at its edge
# (chain.CandidateSelector). On the development scenes AJ / <δ_avg / OA go from 85.5 / 94.1 /
# 92.3 to 86.4 / 94.2 / 93.1; on the lioness cycle the share of loops under 1 px from 67 to 72 %.
PADDING = "border"

# ClassicalEstimator.refine: each frame's result re-estimated straight from the reference.
REFINES = True

# With every frame refined against the reference, gaps of 1, 4 and 16 frames (and the
# reference) track as well as the paper's seven candidates on the evaluation scenes, for 4 pairs
# a frame instead of 7; `best` keeps the paper's set.
MFT_DELTAS = {"draft": (math.inf, 1, 4, 16), "standard": (math.inf, 1, 4, 16)}

# --quality presets (settings by name; 'standard' is ClassicalConfig's defaults): draft runs
# DIS one pyramid level coarser (a patch every 6 working pixels instead of 3, ~4x cheaper),
# best estimates on a grid twice as large (1280 px: 720p at its own resolution).
QUALITY = {"draft": {"finest_scale": 1}, "standard": {}, "best": {"max_side": 1280}}

# Grey levels (0..255) of sensor and compression noise: the contrast below which a mismatch
# says nothing.
NOISE_LEVEL = 3.0

PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclass
class ClassicalConfig:
    """Settings of the classical backend; lengths are in pixels of the input frames.

    preset: DIS preset, 'ultrafast' | 'fast' | 'medium', of both the forward and the backward
        flow (a cheaper backward flow doubles the tracking error on real footage: its errors
        reach MFT through occlusion and sigma).
    max_side: longest side of the internal grid the flows are computed on (frames larger
        than this are area-averaged down, results resized back); --scale lowers it.
    variational_iterations: DIS variational refinement iterations (-1: the preset's own).
    patch_stride: DIS patch stride, internal pixels (-1: the preset's own).
    descent_iterations: DIS gradient descent iterations per patch (-1: the preset's own).
    finest_scale: DIS's finest pyramid level, 0 = the working grid itself (-1: the preset's
        own, 1 for medium: patches on a grid of half the working resolution). Level 0 is what
        gives sub-pixel precision on real texture.
    fb_tolerance: forward-backward error (pixels) accepted at zero motion ...
    fb_relative: ... plus this fraction of the flow length.
    sharpness: slope of the occlusion logistic: occlusion = 1 / (1 + exp(-sharpness * (evidence - 1))),
        evidence = fb_error / tolerance + mismatch / photometric_tolerance.
    photometric_tolerance: mismatch of the warped target (after removing the local mean,
        relative to the local contrast) that counts as occluded on its own.
    occlusion_median: side (internal pixels) of the median filter over the occlusion, 1 (off),
        3 or 5 (OpenCV's median of float images takes no larger window).
    sigma_floor: sigma of a perfectly consistent flow.
    sigma_fb: weight of the smoothed forward-backward error in sigma.
    sigma_photometric: weight of the photometric error in pixels in sigma.
    window: side (internal pixels) of the box the errors are averaged over for sigma.
    """

    preset: str = "medium"
    max_side: int = 640
    variational_iterations: int = -1
    patch_stride: int = -1
    descent_iterations: int = -1
    finest_scale: int = 0
    fb_tolerance: float = 1.0
    fb_relative: float = 0.02
    sharpness: float = 6.0
    photometric_tolerance: float = 0.6
    occlusion_median: int = 5
    sigma_floor: float = 0.1
    sigma_fb: float = 1.0
    sigma_photometric: float = 0.5
    window: int = 7

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise UsageError(f"classical preset '{self.preset}' is unknown; use one of: {', '.join(PRESETS)}.")
        if self.max_side < 16:
            raise UsageError(f"classical max_side {self.max_side} is too small; use 16 or more.")
        check_finest_scale(self.finest_scale, "classical")
        if not (self.patch_stride == -1 or 1 <= self.patch_stride < 8):  # DIS patches are 8 px wide
            raise UsageError(f"classical patch_stride {self.patch_stride} must be -1 (the preset's) or 1..7.")
        if self.occlusion_median not in (1, 3, 5):
            raise UsageError(f"classical occlusion_median {self.occlusion_median} must be 1 (off), 3 or 5.")
        if self.fb_tolerance <= 0 or self.photometric_tolerance <= 0 or self.window < 1:
            raise UsageError("classical fb_tolerance, photometric_tolerance and window must be positive.")


@dataclass
class _Frame:
    """One frame on the internal grid: grey for DIS; for the photometric error (float32) its
    local-mean-free version, gradient magnitude and local contrast (std of the detail plus
    the noise level)."""

    grey: np.ndarray
    detail: np.ndarray
    gradient: np.ndarray
    contrast: np.ndarray
    size: tuple[int, int]


class ClassicalEstimator:
    """DIS flow + forward-backward check; implements the Estimator, PairEstimator and
    RefiningEstimator protocols.

    Inputs (H, W, 3) uint8 RGB; outputs a PairFlow on the source grid, float32, on `device`.
    """

    def __init__(self, config: ClassicalConfig | None = None, device: str = "cpu") -> None:
        self.config = config or ClassicalConfig()
        self.device = resolve_device(device)
        c = self.config
        self._flow = DenseFlow(PRESETS[c.preset], c.variational_iterations, c.patch_stride, c.descent_iterations, c.finest_scale)
        self._frames: LRUCache[int, _Frame] = LRUCache(PREPARED_FRAMES)
        # refine() runs in the tracker's thread while pairs() may run in a prefetching one: it
        # has its own DIS and frame cache (the reference stays in it, used every frame).
        self._refine_flow = DenseFlow(PRESETS[c.preset], c.variational_iterations, c.patch_stride, c.descent_iterations, c.finest_scale)
        self._refine_frames: LRUCache[int, _Frame] = LRUCache(4)
        self._grids: dict[tuple[int, int], np.ndarray] = {}

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        return self._pair(self._prepare(source), self._prepare(target))

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]:
        """One PairFlow per (key, image) source towards the shared target; frames are prepared once per key."""
        destination = prepared(self._frames, target, self._prepare)
        return [self._pair(prepared(self._frames, source, self._prepare), destination) for source in sources]

    def refine(self, reference: tuple[int, np.ndarray], target: tuple[int, np.ndarray], result: PairFlow) -> PairFlow:
        """The pair reference -> target estimated from the tracked result.flow ((2, H, W) on the
        reference grid, pixels, x first) instead of from zero, with occlusion and sigma as for
        any pair (RefiningEstimator)."""
        source = prepared(self._refine_frames, reference, self._prepare)
        destination = prepared(self._refine_frames, target, self._prepare)
        h, w = source.grey.shape
        start = resize_to(np.ascontiguousarray(result.flow.detach().cpu().numpy().transpose(1, 2, 0)), (h, w))
        start *= np.array([w / source.size[1], h / source.size[0]], np.float32)
        return self._pair(source, destination, self._refine_flow, start)

    def reset(self) -> None:
        self._frames.clear()
        self._refine_frames.clear()

    def _prepare(self, image: np.ndarray) -> _Frame:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {image.shape} {image.dtype}")
        size = image.shape[:2]
        grey = to_grey(image, working_size(*size, self.config.max_side))
        smooth = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), 1.0)
        # Removing the local mean makes the photometric error blind to slow lighting changes.
        detail = smooth - cv2.blur(smooth, (15, 15))
        gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
        # Box sums of float32 can dip just below zero on flat areas (letterbox bars).
        contrast = np.sqrt(np.maximum(cv2.blur(detail * detail, (9, 9)), 0.0)) + NOISE_LEVEL
        return _Frame(grey, detail, _length(gx, gy), contrast, size)

    def _grid(self, shape: tuple[int, int]) -> np.ndarray:
        if shape not in self._grids:
            self._grids[shape] = pixel_grid(*shape)
        return self._grids[shape]

    def _pair(self, source: _Frame, target: _Frame, dis: DenseFlow | None = None, start: np.ndarray | None = None) -> PairFlow:
        """The pair source -> target by `dis` (default the pairs' own), from the working-grid
        flow `start` when given (the backward flow then starts from its inverse)."""
        if source.size != target.size:
            raise ValueError(f"source {source.size} and target {target.size} differ in size")
        c = self.config
        dis = dis or self._flow
        grid = self._grid(source.grey.shape)
        forward = dis(source.grey, target.grey, start)
        # q - f(q) is where target pixel q came from when the flow is smooth: -f there inverts f.
        backward = dis(target.grey, source.grey, None if start is None else -sample_at(forward, -forward, grid))
        # Internal pixels per input pixel (the same on both axes up to rounding).
        shrink = source.grey.shape[1] / source.size[1]

        loop = forward + sample_at(backward, forward, grid)
        fb_error = _length(loop[..., 0], loop[..., 1])
        tolerance = c.fb_tolerance * shrink + c.fb_relative * _length(forward[..., 0], forward[..., 1])
        mismatch = np.abs(sample_at(target.detail, forward, grid) - source.detail)
        # Mismatch relative to the local contrast: comparable between fur and grass.
        relative = cv2.blur(mismatch, (5, 5)) / source.contrast
        # Evidence adds up: a link half-failing both checks is as suspect as one failing either.
        # The forward-backward part is averaged over 5x5 like the photometric one: a single
        # inconsistent pixel inside a consistent surface is noise, not an occlusion.
        ratio = cv2.blur(fb_error / tolerance, (5, 5)) + relative / c.photometric_tolerance
        occlusion = 1.0 / (1.0 + np.exp(-c.sharpness * (ratio - 1.0)))
        if c.occlusion_median > 1:
            # A pixel whose evidence disagrees with most of its neighbours is noise of the
            # per-pixel checks (specks in motion-blurred grass, holes in a surface), not an
            # occlusion edge, which the median keeps where it is.
            occlusion = cv2.medianBlur(occlusion.astype(np.float32), c.occlusion_median)
        occlusion[lands_outside(forward, grid)] = 1.0

        box = (c.window, c.window)
        # A grey-level mismatch over the local gradient is the displacement that explains it.
        photometric_px = cv2.blur(mismatch, box) / (cv2.blur(source.gradient, box) + 2.0)
        sigma = np.sqrt(
            (c.sigma_floor * shrink) ** 2 + (c.sigma_fb * cv2.blur(fb_error, box)) ** 2 + (c.sigma_photometric * photometric_px) ** 2
        )

        flow = resize_to(forward, source.size) / np.array([shrink, source.grey.shape[0] / source.size[0]], np.float32)
        occlusion = np.clip(resize_to(occlusion.astype(np.float32), source.size), 0.0, 1.0)
        sigma = resize_to(sigma.astype(np.float32), source.size) / shrink
        return to_pair_flow(flow, occlusion, sigma, self.device)


SETTINGS = ClassicalConfig  # what options.extra may set (estimators.settings reads it)


def build(options: EstimatorOptions) -> ClassicalEstimator:
    """The classical estimator for the given options (extra: any ClassicalConfig field by name;
    options.scale lowers max_side)."""
    config = parse_settings(ClassicalConfig, options.extra, "classical")
    return ClassicalEstimator(replace(config, max_side=working_side(options)), options.device)


def working_side(options: EstimatorOptions) -> int:
    """The longest side of the grid the estimator built from `options` computes flows on."""
    return scaled_side(parse_settings(ClassicalConfig, options.extra, "classical").max_side, options.scale)


def _length(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """sqrt(x**2 + y**2), float32. Not cv2.magnitude: its IPP path rounds the last bit
    differently with the inputs' memory alignment, so two processes (farm tasks) would disagree."""
    return np.sqrt(x * x + y * y)
