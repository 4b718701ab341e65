"""RoMa's ConvRefiner: one coarse-to-fine step that predicts a warp update and a certainty update.

Input per pixel of A: A's features, B's features sampled at the current warp, an embedding of
the current displacement and (at the coarser scales) the correlation of A's feature with B's
features in a (2r+1)^2 window around the warp.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ...coordinates import normalised_grid
from ..dense_matching.blocks import depthwise_block


def local_correlation(x: torch.Tensor, y: torch.Tensor, warp: torch.Tensor, radius: int) -> torch.Tensor:
    """Correlation of A's features with B's around the warp.

    x, y: (B, C, h, w) features of A and B (same size); warp: (B, 2, h, w), x first, normalised
    coordinates in B. Returns (B, (2r+1)^2, h, w): <x, y(warp + offset)> / sqrt(C) for offsets of
    -r..r pixels of the h x w grid, y offset major, x offset minor; B is sampled bilinearly with
    zeros outside. One window row is sampled at a time to bound memory by C * h * w * (2r+1).
    """
    b, c, h, w = x.shape
    size = 2 * radius + 1
    offsets_x = torch.linspace(-2 * radius / w, 2 * radius / w, size, device=x.device)
    offsets_y = torch.linspace(-2 * radius / h, 2 * radius / h, size, device=x.device)
    points = warp.permute(0, 2, 3, 1)[:, :, :, None]  # (B, h, w, 1, 2)
    scaled = x[..., None] / c**0.5
    rows = []
    for dy in offsets_y:
        window = torch.stack((offsets_x, dy.expand(size)), dim=-1)  # (size, 2)
        grid = (points + window).reshape(b, h, w * size, 2)
        sampled = F.grid_sample(y, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        rows.append((scaled * sampled.reshape(b, c, h, w, size)).sum(dim=1))
    return torch.cat(rows, dim=-1).permute(0, 3, 1, 2)


class ConvRefiner(nn.Module):
    """(x, y (B, C, h, w), warp (B, 2, h, w) normalised, x first) -> (delta (B, 2, h, w), certainty delta (B, 1, h, w)).

    delta is in units where the decoder scales it by scale / (4 * full-resolution size).
    """

    def __init__(
        self,
        in_dim: int,
        hidden_dim: int,
        displacement_dim: int,
        corr_radius: int | None = None,
        hidden_blocks: int = 8,
        kernel_size: int = 5,
    ) -> None:
        super().__init__()
        self.block1 = depthwise_block(in_dim, hidden_dim, kernel_size)
        self.hidden_blocks = nn.Sequential(*(depthwise_block(hidden_dim, hidden_dim, kernel_size) for _ in range(hidden_blocks)))
        self.out_conv = nn.Conv2d(hidden_dim, 3, 1)
        self.disp_emb = nn.Conv2d(2, displacement_dim, 1)
        self.corr_radius = corr_radius

    def forward(
        self, x: torch.Tensor, y: torch.Tensor, warp: torch.Tensor, scale_factor: float
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """scale_factor: sqrt(h_in * w_in) / 560, the input size relative to the training size."""
        b, _, h, w = x.shape
        sampled = F.grid_sample(y, warp.permute(0, 2, 3, 1), mode="bilinear", align_corners=False)
        displacement = warp - normalised_grid(h, w, x.device)[None]
        # 40 / 32: the published model's displacement scaling, trained at 560 x 560.
        parts = [x, sampled, self.disp_emb(40 / 32 * scale_factor * displacement)]
        if self.corr_radius:
            parts.append(local_correlation(x, y, warp, self.corr_radius))
        d = self.hidden_blocks(self.block1(torch.cat(parts, dim=1)))
        with torch.autocast(device_type=x.device.type, enabled=False):
            d = self.out_conv(d.float())
        return d[:, :-1], d[:, -1:]
