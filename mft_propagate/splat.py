"""Forward (push) splatting along a flow with bilinear weights.

Sampling (`grid_sample`) pulls values from where a pixel comes from; splatting pushes each
source pixel's values to where it goes. MFT results live on the reference grid and point
forward (p_frame = p_ref + flow(p_ref)), so carrying reference-grid data onto a frame's grid
is a splat: each source pixel spreads over the four target pixels around its landing point
with bilinear weights, and every target pixel divides by the weight it received.

Typical use (carry premultiplied paint forward, ignoring occluded source pixels):

    accumulated, weight_sum = splat(paint, result.flow, visibility(result.occlusion, 0.02))
    accumulated, weight_sum = fill_holes(accumulated, weight_sum)
    paint_in_frame = normalize(accumulated, weight_sum)
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .coordinates import pixel_grid


def splat(
    values: torch.Tensor,
    flow: torch.Tensor,
    weights: torch.Tensor | None = None,
    size: tuple[int, int] | None = None,
    slopes: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Push `values` from the source grid along `flow` onto a target grid.

    Convention:
        - values: (C, H, W) float, on the source grid
        - flow: (2, H, W) float32, pixels, x first; source pixel p lands at p + flow(p),
          pixel centres at integer coordinates (mft_propagate.coordinates)
        - weights: (1, H, W) float >= 0 per source pixel (e.g. visibility()); None means 1
        - size: (H_out, W_out) of the target grid; None means (H, W)
        - slopes: optional (K, 2, H, W), K <= C: the derivative of the first K values with
          respect to the target position (x, y), so that a target pixel q receives
          values + slopes . (q - landing point) instead of the plain values (first-order
          splatting: exact for values that vary linearly over the target, e.g. coordinates
          under an affine flow)
    Returns (accumulated (C, H_out, W_out), weight_sum (1, H_out, W_out)) with
        accumulated[:, q] = sum_p weights[p] * b(p + flow(p), q) * values[:, p]
        weight_sum[:, q]  = sum_p weights[p] * b(p + flow(p), q)
    where b is the bilinear tent (1 - |dx|)(1 - |dy|) over the four pixels around the landing
    point; normalize() turns them into weighted means. Mass is conserved: weight_sum adds up
    to the total weight of the source pixels, less the part of each tent that falls outside
    the target. Non-finite flows or weights contribute nothing.
    """
    channels, height, width = values.shape
    out_h, out_w = size if size is not None else (height, width)
    device = values.device
    xs, ys = pixel_grid(height, width, device) + flow.float()  # landing points
    w = torch.ones(height, width, device=device) if weights is None else weights[0].float()
    x0, y0 = torch.floor(xs), torch.floor(ys)
    # Accumulating into a target padded by one pixel lets the four corners go unchecked: only
    # points whose whole tent misses the target (or non-finite ones) need dropping.
    reaches = (x0 >= -1) & (x0 <= out_w - 1) & (y0 >= -1) & (y0 <= out_h - 1) & torch.isfinite(w)
    w = torch.where(reaches, w, torch.zeros_like(w)).reshape(1, -1)
    fx = torch.where(reaches, xs - x0, torch.zeros_like(xs)).reshape(-1)
    fy = torch.where(reaches, ys - y0, torch.zeros_like(ys)).reshape(-1)
    padded_w = out_w + 2
    base = ((torch.where(reaches, y0, torch.zeros_like(y0)) + 1) * padded_w).reshape(-1).long()
    base += (torch.where(reaches, x0, torch.zeros_like(x0)) + 1).reshape(-1).long()

    # The weight travels as one more channel, so one scatter per corner accumulates both.
    # Buffers are reused across the corners: at video sizes, fresh allocations cost more
    # than the arithmetic.
    payload = torch.empty(channels + 1, height * width, device=device, dtype=torch.float32)
    torch.mul(values.reshape(channels, -1), w, out=payload[:channels])
    payload[channels] = w[0]
    corner = torch.empty_like(payload)
    if slopes is not None:
        first = slopes.shape[0]
        slope_x = slopes[:, 0].reshape(first, -1) * w
        slope_y = slopes[:, 1].reshape(first, -1) * w
        # slopes . (corner - landing point) at corner (0, 0); the other corners add slope_x / slope_y.
        at_origin = -(slope_x * fx + slope_y * fy)
        offset = torch.empty_like(at_origin)
    accumulated = torch.zeros(channels + 1, (out_h + 2) * padded_w, device=device, dtype=torch.float32)
    gx, gy = 1.0 - fx, 1.0 - fy
    tent = torch.empty_like(fx)
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        torch.mul(fx if dx else gx, fy if dy else gy, out=tent)
        torch.mul(payload, tent, out=corner)
        if slopes is not None:
            offset.copy_(at_origin)
            if dx:
                offset += slope_x
            if dy:
                offset += slope_y
            corner[:first].addcmul_(offset, tent)
        # Shifting the target view instead of the indices saves an index add per corner.
        accumulated[:, dy * padded_w + dx :].index_add_(1, base, corner)
    accumulated = accumulated.reshape(channels + 1, out_h + 2, padded_w)[:, 1:-1, 1:-1]
    return accumulated[:channels], accumulated[channels:]


