"""RoMa (outdoor) against the official implementation's outputs for the synthetic weights.

The vectors in tests/data/roma/ were produced by romatch on the CPU in float32 (no fused
local correlation, symmetric=False, attenuate_cert=True), coarse 224 x 224, upsample 448 x 448.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
import torch

from mft_propagate.estimators.roma import DINOV2_FILE, MATCHER_FILE, published_layout
from mft_propagate.estimators.roma.decoder import anchors_to_warp
from mft_propagate.coordinates import normalised_grid
from mft_propagate.estimators.roma.model import RoMa, load_roma
from mft_propagate.estimators.roma.refiner import local_correlation
from synthetic_weights import synthetic_state_dict

DATA = Path(__file__).resolve().parents[1] / "data" / "roma"
VECTORS = sorted(DATA.glob("roma_*.npz"))
TOLERANCE = 1e-3


@functools.cache
def layouts() -> dict[str, dict]:
    """The published layouts as the package ships them (copied from the test vectors' schemas)."""
    return {name: published_layout(name) for name in (MATCHER_FILE, DINOV2_FILE)}


@functools.cache
def synthetic_roma() -> RoMa:
    """RoMa with the recipe's synthetic weights: ~415M values, so built once per test session
    (test_roma_estimator.py uses it too)."""
    matcher, dinov2 = (synthetic_state_dict({"tensors": layouts()[name]}) for name in (MATCHER_FILE, DINOV2_FILE))
    return load_roma(matcher, dinov2)


@pytest.fixture
def roma() -> RoMa:
    return synthetic_roma()


def _layout(state: dict[str, torch.Tensor]) -> list[tuple[str, list[int]]]:
    return [(name, list(t.shape)) for name, t in state.items()]


def test_state_dicts_have_the_published_layouts_in_order(roma):
    for module, name in ((roma.matcher, MATCHER_FILE), (roma.dinov2, DINOV2_FILE)):
        expected = [(n, spec["shape"]) for n, spec in layouts()[name].items()]
        assert _layout(module.state_dict()) == expected


def test_dinov2_is_not_part_of_the_matcher_checkpoint(roma):
    assert not any("dinov2" in name or name.startswith(("blocks.", "pos_embed")) for name in roma.matcher.state_dict())


def test_vectors_are_present():
    assert len(VECTORS) >= 2


@pytest.mark.parametrize("path", VECTORS, ids=lambda p: p.stem)
def test_coarse_pass_matches_the_official_outputs(roma, path):
    data = np.load(path)
    with torch.inference_mode():
        result = roma.match(torch.from_numpy(data["coarse_A"]), torch.from_numpy(data["coarse_B"]))
    assert result.warp.shape == data["coarse_warp"].shape
    np.testing.assert_allclose(result.warp.numpy(), data["coarse_warp"], atol=TOLERANCE, rtol=0)
    np.testing.assert_allclose(result.certainty.numpy(), data["coarse_certainty"], atol=TOLERANCE, rtol=0)


@pytest.mark.slow
@pytest.mark.parametrize("path", VECTORS, ids=lambda p: p.stem)
def test_upsampled_pass_matches_the_official_outputs(roma, path):
    data = np.load(path)
    inputs = (torch.from_numpy(data[k]) for k in ("coarse_A", "coarse_B", "fine_A", "fine_B"))
    with torch.inference_mode():
        result = roma.match(*inputs)
    assert result.warp.shape == data["warp"].shape
    np.testing.assert_allclose(result.warp.numpy(), data["warp"], atol=TOLERANCE, rtol=0)
    np.testing.assert_allclose(result.certainty.numpy(), data["certainty"], atol=TOLERANCE, rtol=0)


def test_a_confident_anchor_gives_its_position():
    n = 4
    logits = torch.full((1, n * n, 2, 3), -50.0)
    logits[0, 6, 0, 0] = 50.0  # anchor row 1, column 2
    logits[0, 0, 1, 2] = 50.0  # the first anchor: its clamped left neighbour counts twice
    warp = anchors_to_warp(logits)
    anchors = normalised_grid(n, n)
    assert torch.allclose(warp[0, :, 0, 0], anchors[:, 1, 2], atol=1e-6)
    assert torch.allclose(warp[0, :, 1, 2], anchors[:, 0, 0], atol=1e-6)


def test_a_two_way_tie_between_neighbours_gives_their_midpoint():
    n = 4
    logits = torch.full((1, n * n, 1, 1), -50.0)
    logits[0, 5, 0, 0] = logits[0, 9, 0, 0] = 10.0  # (row 1, col 1) and the one below it
    warp = anchors_to_warp(logits)[0, :, 0, 0]
    anchors = normalised_grid(n, n)
    assert torch.allclose(warp, (anchors[:, 1, 1] + anchors[:, 2, 1]) / 2, atol=1e-5)


def test_local_correlation_samples_the_window_around_the_warp():
    torch.manual_seed(0)
    h, w, c, r = 9, 11, 16, 2
    x, y = torch.randn(1, c, h, w), torch.randn(1, c, h, w)
    corr = local_correlation(x, y, normalised_grid(h, w)[None], r)
    assert corr.shape == (1, (2 * r + 1) ** 2, h, w)
    size = 2 * r + 1
    for dy, dx in ((0, 0), (0, 1), (-2, 1), (2, -2)):
        # offsets are y-major: (dy, dx) is channel (dy + r) * (2r + 1) + (dx + r)
        channel = corr[0, (dy + r) * size + (dx + r)]
        expected = (x * y.roll((-dy, -dx), dims=(-2, -1))).sum(dim=1)[0] / c**0.5
        inside = (slice(r, h - r), slice(r, w - r))
        assert torch.allclose(channel[inside], expected[inside], atol=1e-5)
    # outside B the window samples zeros
    assert torch.all(corr[0, (0 + r) * size + (2 + r), :, -2:] == 0)
