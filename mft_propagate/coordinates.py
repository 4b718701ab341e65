"""Pixel coordinates: the one convention of the package, and the helpers that apply it.

Convention (every module that handles positions, flows or grids uses this one):
    - a position is (x, y) in pixels, x right, y down, x first in every array ((2, ...) or
      (..., 2)); pixel (row i, column j) has its centre at (x, y) = (j, i): pixel centres
      at integer coordinates
    - a flow is (2, H, W) float32 on the source grid: p_target = p_source + flow(p_source)
    - inside: a position lies in a W x H image when 0 <= x < W and 0 <= y < H. This is the
      official MFT's rule (its chaining marks everything else occluded; the test vectors of
      tests/data/mft_chain are computed with it) and the one docs/DESIGN.md states; every
      "is it outside the frame" test goes through `outside`
    - normalised coordinates, as torch's grid_sample / interpolate take them:
        align_corners=True:  x_n = x * 2 / (W - 1) - 1   (the outermost pixel centres at +-1)
        align_corners=False: x_n = (2 x + 1) / W - 1     (the image's outer edges at +-1,
                                                          centres at -1 + 1/W .. 1 - 1/W)
    - sampling: bilinear at pixel centres (align_corners=True), zero or the edge value
      beyond the border (`sample`)
"""
from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch
import torch.nn.functional as F

Array = TypeVar("Array", np.ndarray, torch.Tensor)


def pixel_grid(
    height: int, width: int, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """(2, H, W) pixel-centre coordinates, x first: grid[:, i, j] = (j, i)."""
    ys, xs = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return torch.stack((xs, ys))


def outside(x: Array, y: Array, width: int | float | Array, height: int | float | Array) -> Array:
    """True where the position (x, y) (pixels, any shape, numpy or torch) leaves the image,
    i.e. is not in [0, W) x [0, H) (the module's inside rule)."""
    return (x < 0) | (x >= width) | (y < 0) | (y >= height)


def normalising_scale(
    height: int, width: int, device: torch.device | str | None = None
) -> torch.Tensor:
    """(2, 1, 1) float32 (2 / (W - 1), 2 / (H - 1)): pixels * scale - 1 is the align_corners=True
    normalised position. Each factor is computed in float64 and rounded to float32 once (the
    official MFT's arithmetic); a one-pixel side uses 2 (its only centre maps to -1)."""
    factors = np.array([2 / max(width - 1, 1), 2 / max(height - 1, 1)]).astype(np.float32)
    return torch.from_numpy(factors).to(device).view(2, 1, 1)


def to_normalised(positions: torch.Tensor, height: int, width: int, align_corners: bool) -> torch.Tensor:
    """(2, ...) pixel positions, x first, as normalised coordinates of an H x W image (see the
    module docstring for both conventions)."""
    shape = (2,) + (1,) * (positions.dim() - 1)
    if align_corners:
        return positions * normalising_scale(height, width, positions.device).view(shape) - 1.0
    size = torch.tensor([width, height], dtype=torch.float32, device=positions.device).view(shape)
    return (2.0 * positions + 1.0) / size - 1.0


def from_normalised(normalised: torch.Tensor, height: int, width: int, align_corners: bool) -> torch.Tensor:
    """(2, ...) normalised coordinates of an H x W image, x first, back to pixel positions
    (the inverse of `to_normalised`)."""
    shape = (2,) + (1,) * (normalised.dim() - 1)
    if align_corners:
        span = torch.tensor([max(width - 1, 1), max(height - 1, 1)], dtype=torch.float32, device=normalised.device)
        return (normalised + 1.0) * span.view(shape) / 2.0
    size = torch.tensor([width, height], dtype=torch.float32, device=normalised.device).view(shape)
    return (normalised + 1.0) * size / 2.0 - 0.5


def normalised_grid(height: int, width: int, device: torch.device | str | None = None) -> torch.Tensor:
    """(2, H, W) float32, x first: the pixel centres of an H x W grid in align_corners=False
    normalised coordinates, -1 + 1/n .. 1 - 1/n (the dense matchers' working grids)."""
    ys = torch.linspace(-1 + 1 / height, 1 - 1 / height, height, device=device)
    xs = torch.linspace(-1 + 1 / width, 1 - 1 / width, width, device=device)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack((grid_x, grid_y))


def sample(field: torch.Tensor, positions: torch.Tensor, padding: str = "zeros") -> torch.Tensor:
    """`field` sampled bilinearly at pixel positions.

    Convention:
        - field: (C, H, W), pixel centres at integers
        - positions: (2, N) points or (2, H', W') a grid; float, pixels, x first, in the
          field's coordinates
        - padding: 'zeros' (zero outside the image) or 'border' (the edge value repeated)
    Returns (C, N) or (C, H', W') float32.
    """
    height, width = field.shape[-2:]
    grid = to_normalised(positions.to(field.device, torch.float32), height, width, align_corners=True).movedim(0, -1)
    grid = grid.reshape(1, 1, -1, 2) if positions.dim() == 2 else grid[None]
    sampled = F.grid_sample(field[None].float(), grid, mode="bilinear", padding_mode=padding, align_corners=True)
    return sampled[0, :, 0] if positions.dim() == 2 else sampled[0]
