"""RoMa's transformer match decoder: regression by classification over a 64 x 64 grid of B.

Each coarse A token (GP posterior concatenated with A's own features) is classified into one
of 64 * 64 anchor cells of B, plus one certainty logit. The warp is the probability-weighted
mean of the most likely anchor and its four neighbours.
"""
from __future__ import annotations

import torch
from torch import nn

from ...coordinates import normalised_grid
from .transformer import Block

ANCHORS = 64


class MatchDecoder(nn.Module):
    """(gp_posterior (B, E, h, w), features (B, D, h, w)) -> (logits (B, 64*64, h, w), certainty (B, 1, h, w))."""

    def __init__(self, dim: int = 1024, depth: int = 5, heads: int = 8) -> None:
        super().__init__()
        self.blocks = nn.Sequential(
            *(Block(dim, heads, qkv_bias=False, layer_scale=False, norm_eps=1e-5) for _ in range(depth))
        )
        self.to_out = nn.Linear(dim, ANCHORS**2 + 1)

    def forward(self, gp_posterior: torch.Tensor, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat((gp_posterior, features), dim=1)
        b, c, h, w = x.shape
        out = self.to_out(self.blocks(x.flatten(2).transpose(1, 2)))
        out = out.transpose(1, 2).reshape(b, -1, h, w)
        return out[:, :-1], out[:, -1:]


def anchors_to_warp(logits: torch.Tensor) -> torch.Tensor:
    """logits (B, n*n, h, w) over n x n anchors (row-major, y then x) -> warp (B, 2, h, w),
    x first, normalised [-1, 1] coordinates of B.

    Softmax, then the mean of the anchor positions at the arg-max and its left, right, upper
    and lower neighbours, weighted by their probabilities. Neighbour indices are clamped to
    the valid range (so the first / last anchor can count twice) and the left / right
    neighbours are taken in the flattened order, wrapping across rows, as the published model
    was trained with.
    """
    b, c, h, w = logits.shape
    n = round(c**0.5)
    anchors = normalised_grid(n, n, logits.device).reshape(2, c)
    prob = logits.softmax(dim=1)
    mode = prob.argmax(dim=1)
    index = torch.stack((mode - 1, mode, mode + 1, mode - n, mode + n), dim=1).clamp(0, c - 1)
    weight = prob.gather(1, index)
    position = anchors[:, index]  # (2, B, 5, h, w)
    warp = (weight[None] * position).sum(dim=2) / weight.sum(dim=1)[None]
    return warp.permute(1, 0, 2, 3)
