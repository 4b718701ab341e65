"""DKM's global matcher: Gaussian-process regression of target coordinates from coarse features."""
from __future__ import annotations

import math

import torch
from torch import nn

from ...coordinates import normalised_grid
from ..dense_matching.blocks import cosine_kernel


class GP(nn.Module):
    """Posterior mean of an embedding of B's coordinates, queried at A's features.

    The prior over B is a Fourier embedding of its pixel grid, cos(8 pi * conv1x1(xy));
    the kernel is the cosine kernel with temperature `temperature`, observation noise
    `noise` on the diagonal. forward(f_a (B, C, h_a, w_a), f_b (B or 1, C, h_b, w_b)) ->
    (B, dim, h_a, w_a); a single f_b is shared by all of A's batch and solved for once.
    Solved in float32 whatever the autocast dtype: the Gram matrix is only well conditioned
    thanks to the noise term.
    """

    def __init__(self, dim: int = 256, temperature: float = 0.2, noise: float = 0.1) -> None:
        super().__init__()
        self.pos_conv = nn.Conv2d(2, dim, 1, 1)
        self.temperature = temperature
        self.noise = noise

    def forward(self, f_a: torch.Tensor, f_b: torch.Tensor) -> torch.Tensor:
        b, _, h_a, w_a = f_a.shape
        b_b, _, h_b, w_b = f_b.shape
        with torch.autocast(device_type=f_a.device.type, enabled=False):
            grid = normalised_grid(h_b, w_b, f_b.device)[None].expand(b_b, 2, h_b, w_b)
            prior = torch.cos(8 * math.pi * self.pos_conv(grid)).flatten(2).transpose(1, 2)
            x = f_a.float().flatten(2).transpose(1, 2)
            y = f_b.float().flatten(2).transpose(1, 2)
            k_yy = cosine_kernel(y, y, self.temperature)
            k_xy = cosine_kernel(x, y.expand(b, -1, -1), self.temperature)
            k_yy = k_yy + self.noise * torch.eye(h_b * w_b, device=y.device)
            weights = torch.linalg.solve(k_yy, prior)
            mean = k_xy @ weights
        return mean.transpose(1, 2).reshape(b, -1, h_a, w_a)
