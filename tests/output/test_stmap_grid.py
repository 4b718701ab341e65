"""The STMap of a result tracked on a smaller grid than the output, and the rule that a pixel
showing the reference points at it."""
from __future__ import annotations

import torch

from mft_propagate.output.stmap import compute_stmap, reference_coordinates, stmap_to_pixels


def _grid(height: int, width: int) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(height).float(), torch.arange(width).float(), indexing="ij")
    return torch.stack([xs, ys])


def _zoom_flow(height: int, width: int, zoom: float, shift: tuple[float, float]) -> torch.Tensor:
    """The flow of x_frame = c + zoom (x_ref - c) + shift about the image centre c, in pixel
    centres of a (height, width) grid (areas scale with the grid, so so does the shift)."""
    g = _grid(height, width)
    centre = torch.tensor([(width - 1) / 2, (height - 1) / 2]).view(2, 1, 1)
    return centre + zoom * (g - centre) + torch.tensor(shift).view(2, 1, 1) - g


def test_inverse_on_the_tracking_grid_matches_the_exact_inverse_at_output_size() -> None:
    # The same affine motion described on a 40x60 tracking grid and at its 4x output size:
    # the inverse found on the small grid and resampled is the exact inverse at full size.
    # Within half a tracking pixel of the border the offset is held, not extrapolated, which
    # costs (1 - 1/zoom) * s / 2 = 0.1 px there; positions resampled instead would be off by
    # up to s / 2 = 2 px at every border.
    h, w, s = 40, 60, 4
    zoom, shift = 1.05, (1.5, -0.75)
    small = _zoom_flow(h, w, zoom, shift)
    stmap, alpha = compute_stmap(small, torch.zeros(1, h, w), 0.5, size=(h * s, w * s))
    assert stmap.shape == (2, h * s, w * s) and alpha.shape == (1, h * s, w * s)
    coords = stmap_to_pixels(stmap)
    # Exact inverse at full size: x_ref = c + (x_frame - shift - c) / zoom, shift in full pixels.
    big = _grid(h * s, w * s)
    centre = torch.tensor([(w * s - 1) / 2, (h * s - 1) / 2]).view(2, 1, 1)
    truth = centre + (big - torch.tensor([shift[0] * s, shift[1] * s]).view(2, 1, 1) - centre) / zoom
    covered = alpha[0] > 0.99
    assert covered.float().mean() > 0.8
    error = (coords - truth).norm(dim=0)
    inner = torch.zeros_like(covered)
    inner[s : -s, s : -s] = True
    assert error[covered & inner].max() < 1e-3
    assert error[covered].max() < 0.11


def test_resampled_identity_is_exact_up_to_the_border() -> None:
    stmap, alpha = compute_stmap(torch.zeros(2, 9, 13), torch.zeros(1, 9, 13), 0.5, size=(27, 39))
    assert torch.allclose(stmap_to_pixels(stmap), _grid(27, 39), atol=1e-4)
    assert torch.allclose(alpha, torch.ones(1, 27, 39))


def test_a_visible_pixel_never_points_outside_the_reference() -> None:
    # Strong compression next to the border (a surface receding into a corner) gives the
    # first-order splat large inverse slopes: averages of corrected positions can leave the
    # reference. Wherever the frame shows the reference, its STMap must point inside it.
    torch.manual_seed(3)
    h, w = 48, 64
    g = _grid(h, w)
    squeeze = torch.where(g[0] < 12, -0.85 * g[0] + 4.0, torch.full_like(g[0], -6.2))
    flow = torch.stack([squeeze, torch.zeros(h, w)]) + 0.8 * torch.randn(2, h, w)
    coords, alpha = reference_coordinates(flow, torch.zeros(1, h, w), 0.5)
    overlaps = (coords[0] > -1) & (coords[0] < w) & (coords[1] > -1) & (coords[1] < h)
    assert alpha.max() > 0.5
    assert (alpha[0][~overlaps] == 0).all()
    # The rule also holds after resampling to a larger output grid.
    stmap, big_alpha = compute_stmap(flow, torch.zeros(1, h, w), 0.5, size=(3 * h, 3 * w))
    big = stmap_to_pixels(stmap)
    overlaps = (big[0] > -1) & (big[0] < 3 * w) & (big[1] > -1) & (big[1] < 3 * h)
    assert (big_alpha[0][~overlaps] == 0).all()
