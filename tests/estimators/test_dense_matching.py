"""The dense-matcher adapter: normalised warps to pixel flows, certainty to MFT's occlusion and sigma."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mft_propagate.estimators.dense_matching.adapter import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    certainty_to_mft,
    preprocess,
    warp_to_flow,
)


def _grid(h: int, w: int) -> torch.Tensor:
    """(h, w, 2) normalised pixel centres, x first."""
    ys = torch.linspace(-1 + 1 / h, 1 - 1 / h, h)
    xs = torch.linspace(-1 + 1 / w, 1 - 1 / w, w)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack((gx, gy), dim=-1)


def _warp(h: int, w: int, to_target) -> torch.Tensor:
    """(1, h, w, 4) warp whose B coordinates are to_target(A coordinates), both normalised."""
    a = _grid(h, w)
    return torch.cat((a, to_target(a)), dim=-1)[None]


def test_identity_at_another_resolution_is_zero_flow():
    flow, rho = warp_to_flow(_warp(6, 8, lambda a: a), torch.full((6, 8), 0.7), (15, 20), (15, 20))
    assert flow.shape == (2, 15, 20) and rho.shape == (1, 15, 20)
    assert torch.allclose(flow, torch.zeros_like(flow), atol=1e-5)
    assert torch.allclose(rho, torch.full_like(rho, 0.7))


def test_pixel_translation_is_exact_up_to_the_border():
    h, w = 12, 16
    shift = torch.tensor([3.0 * 2 / w, -1.5 * 2 / h])  # +3 px in x, -1.5 px in y, normalised
    flow, _ = warp_to_flow(_warp(5, 7, lambda a: a + shift), torch.ones(1, 1, 5, 7), (h, w), (h, w))
    assert torch.allclose(flow[0], torch.full((h, w), 3.0), atol=1e-5)
    assert torch.allclose(flow[1], torch.full((h, w), -1.5), atol=1e-5)


def test_target_of_another_size_scales_to_its_pixels():
    # B is A scaled by 2: the same normalised point lands at x_B = 2 x_A + 0.5 in pixels
    flow, _ = warp_to_flow(_warp(4, 6, lambda a: a), torch.ones(4, 6), (8, 12), (16, 24))
    ys, xs = torch.meshgrid(torch.arange(8.0), torch.arange(12.0), indexing="ij")
    assert torch.allclose(flow[0], xs + 0.5, atol=1e-5)
    assert torch.allclose(flow[1], ys + 0.5, atol=1e-5)


def test_affine_warp_matches_the_analytic_flow_inside():
    h, w = 9, 13
    flow, _ = warp_to_flow(_warp(h, w, lambda a: 0.8 * a + 0.1), torch.ones(h, w), (h, w), (h, w))
    ys, xs = torch.meshgrid(torch.arange(float(h)), torch.arange(float(w)), indexing="ij")
    x_n, y_n = (2 * xs + 1) / w - 1, (2 * ys + 1) / h - 1
    expected_x = (0.8 * x_n + 0.1 + 1) * w / 2 - 0.5 - xs
    expected_y = (0.8 * y_n + 0.1 + 1) * h / 2 - 0.5 - ys
    assert torch.allclose(flow[0], expected_x, atol=1e-5)
    assert torch.allclose(flow[1], expected_y, atol=1e-5)


def test_certainty_is_resampled_bilinearly_at_pixel_centres():
    rho = torch.tensor([[0.0, 1.0]])  # a 1 x 2 matcher grid
    _, out = warp_to_flow(_warp(1, 2, lambda a: a), rho, (1, 4), (1, 4))
    # source centres at matcher coordinates -0.25, 0.25, 0.75, 1.25 -> clamped to [0, 1]
    assert torch.allclose(out[0, 0], torch.tensor([0.0, 0.25, 0.75, 1.0]))


def test_certainty_to_mft_applies_the_threshold_strictly():
    rho = torch.tensor([[[0.0, 0.3, 0.5, 0.51, 1.0]]])
    occlusion, sigma = certainty_to_mft(rho, theta_rho=0.5)
    assert torch.allclose(occlusion, 1 - rho)
    big = math.sqrt(1000.0)
    assert torch.allclose(sigma, torch.tensor([[[big, big, big, 0.0, 0.0]]]))
    assert occlusion.shape == sigma.shape == rho.shape


def test_certainty_to_mft_gives_certain_flows_their_stated_sigma():
    rho = torch.tensor([0.2, 0.9])
    _, sigma = certainty_to_mft(rho, theta_rho=0.5, certain_sigma=2.0)
    assert torch.allclose(sigma, torch.tensor([math.sqrt(1000.0), 2.0]))


def test_preprocess_normalises_with_imagenet_statistics():
    mean_rgb = np.round(np.array(IMAGENET_MEAN) * 255).astype(np.uint8)
    image = np.broadcast_to(mean_rgb, (10, 14, 3)).copy()
    x = preprocess(image, (6, 8))
    assert x.shape == (1, 3, 6, 8) and x.dtype == torch.float32
    expected = (mean_rgb / 255.0 - np.array(IMAGENET_MEAN)) / np.array(IMAGENET_STD)
    assert np.allclose(x[0].mean(dim=(1, 2)).numpy(), expected, atol=1e-6)
    assert float(x[0].std(dim=(1, 2)).max()) < 1e-6


def test_preprocess_keeps_a_ramp_a_ramp_when_shrinking():
    ramp = np.tile(np.arange(64, dtype=np.uint8)[None, :, None] * 4, (8, 1, 3))
    x = preprocess(ramp, (8, 16))[0, 0]
    pixel = (x.numpy() * IMAGENET_STD[0] + IMAGENET_MEAN[0]) * 255
    # each output pixel averages 4 input pixels 4 apart in value: centres at 4 * (4 j + 1.5)
    assert np.allclose(pixel[:, 2:-2], 4 * (4 * np.arange(16)[2:-2] + 1.5), atol=1.0)


def test_preprocess_rejects_non_rgb_uint8():
    with pytest.raises(ValueError):
        preprocess(np.zeros((4, 4, 3), dtype=np.float32), (4, 4))
