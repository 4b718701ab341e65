"""Network pieces RoMa and DKM share, the same modules with the same numerics in both
(their checkpoints name the tensors of these blocks alike)."""
from __future__ import annotations

import torch
from torch import nn


def cosine_kernel(x: torch.Tensor, y: torch.Tensor, temperature: float, eps: float = 1e-6) -> torch.Tensor:
    """The GP matchers' kernel exp((cos(x_n, y_m) - 1) / temperature): x (B, N, D), y (B or 1,
    M, D) -> (B, N, M); 1 for parallel features."""
    cos = x @ y.transpose(1, 2) / (x.norm(dim=-1)[..., None] * y.norm(dim=-1)[:, None] + eps)
    return ((cos - 1.0) / temperature).exp()


def depthwise_block(in_dim: int, out_dim: int, kernel_size: int) -> nn.Sequential:
    """The refiners' block: depthwise k x k conv, BatchNorm, ReLU, pointwise 1 x 1 conv
    (indices 0..3 as in both checkpoints); (B, in_dim, h, w) -> (B, out_dim, h, w)."""
    return nn.Sequential(
        nn.Conv2d(in_dim, out_dim, kernel_size, padding=kernel_size // 2, groups=in_dim),
        nn.BatchNorm2d(out_dim),
        nn.ReLU(inplace=True),
        nn.Conv2d(out_dim, out_dim, 1),
    )