def normalize(accumulated: torch.Tensor, weight_sum: torch.Tensor, min_weight: float = 1e-6) -> torch.Tensor:
    """accumulated / weight_sum, (C, H, W); 0 where weight_sum < min_weight (nothing landed)."""
    covered = weight_sum >= min_weight
    return torch.where(covered, accumulated / weight_sum.clamp_min(min_weight), torch.zeros_like(accumulated))


def _max_filter(image: torch.Tensor, radius: int, outside: float) -> torch.Tensor:
    """Separable (2 * radius + 1)**2 max filter of (C, H, W); `outside` fills beyond the border."""
    k = 2 * radius + 1
    padded = F.pad(image, (radius, radius, radius, radius), value=outside)
    height, width = image.shape[-2:]
    rows = padded[..., 0:width]
    for i in range(1, k):
        rows = torch.maximum(rows, padded[..., i : i + width])
    result = rows[..., 0:height, :]
    for i in range(1, k):
        result = torch.maximum(result, rows[..., i : i + height, :])
    return result


def closing(image: torch.Tensor, radius: int = 1) -> torch.Tensor:
    """Grey-scale morphological closing (max filter, then min filter) of (C, H, W) >= 0.

    Fills dark pits up to 2 * radius pixels wide and leaves monotone edges and bright regions
    unchanged, so it closes splatting pin-holes without growing a region's outline. Outside
    the image counts as 0 (nothing grows in from the border) and the result is never below
    the input.
    """
    dilated = _max_filter(image, radius, outside=0.0)
    eroded = -_max_filter(-dilated, radius, outside=0.0)
    return torch.maximum(image, eroded)


def fill_holes(
    accumulated: torch.Tensor,
    weight_sum: torch.Tensor,
    min_weight: float = 1e-3,
    radius: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Fill pin-holes of a splat: enclosed target pixels that received (almost) no weight.

    Where a flow stretches the source (zoom-in, a slanted surface turning towards the
    camera), neighbouring source pixels land more than one pixel apart and some target
    pixels inside the covered region receive nothing. A pixel is a hole when its weight_sum
    is below `min_weight` but the morphological closing (`radius`) of the coverage mask
    covers it; a hole gets the mean of accumulated and of weight_sum over the covered pixels
    among its (2 * radius + 1)**2 neighbours (normalised convolution), so normalize() then
    gives the weighted mean of the neighbours. Uncovered areas wider than 2 * radius pixels (new
    content) stay empty. Shapes as returned by splat(): (C, H, W) and (1, H, W).
    """
    covered = weight_sum >= min_weight
    if bool(covered.all()):
        return accumulated, weight_sum
    holes = (closing(covered.float(), radius) > 0.5) & ~covered
    ys, xs = holes[0].nonzero(as_tuple=True)
    if ys.numel() == 0:
        return accumulated, weight_sum
    # Only the (usually few) hole pixels are averaged: gather their neighbourhoods.
    stacked = torch.cat([accumulated, weight_sum])
    padded = F.pad(stacked, (radius, radius, radius, radius))
    landed = F.pad(covered.to(stacked.dtype), (radius, radius, radius, radius))
    total = torch.zeros(stacked.shape[0], ys.numel(), device=stacked.device, dtype=stacked.dtype)
    count = torch.zeros(1, ys.numel(), device=stacked.device, dtype=stacked.dtype)
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            total += padded[:, ys + dy, xs + dx]
            count += landed[:, ys + dy, xs + dx]
    filled = stacked.clone()
    filled[:, ys, xs] = total / count
    return filled[:-1], filled[-1:]


def visibility(occlusion: torch.Tensor, threshold: float) -> torch.Tensor:
    """Splatting weight in [0, 1] of each source pixel from its occlusion probability.

    MFT treats occlusion <= threshold as visible (RAFT 0.02, RoMa / DKM 0.95). The weight falls
    linearly from 1 to 0 over a width w = min(threshold, 1 - threshold) centred on the
    threshold, so it is exactly 1/2 there (RAFT: 1 up to 0.01, 0 from 0.03; RoMa: 1 up to
    0.925, 0 from 0.975): an alpha cut at 1/2 agrees with MFT's own visible / hidden decision,
    a hidden pixel landing on the same target pixel as a visible one loses to it, and
    borderline pixels give soft edges.
    occlusion: (1, H, W) float in [0, 1]; returns (1, H, W) float32.
    """
    occlusion = occlusion.float()
    width = min(threshold, 1.0 - threshold)
    if width <= 0.0:
        return (occlusion <= threshold).float()
    return ((threshold + width / 2 - occlusion) / width).clamp(0.0, 1.0)
