from __future__ import annotations

import torch

from mft_propagate.splat import closing, fill_holes, normalize, splat, visibility


def grid(height: int, width: int) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(height).float(), torch.arange(width).float(), indexing="ij")
    return torch.stack([xs, ys])


def zoom_flow(height: int, width: int, scale: float) -> torch.Tensor:
    centre = torch.tensor([(width - 1) / 2, (height - 1) / 2]).view(2, 1, 1)
    return (grid(height, width) - centre) * (scale - 1.0)


def test_mass_is_conserved_for_a_random_flow_inside_the_target() -> None:
    torch.manual_seed(0)
    values = torch.rand(3, 20, 30)
    weights = torch.rand(1, 20, 30)
    flow = (torch.rand(2, 20, 30) - 0.5) * 6
    # Keep every landing point (and its four neighbours) inside the target.
    target = (grid(20, 30) + flow).clamp(torch.zeros(2, 1, 1), torch.tensor([28.99, 18.99]).view(2, 1, 1))
    flow = target - grid(20, 30)
    accumulated, weight_sum = splat(values, flow, weights)
    assert torch.allclose(weight_sum.sum(), weights.sum(), rtol=1e-5)
    assert torch.allclose(accumulated.sum(dim=(1, 2)), (values * weights).sum(dim=(1, 2)), rtol=1e-5)


def test_integer_translation_moves_values_exactly_and_drops_what_leaves() -> None:
    values = torch.rand(2, 8, 10)
    flow = torch.zeros(2, 8, 10)
    flow[0], flow[1] = 3.0, -2.0
    accumulated, weight_sum = splat(values, flow)
    assert torch.equal(accumulated[:, :6, 3:], values[:, 2:, :7])
    assert torch.equal(weight_sum[:, :6, 3:], torch.ones(1, 6, 7))
    assert weight_sum[:, 6:].sum() == 0 and weight_sum[:, :, :3].sum() == 0


def test_fractional_translation_normalises_to_bilinear_interpolation() -> None:
    values = grid(8, 10)[:1] * 2.0 + 1.0  # linear in x
    flow = torch.zeros(2, 8, 10)
    flow[0] = 0.25
    accumulated, weight_sum = splat(values, flow)
    result = normalize(accumulated, weight_sum)
    # Target x receives sources x - 1 (weight 0.25) and x (weight 0.75): value at x - 0.25.
    assert torch.allclose(result[0, :, 1:], 2.0 * (grid(8, 10)[0, :, 1:] - 0.25) + 1.0, atol=1e-5)
    assert torch.allclose(weight_sum[0, :, 1:], torch.ones(8, 9))


def test_output_size_and_non_finite_flow() -> None:
    flow = torch.zeros(2, 4, 4)
    flow[0, 0, 0] = float("nan")
    accumulated, weight_sum = splat(torch.ones(1, 4, 4), flow, size=(6, 5))
    assert accumulated.shape == (1, 6, 5) and weight_sum.shape == (1, 6, 5)
    assert weight_sum[0, 0, 0] == 0 and weight_sum.sum() == 15
    assert weight_sum[:, 4:].sum() == 0 and weight_sum[:, :, 4].sum() == 0


def test_first_order_slopes_make_an_affine_splat_exact() -> None:
    height, width, scale = 40, 50, 1.6
    flow = zoom_flow(height, width, scale)
    values = grid(height, width)
    inverse = torch.eye(2).view(2, 2, 1, 1).expand(2, 2, height, width) / scale
    plain = normalize(*splat(values, flow))
    exact = normalize(*splat(values, flow, slopes=inverse))
    centre = torch.tensor([(width - 1) / 2, (height - 1) / 2]).view(2, 1, 1)
    truth = (grid(height, width) - centre) / scale + centre
    inner = (slice(None), slice(10, 30), slice(10, 40))
    assert (exact - truth)[inner].abs().max() < 1e-4
    assert (plain - truth)[inner].abs().max() > 0.1


def test_zoom_in_has_no_holes_after_filling() -> None:
    height, width, scale = 40, 40, 2.6  # source pixels land 2.6 px apart: empty pixels between
    flow = zoom_flow(height, width, scale)
    accumulated, weight_sum = splat(torch.ones(1, height, width), flow)
    inner = (slice(None), slice(5, 35), slice(5, 35))
    assert (weight_sum[inner] < 1e-3).any()
    filled, filled_sum = fill_holes(accumulated, weight_sum)
    assert (filled_sum[inner] >= 1e-3).all()
    assert torch.allclose(normalize(filled, filled_sum)[inner], torch.ones(1, 30, 30))
    # Untouched where the splat had landed.
    assert torch.equal(filled_sum[weight_sum >= 1e-3], weight_sum[weight_sum >= 1e-3])


def test_fill_holes_keeps_large_uncovered_areas_empty() -> None:
    weight_sum = torch.ones(1, 12, 12)
    weight_sum[:, 4:9, 4:9] = 0  # 5 x 5: new content, not a pin-hole
    weight_sum[:, 1, 1] = 0  # pin-hole
    _, filled = fill_holes(weight_sum.clone(), weight_sum)
    assert filled[0, 1, 1] == 1
    assert filled[:, 5:8, 5:8].sum() == 0


def test_closing_fills_pits_and_keeps_edges() -> None:
    image = torch.zeros(1, 5, 10)
    image[..., 5:] = 1.0
    image[:, 2, 7] = 0.2
    closed = closing(image)
    assert closed[0, 2, 7] == 1.0
    assert torch.equal(closed[..., :5], torch.zeros(1, 5, 5))
    assert torch.equal(closed[..., 5:], torch.ones(1, 5, 5))  # nothing lost at the border


def test_visibility_ramps_across_the_threshold_and_is_one_half_there() -> None:
    occlusion = torch.tensor([[[0.0, 0.01, 0.02, 0.025, 0.03, 0.5]]])
    assert torch.allclose(visibility(occlusion, 0.02), torch.tensor([[[1.0, 1.0, 0.5, 0.25, 0.0, 0.0]]]), atol=1e-5)
    roma = torch.tensor([[[0.5, 0.925, 0.95, 0.975, 1.0]]])
    assert torch.allclose(visibility(roma, 0.95), torch.tensor([[[1.0, 1.0, 0.5, 0.0, 0.0]]]), atol=1e-5)
    classical = torch.tensor([[[0.25, 0.5, 0.6, 0.75]]])
    assert torch.allclose(visibility(classical, 0.5), torch.tensor([[[1.0, 0.5, 0.3, 0.0]]]), atol=1e-5)
