"""Results tracked on a smaller grid brought to the source grid the EXRs describe."""
from __future__ import annotations

import math
from collections.abc import Iterator

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from ..coordinates import outside
from ..types import PairFlow


# Passes over a full-size plane that need temporaries (positions, masks) go band by band, each
# band's temporaries about this many bytes, reused from the heap: a full-size temporary is a
# fresh mapping of its own (memory.py), 33 MB a float plane at 4K, and the writers' peak
# memory counts them (a 4K pan with zstd: 1606-1654 MiB against 1769-1848 in one pass).
BAND_BYTES = 1 << 18


def row_bands(height: int, width: int) -> Iterator[slice]:
    """Consecutive row slices covering rows 0..height - 1, each about BAND_BYTES of float32."""
    rows = max(1, BAND_BYTES // (4 * width))
    return (slice(y, min(y + rows, height)) for y in range(0, height, rows))


def upsample(planes: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Planes (C, h, w) float32 (any device) resampled bilinearly to (C, height, width) float32
    on the CPU, pixel centres mapping as torch's align_corners=False (the coordinates
    module's convention), edges held.

    OpenCV's resampling, not torch's: at 4K it is several times faster and exact to float32
    rounding (torch's single-precision source positions err by ~3e-5 of the value there).
    """
    small = np.ascontiguousarray(planes.detach().to("cpu", torch.float32).numpy())
    out = np.empty((small.shape[0], height, width), np.float32)
    for plane, target in zip(small, out):
        cv2.resize(plane, (width, height), dst=target, interpolation=cv2.INTER_LINEAR)
    return torch.from_numpy(out)


def to_source_resolution(result: PairFlow, height: int, width: int) -> PairFlow:
    """A result computed on a scaled grid, brought to the (height, width) source grid, on the
    CPU (the result itself when it is already there).

    Pixel centres map as x_src = (x_est + 0.5) / sx - 0.5 with sx = W_est / W (bilinear
    resampling with align_corners=False, the coordinates module's convention, does exactly
    this), so a displacement of f estimation pixels is f / sx source pixels; sigma scales the
    same way. Positions that leave the source frame (coordinates.outside) get occlusion 1, as
    MFT does on its own grid.
    """
    h, w = result.height, result.width
    if (h, w) == (height, width):
        return result
    sx, sy = w / width, h / height
    # Resampling is linear: the units change on the small grid, a fraction of the pixels.
    scale = torch.tensor([1 / sx, 1 / sy, 1.0, 1 / math.sqrt(sx * sy)], dtype=result.flow.dtype, device=result.flow.device)
    up = upsample(torch.cat([result.flow, result.occlusion, result.sigma]) * scale[:, None, None], height, width)
    flow, occlusion, sigma = up[:2], up[2:3].clamp_(0.0, 1.0), up[3:4]
    xs = torch.arange(width, dtype=flow.dtype).view(1, width)
    ys = torch.arange(height, dtype=flow.dtype).view(height, 1)
    for band in row_bands(height, width):
        occlusion[0, band].masked_fill_(outside(xs + flow[0, band], ys[band] + flow[1, band], width, height), 1.0)
    return PairFlow(flow, occlusion, sigma)


def labels_to_grid(labels: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """A per-pixel label map (C, h, w) (e.g. an ensemble's tracker choice) on the (height,
    width) grid, nearest neighbour: a label is never averaged."""
    if labels.shape[-2:] == (height, width):
        return labels
    return F.interpolate(labels[None], size=(height, width), mode="nearest")[0]
