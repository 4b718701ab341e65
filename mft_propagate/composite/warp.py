"""Carrying reference-frame paint into another frame, occlusion-aware, two ways.

Both modes answer the same question: what of the paint shows in this frame, and where.
Parts whose reference pixels are hidden in the frame get alpha 0 there (and come back when
visible again); pixels of the frame that no visible reference pixel reaches (new content)
get alpha 0, so the plate stays untouched there.

- `warp_forward` pushes each reference pixel along MFT's flow (bilinear splatting, weighted by
  visibility, normalised, pin-holes filled).
- `warp_stmap` pulls, for each pixel of the frame, the paint at the reference position the
  STMap names, and multiplies by the STMap's alpha: exactly what a compositor's STMap node does.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from ..coordinates import sample
from ..splat import fill_holes, normalize, splat, visibility

# Hidden reference pixels keep this much splatting weight: enough that a region only hidden
# pixels reach still reads as "reached, not visible" rather than as a hole to fill, too
# little to show through visible pixels landing on the same target pixel.
_HIDDEN_WEIGHT = 1e-3


def occlusion_alpha(occlusion: torch.Tensor, threshold: float, softness: float | None = None) -> torch.Tensor:
    """Soft visibility in [0, 1] from MFT's occlusion probability.

    1 up to `threshold` (MFT's meaning of visible: occlusion <= threshold), then falling
    linearly to 0 over `softness`; softness None is splat.visibility's width
    min(threshold, 1 - threshold), softness 0 is a hard cut.
    occlusion: (1, H, W) float in [0, 1]; returns (1, H, W) float32.
    """
    if softness is None:
        return visibility(occlusion, threshold)
    occlusion = occlusion.float()
    if softness <= 0.0:
        return (occlusion <= threshold).float()
    return ((threshold + softness - occlusion) / softness).clamp(0.0, 1.0)


def carry_forward(values: torch.Tensor, flow: torch.Tensor, alpha: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reference-grid values as they appear in a frame, by splatting along the flow.

    Convention:
        - values: (C, H, W) float32 on the reference grid (e.g. premultiplied RGBA paint)
        - flow: (2, H, W) float32, pixels, x first; reference pixel p shows at p + flow(p)
          in the frame, pixel centres at integer coordinates
        - alpha: (1, H, W) in [0, 1], visibility of each reference pixel in the frame
          (see occlusion_alpha)
    Returns (mean (C, H, W), shown (1, H, W)) on the frame's grid (same size): each target
    pixel's visibility-weighted mean of the values landing on it (hidden pixels behind a
    visible surface lose to it: no double cover), and the mean visibility of what lands there
    (1 where visible reference content shows, 0 where it is hidden or the content is new;
    soft at occlusion edges). Pin-holes left by stretching are filled from their neighbours.
    The reference grid is ringed with one transparent (zero-valued), visible pixel that moves
    with its neighbour, so values fade to 0 at the frame border the way bilinear lookup with
    zero padding fades them.
    """
    height, width = values.shape[1:]
    padded_values = F.pad(values.float(), (1, 1, 1, 1))
    padded_alpha = F.pad(alpha.float(), (1, 1, 1, 1), value=1.0)
    # The ring moves with the nearest reference pixel; its flow is relative to the padded grid.
    padded_flow = F.pad(flow.float().unsqueeze(0), (1, 1, 1, 1), mode="replicate").squeeze(0)
    shift = torch.tensor([-1.0, -1.0], device=flow.device).view(2, 1, 1)
    weights = padded_alpha + _HIDDEN_WEIGHT
    accumulated, weight_sum = splat(torch.cat([padded_values, padded_alpha]), padded_flow + shift, weights, size=(height, width))
    accumulated, weight_sum = fill_holes(accumulated, weight_sum, min_weight=_HIDDEN_WEIGHT / 10)
    mean = normalize(accumulated, weight_sum, min_weight=_HIDDEN_WEIGHT / 100)
    return mean[:-1], mean[-1:]


def warp_forward(paint: torch.Tensor, flow: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """The reference-frame paint as it appears in a frame, by splatting along the flow.

    Convention:
        - paint: (4, H, W) float32 premultiplied RGBA on the reference grid
        - flow: (2, H, W) float32, pixels, x first; reference pixel p shows at p + flow(p)
          in the frame, pixel centres at integer coordinates
        - alpha: (1, H, W) in [0, 1], visibility of each reference pixel in the frame
          (see occlusion_alpha)
    Returns (4, H, W) float32 premultiplied RGBA on the frame's grid (same size): the paint
    carried by carry_forward, times the mean visibility of what lands there (soft occlusion
    edges); the paint's edge at the frame border is antialiased as bilinear lookup would.
    """
    mean, shown = carry_forward(paint, flow, alpha)
    return mean * shown


def warp_stmap(paint: torch.Tensor, source_xy: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """The reference-frame paint as it appears in a frame, by lookup through an STMap.

    Convention:
        - paint: (4, H_ref, W_ref) float32 premultiplied RGBA on the reference grid
        - source_xy: (2, H, W) float32 on the frame's grid: for each pixel of the frame, the
          reference pixel it shows, in pixels, x first, pixel centres at integers (convert a
          Nuke-convention STMap with output.stmap.stmap_to_pixels)
        - alpha: (1, H, W) in [0, 1], the STMap's alpha (1 where a visible reference pixel shows)
    Returns (4, H, W) float32 premultiplied RGBA: bilinear lookup of the paint (zero outside
    the reference frame) times alpha.
    """
    return sample(paint, source_xy, padding="zeros") * alpha.float()
