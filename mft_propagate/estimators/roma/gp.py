"""RoMa's Gaussian-process coarse matcher: B's position embedding regressed onto A's features.

With a cosine kernel K(a, b) = exp((cos(a, b) - 1) / T) between coarse features, the posterior
mean at every A token is K_AB (K_BB + s I)^-1 f_B, where f_B is a Fourier embedding of B's
normalised coordinates. The solve depends on B alone, so it is split off (`prepare`) and
reused for every source matched against the same target.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from ...coordinates import normalised_grid
from ..dense_matching.blocks import cosine_kernel


@dataclass
class GPTarget:
    """A target's side of the regression.

    tokens: (b, M, D) float32 features of B; weights: (b, M, E) = (K_BB + s I)^-1 f_B, where
    b is 1 (one target shared by every source) or the number of sources.
    """

    tokens: torch.Tensor
    weights: torch.Tensor


class GaussianProcess(nn.Module):
    """Coarse features (B, D, h, w) of A and B -> embedded B coordinates (B, E, h_A, w_A)."""

    def __init__(self, dim: int = 512, temperature: float = 0.2, noise: float = 0.1) -> None:
        super().__init__()
        self.pos_conv = nn.Conv2d(2, dim, kernel_size=1)
        self.temperature = temperature
        self.noise = noise

    def prepare(self, y: torch.Tensor) -> GPTarget:
        """y: (b, D, h, w) features of the target(s). Solved in float32 whatever the autocast."""
        _, _, h, w = y.shape
        with torch.autocast(device_type=y.device.type, enabled=False):
            coords = normalised_grid(h, w, y.device)[None]
            embedding = torch.cos(8 * math.pi * self.pos_conv(coords)).flatten(2).transpose(1, 2)
            tokens = y.float().flatten(2).transpose(1, 2)
            k_yy = cosine_kernel(tokens, tokens, self.temperature)
            k_yy = k_yy + self.noise * torch.eye(h * w, device=y.device)[None]
            factor = torch.linalg.cholesky(k_yy)
            return GPTarget(tokens, torch.cholesky_solve(embedding, factor, upper=False))

    def forward(self, x: torch.Tensor, target: GPTarget) -> torch.Tensor:
        """x: (n, D, h, w) source features -> (n, E, h, w) posterior mean, float32."""
        b, _, h, w = x.shape
        with torch.autocast(device_type=x.device.type, enabled=False):
            tokens = x.float().flatten(2).transpose(1, 2)
            mean = cosine_kernel(tokens, target.tokens, self.temperature) @ target.weights
        return mean.transpose(1, 2).reshape(b, -1, h, w)
