"""From a dense matcher's output (normalised warp + certainty) to what MFT consumes.

Dense matchers (RoMa, DKM) predict, on their own working grid, where each pixel of image A
lands in image B, in normalised coordinates, and how certain that match is. MFT wants a flow
in source pixels on the source grid, an occlusion probability and a flow sigma.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from ...coordinates import from_normalised, pixel_grid, to_normalised

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# sigma**2 of a match the matcher is not sure about (Dense Matchers for Dense Tracking, sec. 3):
# large enough that any certain chain wins MFT's selection.
UNCERTAIN_VARIANCE = 1000.0


def preprocess(image: np.ndarray, size: tuple[int, int], device: torch.device | str | None = None) -> torch.Tensor:
    """An RGB frame as a matcher input.

    image: (H, W, 3) uint8 RGB. size: (h, w), the matcher's working resolution.
    Returns (1, 3, h, w) float32: resized bicubically (antialiased when shrinking, rounded to
    8 bits as the matchers' PIL pipelines do), scaled to [0, 1], minus the ImageNet mean,
    divided by its std.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {image.dtype} {image.shape}")
    x = torch.from_numpy(np.ascontiguousarray(image)).to(device).permute(2, 0, 1)[None].float()
    if tuple(x.shape[-2:]) != tuple(size):
        x = F.interpolate(x, size=tuple(size), mode="bicubic", align_corners=False, antialias=True)
        x = x.round().clamp(0.0, 255.0)
    mean = torch.tensor(IMAGENET_MEAN, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=x.device).view(1, 3, 1, 1)
    return (x / 255.0 - mean) / std


def warp_to_flow(
    warp: torch.Tensor,
    certainty: torch.Tensor,
    source_size: tuple[int, int],
    target_size: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """A matcher's warp A -> B as a flow in pixels on the source (A) grid.

    Convention:
        - warp: (H_m, W_m, 4) or (1, H_m, W_m, 4), (x_A, y_A, x_B, y_B) normalised to [-1, 1],
          pixel centres at -1 + 1/n .. 1 - 1/n (align_corners=False), on the matcher's grid
        - certainty: (H_m, W_m) (or with leading singleton dims) in [0, 1]
        - source_size, target_size: (H, W) in pixels of A and B
        - returns flow (2, H_A, W_A) float32, pixels, x first, pixel centres at integers,
          p_B = p_A + flow(p_A); and certainty (1, H_A, W_A)
    The normalised displacement x_B - x_A and the certainty are resampled to the source grid
    bilinearly at pixel centres, clamped at the border. Resampling the displacement rather than
    x_B keeps translations exact up to the image edge, where clamping x_B would pull the
    outermost half pixel of the source towards the matcher grid's outermost centre.
    """
    h_m, w_m = warp.shape[-3], warp.shape[-2]
    warp = warp.reshape(h_m, w_m, 4).permute(2, 0, 1).float()
    displacement = warp[2:] - warp[:2]
    rho = certainty.reshape(1, h_m, w_m).float()
    stacked = torch.cat((displacement, rho))[None]
    if (h_m, w_m) != tuple(source_size):
        stacked = F.interpolate(stacked, size=tuple(source_size), mode="bilinear", align_corners=False)
    displacement, rho = stacked[0, :2], stacked[0, 2:]
    source_px = pixel_grid(*source_size, device=warp.device)
    # the matcher's normalised coordinates are align_corners=False ones (coordinates module)
    target_n = to_normalised(source_px, *source_size, align_corners=False) + displacement
    flow = from_normalised(target_n, *target_size, align_corners=False) - source_px
    return flow, rho


def certainty_to_mft(certainty: torch.Tensor, theta_rho: float, certain_sigma: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Occlusion and sigma for MFT from a matcher's certainty rho (any shape, values in [0, 1]).

    occlusion = 1 - rho; sigma = certain_sigma (pixels; the paper's 0 by default) where
    rho > theta_rho, else sqrt(UNCERTAIN_VARIANCE). Returns (occlusion, sigma), both shaped
    like `certainty`.
    """
    occlusion = (1.0 - certainty).clamp(0.0, 1.0)
    sigma = torch.where(
        certainty > theta_rho,
        torch.full_like(certainty, certain_sigma),
        torch.full_like(certainty, math.sqrt(UNCERTAIN_VARIANCE)),
    )
    return occlusion, sigma
