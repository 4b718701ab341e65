"""The MFT authors' RAFT: optical flow with occlusion and uncertainty heads
(`occlusion_module='separate_with_uncertainty'`, the large model).

The network only computes; reading checkpoints is `checkpoint.py`'s job.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .correlation import CorrelationPyramid
from .encoder import Encoder
from .settings import ITERATIONS
from .update import CONTEXT, HIDDEN, OcclusionUncertaintyBlock, UpdateBlock


@dataclass
class Context:
    """A source frame's context encoding on the 1/8 grid: hidden (N, 128, h, w), the GRU's
    initial state after tanh; features (N, 128, h, w), after ReLU."""

    hidden: torch.Tensor
    features: torch.Tensor


@dataclass
class RaftOutput:
    """Full (padded) resolution outputs, H = 8h, W = 8w.

    flow (K, 2, H, W) pixels, x first; occlusion_logits (K, 2, H, W), softmax channel 1 is the
    occlusion probability; log_variance (K, 1, H, W), log of the flow's error variance, px**2.
    """

    flow: torch.Tensor
    occlusion_logits: torch.Tensor
    log_variance: torch.Tensor


def convex_upsample(x: torch.Tensor, weights: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """(K, C, h, w) -> (K, C, 8h, 8w): each output pixel a convex combination of the 3x3
    coarse neighbourhood (zero-padded) of its coarse pixel, multiplied by `scale`.

    weights: (K, 576, h, w) logits, laid out as (9 neighbours, 8 sub-rows, 8 sub-columns).
    """
    k, c, h, w = x.shape
    weights = torch.softmax(weights.reshape(k, 1, 9, 8, 8, h, w), dim=2)
    neighbours = F.unfold(scale * x, (3, 3), padding=1).reshape(k, c, 9, 1, 1, h, w)
    up = torch.sum(weights * neighbours, dim=2)  # (k, c, 8, 8, h, w)
    return up.permute(0, 1, 4, 2, 5, 3).reshape(k, c, 8 * h, 8 * w)


def pixel_grid(k: int, h: int, w: int, device: torch.device) -> torch.Tensor:
    """(k, 2, h, w) float32 pixel coordinates, x first."""
    ys, xs = torch.meshgrid(
        torch.arange(h, dtype=torch.float32, device=device), torch.arange(w, dtype=torch.float32, device=device), indexing="ij"
    )
    return torch.stack([xs, ys]).expand(k, 2, h, w)


class RAFT(nn.Module):
    """RAFT-large with MFT's occlusion and uncertainty heads.

    Images: (N, 3, H, W) float RGB in 0..255, H and W multiples of 8. The pieces are public so
    that a caller can encode each frame once and pair the encodings freely:
    `features` (both frames), `context` (source frame only), then `refine`.
    """

    def __init__(self):
        super().__init__()
        self.fnet = Encoder(256, "instance")
        self.cnet = Encoder(HIDDEN + CONTEXT, "batch")
        self.update_block = UpdateBlock()
        self.occlusion_block = OcclusionUncertaintyBlock()

    @staticmethod
    def _normalise(images: torch.Tensor) -> torch.Tensor:
        return 2 * (images / 255.0) - 1.0

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) 0..255 -> (N, 256, H/8, W/8) float32 matching features."""
        return self.fnet(self._normalise(images)).float()

    def context(self, images: torch.Tensor) -> Context:
        """(N, 3, H, W) 0..255 -> the source frames' context encodings."""
        hidden, features = torch.split(self.cnet(self._normalise(images)), [HIDDEN, CONTEXT], dim=1)
        return Context(torch.tanh(hidden), torch.relu(features))

    def refine(self, left: torch.Tensor, right: torch.Tensor, context: Context, iterations: int = ITERATIONS) -> RaftOutput:
        """Flow from K sources to one target (or K targets), refined `iterations` times.

        left: (K, 256, h, w) source features; right: (1 or K, 256, h, w) target features;
        context: the K sources' context encodings. Occlusion and uncertainty come from the
        last iteration, as in test mode of the original.
        """
        if iterations < 1:
            raise ValueError(f"RAFT needs at least one iteration, got {iterations}")
        k, _, h, w = left.shape
        correlation_of = CorrelationPyramid(left, right)
        start = pixel_grid(k, h, w, left.device)
        coords = start.clone()
        hidden = context.hidden
        context_terms = self.update_block.gru.project_context(context.features)
        for _ in range(iterations):
            correlation = correlation_of(coords)
            flow = coords - start
            hidden, delta, motion = self.update_block(hidden, context_terms, correlation, flow)
            coords = coords + delta.float()
        flow = coords - start
        occlusion, log_variance = self.occlusion_block(hidden, context.features, correlation, flow, delta, motion)
        weights = self.update_block.upsample_weights(hidden)
        return RaftOutput(
            flow=convex_upsample(flow, weights, 8.0).float(),
            occlusion_logits=convex_upsample(occlusion, weights).float(),
            log_variance=convex_upsample(log_variance, weights).float(),
        )

    def forward(self, image1: torch.Tensor, image2: torch.Tensor, iterations: int = ITERATIONS) -> RaftOutput:
        """(N, 3, H, W) 0..255 source and target images -> their full-resolution outputs."""
        return self.refine(self.features(image1), self.features(image2), self.context(image1), iterations)
