"""DKMv3 (outdoor): the dense matcher as a plain module with the checkpoint's layout.

Pipeline (Edstedt et al., "DKM: Dense Kernelized Feature Matching", CVPR 2023): a ResNet-50
pyramid of both images; GP global matching + DFN decoding at strides 32 and 16; ConvRefiners at
strides 16, 8, 4, 2, 1. Optionally a second, refinement-only pass at a higher resolution
(strides 8..1), started from the first pass's upsampled warp, as DKM's `upsample_preds`.
Warps are normalised target coordinates, x first, pixel centres at -1 + 1/n .. 1 - 1/n.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .dfn import DFN
from ...coordinates import normalised_grid
from .gp import GP
from .refiner import ConvRefiner
from .resnet import Encoder

Pyramid = dict[int, torch.Tensor]

COARSE_SCALES = (32, 16, 8, 4, 2, 1)
REFINE_SCALES = (8, 4, 2, 1)


def _resize(x: torch.Tensor, size: torch.Size | tuple[int, int]) -> torch.Tensor:
    return F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=False)


class Decoder(nn.Module):
    """GPs, DFN and refiners; module names as under `decoder.` in DKMv3_outdoor.pth."""

    def __init__(self) -> None:
        super().__init__()
        self.embedding_decoder = DFN()
        self.gps = nn.ModuleDict({"32": GP(), "16": GP()})
        self.proj = nn.ModuleDict({"16": nn.Conv2d(1024, 512, 1, 1), "32": nn.Conv2d(2048, 512, 1, 1)})
        self.conv_refiner = nn.ModuleDict(
            {
                "16": ConvRefiner(2 * 512 + 128 + 15**2, 2 * 512 + 128 + 15**2, 128, corr_radius=7),
                "8": ConvRefiner(2 * 512 + 64 + 7**2, 2 * 512 + 64 + 7**2, 64, corr_radius=3),
                "4": ConvRefiner(2 * 256 + 32 + 5**2, 2 * 256 + 32 + 5**2, 32, corr_radius=2),
                "2": ConvRefiner(2 * 64 + 16, 128 + 16, 16),
                "1": ConvRefiner(2 * 3 + 6, 24, 6),
            }
        )

    def forward(
        self, f_a: Pyramid, f_b: Pyramid, warp: torch.Tensor | None = None, certainty: torch.Tensor | None = None
    ) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
        """Warp A -> B at every visited stride; warps and certainties stay float32 under autocast
        (half precision would quantise the warp to a fraction of a pixel).

        f_a: A's pyramid, batch B; f_b: B's pyramid, batch B or 1 (one target shared by all of A's
        batch). Without `warp`, the full coarse pass (strides 32..1). With `warp` (B, 2, h, w)
        normalised and `certainty` (B, 1, h, w) logits from a previous pass, the refinement pass
        (strides 8..1) at this pyramid's resolution. Returns {stride: (warp (B, 2, h_s, w_s),
        certainty logit (B, 1, h_s, w_s))}.
        """
        sizes = {s: f.shape[-2:] for s, f in f_a.items()}
        batch = f_a[1].shape[0]
        h, w = sizes[1]
        step = torch.tensor([4.0 * w, 4.0 * h], device=f_a[1].device).view(1, 2, 1, 1)
        if warp is None:
            scales = COARSE_SCALES
            warp = normalised_grid(*sizes[32], device=f_a[1].device)[None].expand(batch, -1, -1, -1)
            context = torch.zeros(batch, self.embedding_decoder.internal_dim, *sizes[32], device=f_a[1].device)
        else:
            scales = REFINE_SCALES
            warp, certainty = _resize(warp, sizes[8]), _resize(certainty, sizes[8])
        out = {}
        for s in scales:
            key = str(s)
            fa, fb = f_a[s], f_b[s]
            if key in self.gps:
                context = _resize(context, sizes[s])
                embedding = self.gps[key](fa, fb)
                warp, certainty, context = self.embedding_decoder(embedding, fa, context, key)
                warp, certainty = warp.float(), certainty.float()
            if key in self.conv_refiner:
                delta_certainty, displacement = self.conv_refiner[key](fa, fb.expand(batch, -1, -1, -1), warp)
                warp = warp + s * displacement.float() / step
                certainty = certainty + delta_certainty.float()
            out[s] = (warp, certainty)
            if s != 1:
                warp, certainty = _resize(warp, sizes[s // 2]), _resize(certainty, sizes[s // 2])
        return out


class DKMv3(nn.Module):
    """The matcher; `state_dict()` has exactly the tensors of DKMv3_outdoor.pth."""

    def __init__(self) -> None:
        super().__init__()
        self.encoder = Encoder()
        self.decoder = Decoder()

    def encode(self, image: torch.Tensor, max_stride: int = 32) -> Pyramid:
        """image (B, 3, H, W) ImageNet-normalised -> {stride: features}, strides 16 and 32
        already projected to 512 channels. A frame's pyramid can be reused in every pair."""
        feats = self.encoder(image, max_stride)
        for key, proj in self.decoder.proj.items():
            if int(key) in feats:
                feats[int(key)] = proj(feats[int(key)])
        return feats

    def match_pyramids(
        self, f_a: Pyramid, f_b: Pyramid, f_a_fine: Pyramid | None = None, f_b_fine: Pyramid | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Dense warp A -> B as DKM's `match(..., batched=True)` with symmetric=False.

        f_a, f_b: pyramids from `encode` (f_b batch B or 1). f_a_fine, f_b_fine: optional pyramids
        (max_stride 8) at the upsample resolution for the refinement pass.
        Returns warp (B, H, W, 4) = (x_A, y_A, x_B, y_B) normalised, at the finest resolution
        used, and certainty (B, H, W) in [0, 1]; 0 where the warp left the image.
        """
        coarse = self.decoder(f_a, f_b)
        fine = f_a_fine is not None
        size = (f_a_fine if fine else f_a)[1].shape[-2:]
        # DKM's certainty correction: where the stride-16 estimate was unsure (negative logit)
        # the final logit is raised by half of its magnitude
        low = _resize(coarse[16][1], size)
        low = 0.5 * low * (low < 0)
        warp, certainty = coarse[1]
        if fine:
            warp, certainty = self.decoder(f_a_fine, f_b_fine, warp, certainty)[1]
        certainty = torch.sigmoid(certainty - low)
        outside = (warp.abs() > 1).any(dim=1, keepdim=True)
        certainty = certainty.masked_fill(outside, 0.0)
        warp = warp.clamp(-1, 1)
        grid = normalised_grid(*size, device=warp.device)[None].expand(warp.shape[0], -1, -1, -1)
        full = torch.cat((grid, warp), dim=1).permute(0, 2, 3, 1)
        return full, certainty[:, 0]

    def match(
        self, a: torch.Tensor, b: torch.Tensor, a_fine: torch.Tensor | None = None, b_fine: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Images (B, 3, h, w) ImageNet-normalised (optionally also at the upsample resolution)
        -> (warp (B, H, W, 4), certainty (B, H, W)) as `match_pyramids`."""
        fine = a_fine is not None
        return self.match_pyramids(
            self.encode(a), self.encode(b),
            self.encode(a_fine, 8) if fine else None, self.encode(b_fine, 8) if fine else None,
        )
