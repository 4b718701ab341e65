"""STMaps: for each pixel of a frame, where it comes from in the reference frame.

MFT gives reference -> frame (defined on the reference grid); a compositor warping reference
paint into the frame needs frame -> reference (defined on the frame grid). The inverse is
found by splatting each reference pixel's own coordinates to where it lands.
"""
from __future__ import annotations

import torch

from ..coordinates import pixel_grid
from ..splat import closing, fill_holes, splat, visibility
from .resample import row_bands, upsample

# A reference pixel stretched by more than 3x per axis (area 9) no longer covers the frame:
# its footprint is capped there so such areas show as partly uncovered; one compressed more
# than that carries no first-order correction (its inverse Jacobian would be unreliable).
MAX_AREA = 9.0
# Splatted area that counts as fully covered: bilinear splats of a surface zoomed by s per
# axis sum to between (2 - s) s and s per axis, a slow beat too wide to close for s near 1.
FULL_COVERAGE = 0.95
# Below this received weight a target pixel has no meaningful average.
MIN_WEIGHT = 1e-6


def jacobian(flow: torch.Tensor) -> torch.Tensor:
    """d(p + flow(p)) / dp: (2, 2, H, W), J[i, j] = d frame_i / d reference_j, x first.

    Derivatives take, per axis, the smaller of the forward and backward differences (0 when
    they disagree in sign), so a pixel next to a motion boundary takes the slope of its own
    side instead of the jump. flow: (2, H, W) pixels, x first.
    """

    def slope(f: torch.Tensor, dim: int) -> torch.Tensor:
        if f.shape[dim] < 2:
            return torch.zeros_like(f)
        d = torch.diff(f, dim=dim)
        first, last = d.narrow(dim, 0, 1), d.narrow(dim, d.shape[dim] - 1, 1)
        forward, backward = torch.cat([d, last], dim=dim), torch.cat([first, d], dim=dim)
        smaller = torch.where(forward.abs() < backward.abs(), forward, backward)
        return torch.where(forward * backward > 0, smaller, torch.zeros_like(smaller))

    u, v = flow[0].float(), flow[1].float()
    return torch.stack(
        [torch.stack([1.0 + slope(u, 1), slope(u, 0)]), torch.stack([slope(v, 1), 1.0 + slope(v, 0)])]
    )


