"""Results tracked on a smaller grid brought to the source grid the EXRs describe."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ..types import PairFlow


def to_source_resolution(result: PairFlow, height: int, width: int) -> PairFlow:
    """A result computed on a scaled grid, brought to the (height, width) source grid.

    Pixel centres map as x_src = (x_est + 0.5) / sx - 0.5 with sx = W_est / W (bilinear
    resampling with align_corners=False does exactly this), so a displacement of f estimation
    pixels is f / sx source pixels; sigma scales the same way. Positions that leave the
    source frame get occlusion 1, as MFT does on its own grid.
    """
    h, w = result.height, result.width
    if (h, w) == (height, width):
        return result
    sx, sy = w / width, h / height
    stacked = torch.cat([result.flow, result.occlusion, result.sigma])[None]
    up = F.interpolate(stacked, size=(height, width), mode="bilinear", align_corners=False)[0]
    flow = up[:2] / torch.tensor([sx, sy], dtype=up.dtype, device=up.device)[:, None, None]
    occlusion = up[2:3].clamp_(0.0, 1.0)
    sigma = up[3:4] / math.sqrt(sx * sy)
    x = torch.arange(width, dtype=flow.dtype, device=flow.device).view(1, width) + flow[0]
    y = torch.arange(height, dtype=flow.dtype, device=flow.device).view(height, 1) + flow[1]
    outside = (x < 0) | (x > width - 1) | (y < 0) | (y > height - 1)
    occlusion[0][outside] = 1.0
    return PairFlow(flow.contiguous(), occlusion, sigma.contiguous())


def labels_to_grid(labels: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """A per-pixel label map (C, h, w) (e.g. an ensemble's tracker choice) on the (height,
    width) grid, nearest neighbour: a label is never averaged."""
    if labels.shape[-2:] == (height, width):
        return labels
    return F.interpolate(labels[None], size=(height, width), mode="nearest")[0]
