"""DKM's ConvRefiner: per-scale residual correction of the warp and of the certainty logit."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ...coordinates import normalised_grid
from ..dense_matching.blocks import depthwise_block

# Bytes a local-correlation step may gather at once; offsets are processed in chunks below it
# so that the 15 x 15 window at stride 16 does not materialise (B, C, h, w, 225) in one piece.
CORRELATION_CHUNK_BYTES = 256 * 2**20


def local_correlation(f_a: torch.Tensor, f_b: torch.Tensor, coords: torch.Tensor, radius: int) -> torch.Tensor:
    """Correlation of A's features with B's around where the warp points.

    f_a, f_b: (B, C, h, w). coords: (B, 2, h, w) normalised target xy. The window holds
    (2r + 1)**2 offsets spaced 2 / h in y and 2 / w in x (one pixel of the grid), row-major with y
    outer. B is sampled bilinearly, zero outside. Returns (B, (2r + 1)**2, h, w), each value the
    dot product over C divided by sqrt(C).
    """
    b, c, h, w = f_a.shape
    side = 2 * radius + 1
    dy = torch.linspace(-2 * radius / h, 2 * radius / h, side, device=f_a.device)
    dx = torch.linspace(-2 * radius / w, 2 * radius / w, side, device=f_a.device)
    offset_y, offset_x = torch.meshgrid(dy, dx, indexing="ij")
    offsets = torch.stack((offset_x, offset_y), dim=-1).reshape(-1, 2)
    centre = coords.permute(0, 2, 3, 1)
    per_offset = b * c * h * w * 4  # grid_sample runs in float32, under autocast too
    chunk = max(1, CORRELATION_CHUNK_BYTES // per_offset)
    out = []
    for start in range(0, side * side, chunk):
        window = offsets[start:start + chunk]
        grid = (centre[:, :, :, None] + window).reshape(b, h, w * len(window), 2)
        sampled = F.grid_sample(f_b, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        sampled = sampled.reshape(b, c, h, w, len(window))
        out.append(torch.einsum("bchw,bchwk->bkhw", f_a, sampled))
    return torch.cat(out, dim=1) / c**0.5


class ConvRefiner(nn.Module):
    """One scale's refiner of DKMv3.

    Input channels: A's features, B's features sampled at the warp, an embedding of the warp's
    displacement (normalised units), and, when `corr_radius` is set, the local correlation
    around the warp's target. forward(f_a (B, C, h, w), f_b (B, C, h, w), warp (B, 2, h, w)
    normalised target xy) -> (certainty logit delta (B, 1, h, w), displacement (B, 2, h, w) in
    the network's units: the decoder scales it by stride / (4 * W) to normalised coordinates).
    """

    def __init__(self, in_dim: int, hidden_dim: int, emb_dim: int, corr_radius: int | None = None,
                 kernel_size: int = 5, hidden_blocks: int = 8) -> None:
        super().__init__()
        self.block1 = depthwise_block(in_dim, hidden_dim, kernel_size)
        self.hidden_blocks = nn.Sequential(*(depthwise_block(hidden_dim, hidden_dim, kernel_size) for _ in range(hidden_blocks)))
        self.out_conv = nn.Conv2d(hidden_dim, 3, 1, 1, 0)
        self.disp_emb = nn.Conv2d(2, emb_dim, 1, 1, 0)
        self.corr_radius = corr_radius

    def forward(self, f_a: torch.Tensor, f_b: torch.Tensor, warp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, _, h, w = f_a.shape
        f_b_warped = F.grid_sample(f_b, warp.permute(0, 2, 3, 1), mode="bilinear", padding_mode="zeros", align_corners=False)
        displacement = warp - normalised_grid(h, w, warp.device)[None]
        inputs = [f_a, f_b_warped, self.disp_emb(displacement)]
        if self.corr_radius:
            inputs.append(local_correlation(f_a, f_b, warp, self.corr_radius))
        x = self.out_conv(self.hidden_blocks(self.block1(torch.cat(inputs, dim=1))))
        return x[:, :1], x[:, 1:]