def reference_coordinates(
    flow: torch.Tensor, occlusion: torch.Tensor, occlusion_threshold: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Invert reference -> frame: for each frame pixel, the reference position it shows.

    Convention:
        - flow: (2, H, W) float32, pixels, x first, on the reference grid; the reference pixel
          p appears at p + flow(p) in the frame; pixel centres at integer coordinates
        - occlusion: (1, H, W) in [0, 1] on the reference grid; MFT's occlusion_threshold
    Returns (coords (2, H, W) float32, pixels, x first: the reference position shown by each
    frame pixel; alpha (1, H, W) float32 in [0, 1]), both on the frame grid.

    Each reference pixel carries its position and the local inverse Jacobian to the frame
    pixels around its landing point (first-order splat, exact for locally affine motion),
    weighted by its visibility(); a frame pixel averages what it receives. alpha = coverage *
    visible share, from the reference area landing on the pixel (footprints |det J|,
    bilinear weights): 0 where the content is new or the reference surface is hidden, 1
    where a visible surface covers it even if hidden ones land there too, soft at edges;
    dips between the splats of a stretched surface are closed. Frame pixels that no visible
    reference pixel reaches hold their own position (identity).
    """
    _, height, width = flow.shape
    device = flow.device
    grid = pixel_grid(height, width, device)
    seen = visibility(occlusion, occlusion_threshold)
    j = jacobian(flow)
    det = j[0, 0] * j[1, 1] - j[0, 1] * j[1, 0]
    area = det.abs().clamp(max=MAX_AREA).unsqueeze(0)
    invertible = det.abs() >= 1.0 / MAX_AREA
    inverse = torch.stack([torch.stack([j[1, 1], -j[0, 1]]), torch.stack([-j[1, 0], j[0, 0]])])
    inverse = torch.where(invertible, inverse / torch.where(invertible, det, torch.ones_like(det)), 0.0)

    values = torch.cat([grid * seen, area * seen, seen, area])
    accumulated, _ = fill_holes(*splat(values, flow, slopes=inverse * seen))
    visible_xy, visible_area, visible_weight, all_area = (
        accumulated[0:2],
        accumulated[2:3],
        accumulated[3:4],
        accumulated[4:5],
    )
    # Coverage (how much reference surface lands here, at most 1) is closed: the dips between
    # splats of a stretched or jittered surface are sampling, not absence, while the edges
    # of new content are monotone and stay soft. Slow beats of the bilinear sampling under a
    # slight zoom are too wide to close and stay above FULL_COVERAGE. The visible share divides by at most one
    # surface's worth of area, so a visible surface over a hidden one counts fully.
    coverage = closing((all_area / FULL_COVERAGE).clamp(0.0, 1.0), radius=2)
    share = visible_area / torch.minimum(all_area, coverage).clamp_min(MIN_WEIGHT)
    alpha = torch.where(all_area > MIN_WEIGHT, coverage * share.clamp(0.0, 1.0), torch.zeros_like(coverage))
    coords = torch.where(visible_weight > MIN_WEIGHT, visible_xy / visible_weight.clamp_min(MIN_WEIGHT), grid)
    return coords, _held_inside(coords, alpha)


def _held_inside(coords: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """alpha with 0 wherever the pixel at coords (2, H, W), a pixel-sized square around them,
    no longer overlaps the reference's area [-0.5, W - 0.5] x [-0.5, H - 0.5]: such a pixel
    shows nothing of the reference, whatever the averages of what landed on it say (a pixel
    at the reference's edge that overlaps it keeps its soft alpha)."""
    height, width = coords.shape[-2:]
    inside = (coords[0] > -1.0) & (coords[0] < width) & (coords[1] > -1.0) & (coords[1] < height)
    return torch.where(inside, alpha, torch.zeros_like(alpha))


def pixels_to_stmap(coords: torch.Tensor) -> torch.Tensor:
    """Pixel coordinates (2, H, W) x first -> Nuke STMap (s, t) over a W x H reference.

    s = (x + 0.5) / W, t = 1 - (y + 0.5) / H: (0, 0) is the bottom-left corner of the image,
    (1, 1) the top-right corner.
    """
    height, width = coords.shape[-2:]
    return torch.stack([(coords[0] + 0.5) / width, 1.0 - (coords[1] + 0.5) / height])


def stmap_to_pixels(stmap: torch.Tensor) -> torch.Tensor:
    """Nuke STMap (s, t) (2, H, W) -> reference pixel coordinates (2, H, W), x first, pixels,
    pixel centres at integers, for a reference of the same W x H: x = s W - 0.5,
    y = (1 - t) H - 0.5. Inverse of pixels_to_stmap."""
    height, width = stmap.shape[-2:]
    return torch.stack([stmap[0] * width - 0.5, (1.0 - stmap[1]) * height - 0.5])


def compute_stmap(
    flow: torch.Tensor, occlusion: torch.Tensor, occlusion_threshold: float, size: tuple[int, int] | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """The EXR's STMap layer from an MFT result: (stmap (2, H', W') float32 Nuke (s, t),
    alpha (1, H', W') float32 in [0, 1]) on the frame grid; see reference_coordinates().

    size: (H', W') of the output grid when the result was tracked on a smaller one (flow and
    occlusion (·, h, w) on the tracking grid; the layer is then on the CPU). The inverse is
    found on the tracking grid, at a fraction of the cost of inverting at the output size,
    and each frame pixel's offset from its own position is resampled bilinearly and scaled,
    as flows are (output.resample): the borders, where an edge offset is held, keep the
    identity exact. The rule that alpha is 0 where the pixel no longer overlaps the
    reference holds at the output size too.
    """
    coords, alpha = reference_coordinates(flow, occlusion, occlusion_threshold)
    if size is None or tuple(size) == tuple(coords.shape[-2:]):
        return pixels_to_stmap(coords), alpha
    height, width = size
    h, w = coords.shape[-2:]
    xs, ys = _axes(h, w, coords.device)
    # Offsets in STMap units (s = (x + 0.5) / W, t = 1 - (y + 0.5) / H) before resampling,
    # which is linear: the full-size grid is then touched once per channel.
    offsets = torch.cat([((coords[0] - xs) / w)[None], ((coords[1] - ys) / -h)[None], alpha])
    up = upsample(offsets, height, width)
    big_x, big_y = _axes(height, width, up.device)
    up[0].add_((big_x + 0.5) / width)
    up[1].add_(1.0 - (big_y + 0.5) / height)
    for band in row_bands(height, width):
        s, t = up[0, band], up[1, band]
        # _held_inside's test, x in (-1, W) and y in (-1, H), read in (s, t).
        inside = (s > -0.5 / width) & (s < 1.0 + 0.5 / width) & (t > -0.5 / height) & (t < 1.0 + 0.5 / height)
        up[2, band].mul_(inside)
    return up[:2], up[2:3]


def _axes(height: int, width: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixel-centre x (1, width) and y (height, 1) coordinates, float32."""
    return (
        torch.arange(width, dtype=torch.float32, device=device).view(1, width),
        torch.arange(height, dtype=torch.float32, device=device).view(height, 1),
    )
