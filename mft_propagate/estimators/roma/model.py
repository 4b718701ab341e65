"""RoMa (outdoor): DINOv2 + VGG19-BN features, GP + transformer match decoder, ConvRefiners 16..1.

Two modules with two checkpoints: `RoMaMatcher` is the matcher's own state dict
(`roma_outdoor.pth`: `encoder.cnn.*` = VGG19-BN, `decoder.*`), and `DinoV2ViTL14` is
`dinov2_vitl14_pretrain.pth`. `RoMa` holds both and runs them.

Coordinates: warps are (B, 2, h, w) or (B, h, w, 2), x first, normalised to [-1, 1] with pixel
centres at -1 + 1/n .. 1 - 1/n (align_corners=False). Certainties are logits inside the
decoder and probabilities (after the sigmoid) out of `RoMa.match`.

"Scale 16" is the DINOv2 patch grid (H / 14); scales 8, 4, 2, 1 are VGG's (H / s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .decoder import MatchDecoder, anchors_to_warp
from .dinov2 import DinoV2ViTL14
from ...coordinates import normalised_grid
from .gp import GaussianProcess, GPTarget
from .refiner import ConvRefiner
from .vgg import VGG19BN

TRAINING_SIZE = 560
# The published ConvRefiners correct the warp by scale * delta / (4 * size) per scale.
REFINE_INIT = 4

Pyramid = dict[int, torch.Tensor]


def _projection(in_dim: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_dim, out_dim, 1), nn.BatchNorm2d(out_dim))


class RoMaDecoder(nn.Module):
    """The coarse-to-fine decoder; state dict prefix `decoder.` of roma_outdoor.pth."""

    def __init__(self) -> None:
        super().__init__()
        self.embedding_decoder = MatchDecoder()
        self.gps = nn.ModuleDict({"16": GaussianProcess(dim=512)})
        self.proj = nn.ModuleDict(
            {
                "16": _projection(1024, 512),
                "8": _projection(512, 512),
                "4": _projection(256, 256),
                "2": _projection(128, 64),
                "1": _projection(64, 9),
            }
        )
        # in_dim = 2 * features + displacement embedding + (2r + 1)^2 correlations
        self.conv_refiner = nn.ModuleDict(
            {
                "16": ConvRefiner(2 * 512 + 128 + 15**2, 2 * 512 + 128 + 15**2, 128, corr_radius=7),
                "8": ConvRefiner(2 * 512 + 64 + 7**2, 2 * 512 + 64 + 7**2, 64, corr_radius=3),
                "4": ConvRefiner(2 * 256 + 32 + 5**2, 2 * 256 + 32 + 5**2, 32, corr_radius=2),
                "2": ConvRefiner(2 * 64 + 16, 144, 16),
                "1": ConvRefiner(2 * 9 + 6, 24, 6),
            }
        )

    def project(self, pyramid: Pyramid) -> Pyramid:
        """Raw backbone features -> the per-scale projections every later step uses.

        Per image and independent of the other image, so a frame's projected pyramid can be
        cached and reused across pairs. Computed in float32, as the published decoder does.
        """
        with torch.autocast(device_type=next(iter(pyramid.values())).device.type, enabled=False):
            return {scale: self.proj[str(scale)](f.float()) for scale, f in pyramid.items()}

    def forward(
        self,
        a: Pyramid,
        b: Pyramid,
        scale_factor: float,
        gp_target: GPTarget | None = None,
        init: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
        """Projected pyramids of A (n images) and B (n, or 1 shared by all) -> per scale (warp, certainty logit).

        Without `init`: the full pass from the GP at scale 16 (gp_target: B's prepared GP,
        computed here when None). With init = (warp, certainty) of a coarser pass: only the
        refiners 8..1 on these (finer) pyramids, starting from init resized to scale 8.
        """
        scales = [8, 4, 2, 1] if init is not None else [16, 8, 4, 2, 1]
        h, w = a[1].shape[-2:]
        n = a[1].shape[0]
        expand = {s: f.expand(n, -1, -1, -1) for s, f in b.items()}
        out: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        if init is not None:
            warp = F.interpolate(init[0], size=a[8].shape[-2:], mode="bilinear", align_corners=False)
            certainty = F.interpolate(init[1], size=a[8].shape[-2:], mode="bilinear", align_corners=False)
        for i, scale in enumerate(scales):
            fa, fb = a[scale], expand[scale]
            if scale == 16:
                target = gp_target if gp_target is not None else self.gps["16"].prepare(b[16])
                posterior = self.gps["16"](fa, target)
                logits, certainty = self.embedding_decoder(posterior, fa)
                warp = anchors_to_warp(logits)
            delta, delta_certainty = self.conv_refiner[str(scale)](fa, fb, warp, scale_factor)
            step = torch.stack((delta[:, 0].float() / (REFINE_INIT * w), delta[:, 1].float() / (REFINE_INIT * h)), dim=1)
            warp = warp + scale * step
            certainty = certainty + delta_certainty
            out[scale] = (warp, certainty)
            if i + 1 < len(scales):
                size = a[scales[i + 1]].shape[-2:]
                warp = F.interpolate(warp, size=size, mode="bilinear", align_corners=False)
                certainty = F.interpolate(certainty, size=size, mode="bilinear", align_corners=False)
        return out


class RoMaMatcher(nn.Module):
    """The matcher without DINOv2: exactly the tensors of roma_outdoor.pth."""

    def __init__(self) -> None:
        super().__init__()
        # The checkpoint nests VGG under `encoder.cnn`.
        self.encoder = nn.ModuleDict({"cnn": VGG19BN()})
        self.decoder = RoMaDecoder()


@dataclass
class MatchResult:
    """warp: (B, H, W, 4) = (x_A, y_A, x_B, y_B) normalised; certainty: (B, H, W) in [0, 1]."""

    warp: torch.Tensor
    certainty: torch.Tensor


def scale_factor(size: tuple[int, int]) -> float:
    """sqrt(h * w) / 560: a working resolution relative to the training resolution."""
    return math.sqrt(size[0] * size[1]) / TRAINING_SIZE


class RoMa(nn.Module):
    """RoMa outdoor, asymmetric (A -> B only), with certainty attenuation by the coarse pass."""

    def __init__(self) -> None:
        super().__init__()
        self.matcher = RoMaMatcher()
        self.dinov2 = DinoV2ViTL14()

    def encode(self, images: torch.Tensor, coarse: bool) -> Pyramid:
        """images (B, 3, H, W) ImageNet-normalised -> projected pyramid {1, 2, 4, 8 (, 16 if coarse)}.

        coarse: the first pass at the coarse resolution (H, W multiples of 14) also needs the
        DINOv2 features; the upsampled pass uses VGG alone.
        """
        pyramid = self.matcher.encoder["cnn"](images)
        if coarse:
            pyramid[16] = self.dinov2(images)
        return self.matcher.decoder.project(pyramid)

    def prepare_target(self, b: Pyramid) -> GPTarget:
        """The GP solve of a coarse target pyramid (1 image, shared by all its sources, or one per source)."""
        return self.matcher.decoder.gps["16"].prepare(b[16])

    def match_pyramids(
        self,
        coarse_a: Pyramid,
        coarse_b: Pyramid,
        fine_a: Pyramid | None = None,
        fine_b: Pyramid | None = None,
        gp_target: GPTarget | None = None,
    ) -> MatchResult:
        """Projected pyramids (A: n images, B: 1 or n) -> the match at the fine resolution
        (the coarse one without fine pyramids)."""
        decoder = self.matcher.decoder
        coarse_size = tuple(coarse_a[1].shape[-2:])
        passes = decoder(coarse_a, coarse_b, scale_factor(coarse_size), gp_target=gp_target)
        warp, logit = passes[1]
        size = coarse_size
        if fine_a is not None and fine_b is not None:
            size = tuple(fine_a[1].shape[-2:])
            warp, logit = decoder(fine_a, fine_b, scale_factor(size), init=(warp, logit))[1]
        # Certainty attenuation as published: where the coarse pass's scale-16 logit is
        # negative, half of it is subtracted from the final logit.
        low = F.interpolate(passes[16][1], size=size, mode="bilinear", align_corners=False)
        logit = logit - 0.5 * low * (low < 0)
        return _finish(warp, logit)

    def match(
        self,
        coarse_a: torch.Tensor,
        coarse_b: torch.Tensor,
        fine_a: torch.Tensor | None = None,
        fine_b: torch.Tensor | None = None,
    ) -> MatchResult:
        """Normalised images (B, 3, h, w) at the coarse resolution (multiples of 14) and
        optionally (B, 3, H, W) at the upsampled one -> MatchResult at (H, W) (or (h, w))."""
        fine = (self.encode(fine_a, coarse=False), self.encode(fine_b, coarse=False)) if fine_a is not None else (None, None)
        return self.match_pyramids(self.encode(coarse_a, coarse=True), self.encode(coarse_b, coarse=True), *fine)


def load_roma(matcher_state: dict[str, torch.Tensor], dinov2_state: dict[str, torch.Tensor]) -> RoMa:
    """RoMa in eval mode from the two published state dicts, loaded unchanged with strict=True.

    Built on the meta device and given the loaded tensors themselves (assign=True): no random
    initialisation of 400M parameters and no second copy of them in memory. Raises
    RuntimeError (from load_state_dict) when a layout does not match.
    """
    with torch.device("meta"):
        model = RoMa()
    model.matcher.load_state_dict(matcher_state, strict=True, assign=True)
    model.dinov2.load_state_dict(dinov2_state, strict=True, assign=True)
    return model.eval()


def _finish(warp: torch.Tensor, logit: torch.Tensor) -> MatchResult:
    """Decoder output (B, 2, H, W), logits (B, 1, H, W) -> MatchResult; matches leaving B get certainty 0."""
    b, _, h, w = warp.shape
    certainty = logit.float().sigmoid()[:, 0]
    to_b = warp.float().permute(0, 2, 3, 1)
    certainty = certainty.masked_fill((to_b.abs() > 1).any(dim=-1), 0.0)
    grid_a = normalised_grid(h, w, warp.device).permute(1, 2, 0)[None].expand(b, h, w, 2)
    return MatchResult(torch.cat((grid_a, to_b.clamp(-1, 1)), dim=-1), certainty)
