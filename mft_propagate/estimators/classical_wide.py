"""The `classical-wide` backend: a weights-free wide-baseline dense matcher for MFT.

SIFT matches over the whole frame (ratio test, mutual check) are densified by local affine
models: one per cell of a regular grid, fitted with RANSAC to the matches near the cell and
blended smoothly across cells. DIS refines that model flow to subpixel precision, so large
motions that defeat coarse-to-fine flow alone are still found, and per region it competes
with plain DIS flow (better on small non-rigid motion), both at DIS's finest pyramid level
as in the classical backend; the one that aligns the images
better wins. The certainty rho in [0, 1] is the product of the local density of matches that
agree with a model, the photometric agreement (local normalised cross-correlation of the
source with the warped target) and the closeness of the flow to the matches' model.

In MFT it behaves like the paper's dense matchers (RoMa, DKM): occlusion = 1 - rho,
sigma**2 = 1000 where rho <= theta_rho, occlusion threshold 0.95; but where it is certain its
sigma is `certain_sigma` (CERTAIN_SIGMA px), not 0: unlike RoMa's, its certain positions are
not more precise than the classical backend's, so in an ensemble (tracking/ensemble.py,
'selective') it gives a pixel its position only where the flow tracker is less sure than that.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import cv2
import numpy as np
import torch

from ..device import resolve_device
from ..errors import UsageError
from ..lru import LRUCache
from ..types import PairFlow
from .classical_common import PREPARED_FRAMES, DenseFlow, check_finest_scale, lands_outside, pixel_grid, prepared, resize_to, sample_at, scaled_side, to_grey, to_pair_flow, working_size
from .classical_matches import Features, detect, match
from .dense_matching.adapter import certainty_to_mft
from .registry import EstimatorOptions
from .settings import parse_settings

OCCLUSION_THRESHOLD = 0.95

# The sigma of a certain flow, pixels. Its certain positions are off by a median 0.09 px but
# by 6 px RMS (outliers the certainty does not see; the development scenes), and they beat the
# classical backend's only where that one's sigma exceeds about 1-2 px: at 2 px the ensemble
# takes classical-wide's position on 1 % of the pixels (dev scenes) and loses nothing.
CERTAIN_SIGMA = 2.0

# MFT reads a pair's edge values beyond its last pixel centres, as with the classical backend
# (see PADDING there): zero padding fades a chain's sigma there, and the ensemble's selective
# rule, which takes this member's position where its sigma is lower, would favour such chains.
PADDING = "border"

# --quality presets (settings by name; 'standard' is WideConfig's defaults): the working grid;
# draft also refines one pyramid level coarser (~4x cheaper DIS), as the classical backend's.
QUALITY = {"draft": {"max_side": 640, "finest_scale": 1}, "standard": {}, "best": {"max_side": 1920}}


@dataclass
class WideConfig:
    """Settings of classical-wide; lengths in pixels of the internal grid unless said otherwise.

    max_side: longest side of the internal grid (larger frames are area-averaged down).
    features: SIFT features detected per frame.
    ratio: Lowe's ratio test threshold.
    cell: side of the grid cells carrying one local affine model each.
    reach: matches within reach * cell of a cell's centre fit its model.
    min_matches: fewest RANSAC inliers for a cell model to count.
    ransac_threshold: RANSAC reprojection threshold.
    support: inlier density (inliers per cell, smoothed) at which support reaches 1 - 1/e.
    ncc_window: side of the window of the normalised cross-correlation.
    ncc_floor: NCC at or below which a match is certainly wrong (rho 0); rho grows linearly to 1 at NCC 1.
    refine: DIS preset ('ultrafast' | 'fast' | 'medium') of the refinements that compete with
        each other per pixel (from the matches' model, and plain), or 'none' (the model alone).
    finest_scale: DIS's finest pyramid level of those refinements, 0 = the internal grid itself
        (as the classical backend: sub-pixel precision on real texture; -1: the preset's own, 1
        for medium, patches on a grid of half the resolution).
    residual_scale: distance of the flow from the matches' model at which rho drops by 1/e.
    theta_rho: certainty above which the flow counts as certain for MFT (sigma certain_sigma),
        else sigma**2 = 1000.
    certain_sigma: sigma (pixels of the input frames) of a certain flow. Not the dense matchers'
        0: a SIFT-densified match is not exact (see CERTAIN_SIGMA).
    """

    max_side: int = 960
    features: int = 3000
    ratio: float = 0.8
    cell: int = 48
    reach: float = 1.5
    min_matches: int = 6
    ransac_threshold: float = 3.0
    support: float = 2.0
    ncc_window: int = 9
    ncc_floor: float = 0.3
    refine: str = "medium"
    finest_scale: int = 0
    residual_scale: float = 6.0
    theta_rho: float = 0.5
    certain_sigma: float = CERTAIN_SIGMA

    def __post_init__(self) -> None:
        if self.refine not in REFINE_PRESETS:
            raise UsageError(f"classical-wide refine '{self.refine}' is unknown; use one of: {', '.join(REFINE_PRESETS)}.")
        if self.certain_sigma < 0:
            raise UsageError(f"classical-wide certain_sigma {self.certain_sigma} must be a standard deviation, 0 or more.")
        if not 0.0 <= self.theta_rho <= 1.0:
            raise UsageError(f"classical-wide theta_rho {self.theta_rho} must be a certainty between 0 and 1.")
        if self.max_side < 32 or self.cell < 8 or self.min_matches < 3 or self.features < 8:
            raise UsageError("classical-wide needs max_side >= 32, cell >= 8, min_matches >= 3 and features >= 8.")
        check_finest_scale(self.finest_scale, "classical-wide")
        if not 0.0 < self.ratio <= 1.0 or not -1.0 <= self.ncc_floor < 1.0:
            raise UsageError("classical-wide ratio must be in (0, 1] and ncc_floor in [-1, 1).")


REFINE_PRESETS = {
    "none": None,
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclass
class _Frame:
    grey: np.ndarray
    features: Features
    size: tuple[int, int]


def local_affine_flow(
    source_points: np.ndarray, target_points: np.ndarray, shape: tuple[int, int], config: WideConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Dense flow from matches by blended per-cell affine models, and the inlier density.

    source_points, target_points: (M, 2) float32 pixels, x first. shape: (h, w) of the grid.
    Returns flow (h, w, 2) float32 and support (h, w) float32, the density of matches that
    agree with a cell model (`match_density`).
    """
    h, w = shape
    rows, cols = -(-h // config.cell), -(-w // config.cell)
    params = np.zeros((rows, cols, 6), np.float32)
    inliers = np.zeros((rows, cols), np.float32)
    centres = (np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2) + 0.5) * config.cell - 0.5
    agreeing = np.zeros(len(source_points), bool)  # inlier of at least one cell model
    if len(source_points) >= config.min_matches:
        distance = np.linalg.norm(centres[:, None, :] - source_points[None, :, :], axis=2)
        near = distance < config.reach * config.cell
        for index in np.flatnonzero(near.sum(axis=1) >= config.min_matches):
            chosen = near[index]
            model, mask = cv2.estimateAffine2D(
                source_points[chosen], target_points[chosen], method=cv2.RANSAC, ransacReprojThreshold=config.ransac_threshold
            )
            count = 0 if mask is None else int(mask.sum())
            if model is not None and count >= config.min_matches:
                params[index // cols, index % cols] = model.reshape(6)
                inliers[index // cols, index % cols] = count
                agreeing[np.flatnonzero(chosen)[mask[:, 0] > 0]] = True
    # Normalised convolution over the cell grid: neighbours' models fill cells without one and
    # blend across cell borders; a model weighs by its inlier count.
    weight = _cell_blur(inliers)
    blended = _cell_blur(params * inliers[..., None]) / np.maximum(weight, 1e-6)[..., None]
    support = match_density(source_points[agreeing], shape, config.cell)
    # Resized to whole cells, then cropped, so that each model stays centred on its cell.
    covered = (rows * config.cell, cols * config.cell)
    model = resize_to(np.ascontiguousarray(blended), covered)[:h, :w]
    x, y = pixel_grid(h, w)
    target_x = model[..., 0] * x + model[..., 1] * y + model[..., 2]
    target_y = model[..., 3] * x + model[..., 4] * y + model[..., 5]
    flow = np.stack([target_x - x, target_y - y], -1).astype(np.float32)
    flow[resize_to(weight, covered)[:h, :w] < 1e-3] = 0.0
    return flow, support


def match_density(points: np.ndarray, shape: tuple[int, int], cell: int) -> np.ndarray:
    """(h, w) float32: matches per cell area near each pixel, a Gaussian of std cell / 2 over
    the (M, 2) points, x first."""
    h, w = shape
    counts = np.zeros(shape, np.float32)
    ix = np.clip(np.rint(points[:, 0]).astype(np.int64), 0, w - 1)
    iy = np.clip(np.rint(points[:, 1]).astype(np.int64), 0, h - 1)
    np.add.at(counts, (iy, ix), 1.0)
    # The Gaussian kernel sums to 1; times cell**2 turns matches per pixel into per cell.
    return cv2.GaussianBlur(counts, (0, 0), cell / 2, borderType=cv2.BORDER_CONSTANT) * float(cell * cell)


def _cell_blur(field: np.ndarray) -> np.ndarray:
    return cv2.GaussianBlur(field, (0, 0), 1.0, borderType=cv2.BORDER_REPLICATE)


def local_ncc(a: np.ndarray, b: np.ndarray, window: int) -> np.ndarray:
    """(h, w) normalised cross-correlation of two float32 images over window x window boxes;
    near 0 where either is flat (the variances carry a small floor)."""
    size = (window, window)
    mean_a, mean_b = cv2.blur(a, size), cv2.blur(b, size)
    covariance = cv2.blur(a * b, size) - mean_a * mean_b
    variance_a = np.maximum(cv2.blur(a * a, size) - mean_a**2, 0.0) + 4.0
    variance_b = np.maximum(cv2.blur(b * b, size) - mean_b**2, 0.0) + 4.0
    return covariance / np.sqrt(variance_a * variance_b)


class WideEstimator:
    """SIFT matches, local affine densification, DIS refinement; Estimator and PairEstimator.

    Inputs (H, W, 3) uint8 RGB; output PairFlow on the source grid, float32, on `device`, with
    occlusion = 1 - rho and sigma in {0, sqrt(1000)} as for a dense matcher.
    """

    def __init__(self, config: WideConfig | None = None, device: str = "cpu") -> None:
        self.config = config or WideConfig()
        self.device = resolve_device(device)
        preset = REFINE_PRESETS[self.config.refine]
        self._flow = DenseFlow(preset, finest_scale=self.config.finest_scale) if preset is not None else None
        self._frames: LRUCache[int, _Frame] = LRUCache(PREPARED_FRAMES)

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        return self._pair(self._prepare(source), self._prepare(target))[0]

    def pairs(self, sources: Sequence[tuple[int, np.ndarray]], target: tuple[int, np.ndarray]) -> list[PairFlow]:
        """One PairFlow per (key, image) source towards the shared target; SIFT runs once per key."""
        destination = prepared(self._frames, target, self._prepare)
        return [self._pair(prepared(self._frames, source, self._prepare), destination)[0] for source in sources]

    def reset(self) -> None:
        self._frames.clear()

    def certainty(self, source: np.ndarray, target: np.ndarray) -> tuple[PairFlow, torch.Tensor]:
        """The PairFlow and the raw certainty rho (1, H, W) float32 in [0, 1] on the source grid."""
        return self._pair(self._prepare(source), self._prepare(target))

    def _prepare(self, image: np.ndarray) -> _Frame:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {image.shape} {image.dtype}")
        grey = to_grey(image, working_size(*image.shape[:2], self.config.max_side))
        return _Frame(grey, detect(grey, self.config.features), image.shape[:2])

    def _pair(self, source: _Frame, target: _Frame) -> tuple[PairFlow, torch.Tensor]:
        if source.size != target.size:
            raise ValueError(f"source {source.size} and target {target.size} differ in size")
        c = self.config
        shape = source.grey.shape
        source_points, target_points = match(source.features, target.features, c.ratio)
        model, support = local_affine_flow(source_points, target_points, shape, c)
        grid = pixel_grid(*shape)
        source_f, target_f = source.grey.astype(np.float32), target.grey.astype(np.float32)
        if self._flow is None:
            flow = model
            ncc = local_ncc(source_f, sample_at(target_f, flow, grid), c.ncc_window)
        else:
            # Two refinements compete per pixel, judged by how well they align the images:
            # DIS from the matches' model (wide motion: DIS refines the residual against the
            # target pulled back by the model; source p matches it at q = p + residual, i.e.
            # the target at q + model(q)), and plain DIS (small motion, non-rigid detail the
            # cell models blur).
            residual = self._flow(source.grey, sample_at(target.grey, model, grid))
            anchored = residual + sample_at(model, residual, grid)
            plain = self._flow(source.grey, target.grey)
            ncc_anchored = local_ncc(source_f, sample_at(target_f, anchored, grid), c.ncc_window)
            ncc_plain = local_ncc(source_f, sample_at(target_f, plain, grid), c.ncc_window)
            # Decided over a wide window so that the choice follows regions, not pixel noise.
            take_plain = cv2.blur(ncc_plain, (15, 15)) > cv2.blur(ncc_anchored, (15, 15))
            flow = np.where(take_plain[..., None], plain, anchored)
            ncc = np.where(take_plain, ncc_plain, ncc_anchored)
        # Far from what the matches say, a flow may have fitted unmatched (new, occluding)
        # content: trust it less.
        departure = flow - model
        agreement = np.exp(-((np.sqrt(departure[..., 0] ** 2 + departure[..., 1] ** 2) / c.residual_scale) ** 2))
        rho = (1.0 - np.exp(-support / c.support)) * np.clip((ncc - c.ncc_floor) / (1.0 - c.ncc_floor), 0.0, 1.0) * agreement
        rho[lands_outside(flow, grid)] = 0.0

        scale = np.array([shape[1] / source.size[1], shape[0] / source.size[0]], np.float32)
        flow = resize_to(flow, source.size) / scale
        rho_t = torch.from_numpy(np.clip(resize_to(rho.astype(np.float32), source.size), 0.0, 1.0))[None]
        occlusion, sigma = certainty_to_mft(rho_t, c.theta_rho, c.certain_sigma)
        pair = to_pair_flow(flow, occlusion[0].numpy(), sigma[0].numpy(), self.device)
        return pair, rho_t.to(self.device)


SETTINGS = WideConfig  # what options.extra may set (estimators.settings reads it)


def build(options: EstimatorOptions) -> WideEstimator:
    """The classical-wide estimator (extra: any WideConfig field by name; options.scale lowers max_side)."""
    config = parse_settings(WideConfig, options.extra, "classical-wide")
    return WideEstimator(replace(config, max_side=working_side(options)), options.device)


def working_side(options: EstimatorOptions) -> int:
    """The longest side of the grid the estimator built from `options` matches on."""
    return scaled_side(parse_settings(WideConfig, options.extra, "classical-wide").max_side, options.scale)
