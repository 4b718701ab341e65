"""Chaining and selection against a plain, field-by-field statement of the published arithmetic."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from mft_propagate.tracking.chain import CandidateSelector, as_block, as_pair_flow
from mft_propagate.types import PairFlow

H, W = 23, 31
THRESHOLD = 0.02


def _sample(field: torch.Tensor, positions: torch.Tensor, padding: str = "zeros") -> torch.Tensor:
    """Bilinear samples of a (C, H, W) field at (2, H, W) pixel positions, zero (or the edge
    value, padding='border') beyond the outermost pixel centres."""
    h, w = field.shape[-2:]
    scale = torch.from_numpy(np.array([2 / (w - 1), 2 / (h - 1)]).astype(np.float32)).view(1, 1, 1, 2)
    grid = positions.permute(1, 2, 0)[None] * scale - 1
    return F.grid_sample(field[None], grid, padding_mode=padding, align_corners=True)[0]


def _reference(results: list[PairFlow], pairs: list[PairFlow], fallback: str = "first", padding: str = "zeros") -> PairFlow:
    """Each candidate chained on its own, stacked, scored, argmax-selected, then outside -> occluded.
    fallback 'lowest-sigma': where no candidate is visible, the score is -sigma over all of them."""
    H, W = results[0].flow.shape[-2:]
    ys, xs = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    p = torch.stack((xs, ys)).float()
    flows, occlusions, sigmas = [], [], []
    for left, pair in zip(results, pairs):
        q = p + left.flow
        flows.append(q + _sample(pair.flow, q, padding) - p)
        occlusions.append(torch.maximum(left.occlusion, _sample(pair.occlusion, q, padding)))
        sigmas.append(torch.sqrt(torch.square(left.sigma) + torch.square(_sample(pair.sigma, q, padding))))
    flow, occlusion, sigma = torch.stack(flows), torch.stack(occlusions), torch.stack(sigmas)
    score = -sigma
    score[occlusion > THRESHOLD] = -torch.inf
    if fallback == "lowest-sigma":
        none_visible = (occlusion > THRESHOLD).all(dim=0, keepdim=True).expand_as(score)
        score = torch.where(none_visible, -sigma, score)
    best = score.max(dim=0, keepdim=True).indices
    out = PairFlow(
        flow.gather(0, best.expand(1, 2, H, W))[0],
        occlusion.gather(0, best)[0].clone(),
        sigma.gather(0, best)[0],
    )
    q = p + out.flow
    outside = (q[0] < 0) | (q[1] < 0) | (q[0] >= W) | (q[1] >= H)
    out.occlusion[outside[None]] = 1
    return out


def _random(generator: torch.Generator, reach: float, shape: tuple[int, int] = (H, W)) -> PairFlow:
    """Smooth-ish random field: flow within +-reach px, occlusion half near 0, sigma in [0, 2)."""
    flow = (torch.rand(2, *shape, generator=generator) * 2 - 1) * reach
    occlusion = torch.rand(1, *shape, generator=generator) ** 8
    sigma = torch.rand(1, *shape, generator=generator) * 2
    return PairFlow(flow, occlusion, sigma)


@pytest.mark.parametrize("candidates", [1, 2, 7])
def test_select_equals_the_plain_arithmetic_bit_for_bit(candidates):
    generator = torch.Generator().manual_seed(candidates)
    results = [_random(generator, 4.0) for _ in range(candidates)]
    pairs = [_random(generator, 3.0) for _ in range(candidates)]
    if candidates > 2:  # exact ties and all-occluded pixels must resolve to the first candidate
        results[2], pairs[2] = results[1], pairs[1]
        for r in results:
            r.occlusion[:, :3] = 1.0
    expected = _reference(results, pairs)
    got = CandidateSelector(H, W, "cpu", THRESHOLD).select([as_block(r) for r in results], pairs)
    assert torch.equal(got[:2], expected.flow)
    assert torch.equal(got[2:3], expected.occlusion)
    assert torch.equal(got[3:4], expected.sigma)
    assert (expected.occlusion == 1).any() and (expected.occlusion < THRESHOLD).any()


@pytest.mark.parametrize("candidates", [2, 7])
def test_lowest_sigma_fallback_equals_the_plain_arithmetic(candidates):
    generator = torch.Generator().manual_seed(10 + candidates)
    results = [_random(generator, 4.0) for _ in range(candidates)]
    pairs = [_random(generator, 3.0) for _ in range(candidates)]
    for r in results:  # a band of pixels where every candidate is occluded
        r.occlusion[:, :5] = 1.0
    expected = _reference(results, pairs, fallback="lowest-sigma")
    official = _reference(results, pairs)
    got = CandidateSelector(H, W, "cpu", THRESHOLD, fallback="lowest-sigma").select([as_block(r) for r in results], pairs)
    assert torch.equal(got[:2], expected.flow)
    assert torch.equal(got[2:3], expected.occlusion)
    assert torch.equal(got[3:4], expected.sigma)
    # Only pixels without a visible candidate (the official winner is occluded there) differ
    # from the official rule, and there the sigma is lower.
    changed = (expected.sigma != official.sigma)[0]
    assert changed[:5].any()
    assert not (changed & (official.occlusion[0] <= THRESHOLD)).any()
    assert (expected.sigma[0][changed] < official.sigma[0][changed]).all()


def test_border_padding_reads_the_edge_values_in_the_last_half_pixel():
    generator = torch.Generator().manual_seed(5)
    results = [_random(generator, 4.0) for _ in range(3)]
    pairs = [_random(generator, 3.0) for _ in range(3)]
    expected = _reference(results, pairs, fallback="lowest-sigma", padding="border")
    got = CandidateSelector(H, W, "cpu", THRESHOLD, fallback="lowest-sigma", padding="border").select(
        [as_block(r) for r in results], pairs
    )
    assert torch.equal(got[:2], expected.flow)
    assert torch.equal(got[2:3], expected.occlusion)
    assert torch.equal(got[3:4], expected.sigma)
    # A chain whose left position lies between the last pixel centre and the border reads the
    # edge pixel's sigma there, where zero padding fades it towards 0.
    left = PairFlow(torch.zeros(2, H, W), torch.zeros(1, H, W), torch.zeros(1, H, W))
    left.flow[0, :, -1] = 0.75  # the last column sits at x = W - 0.25: inside, beyond the last centre
    pair = PairFlow(torch.zeros(2, H, W), torch.zeros(1, H, W), torch.full((1, H, W), 2.0))
    zeros = CandidateSelector(H, W, "cpu", THRESHOLD).select([as_block(left)], [pair])
    border = CandidateSelector(H, W, "cpu", THRESHOLD, padding="border").select([as_block(left)], [pair])
    assert torch.allclose(zeros[3, :, -1], torch.full((H,), 0.5), atol=1e-4)
    assert torch.equal(border[3, :, -1], torch.full((H,), 2.0))
    assert torch.equal(border[3, :, :-1], zeros[3, :, :-1])


@pytest.mark.parametrize("fallback", ["first", "lowest-sigma"])
def test_refine_folds_the_direct_estimate_in_by_the_selection_rule(fallback):
    generator = torch.Generator().manual_seed(21)
    best_flow = _random(generator, 4.0)
    best = as_block(best_flow).clone()
    best[2:3, :4] = 1.0  # some pixels already occluded
    direct = _random(generator, 4.0)
    before = best.clone()
    got = CandidateSelector(H, W, "cpu", THRESHOLD, fallback=fallback).refine(best, direct)
    b_occ, d_occ = before[2:3] > THRESHOLD, direct.occlusion > THRESHOLD
    lower = direct.sigma < before[3:4]
    if fallback == "first":
        take = ~d_occ & (b_occ | lower)
    else:
        take = (~d_occ & b_occ) | ((d_occ == b_occ) & lower)
    expected = torch.where(take, torch.cat((direct.flow, direct.occlusion, direct.sigma)), before)
    ys, xs = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    q = torch.stack((xs, ys)).float() + expected[:2]
    outside = (q[0] < 0) | (q[1] < 0) | (q[0] >= W) | (q[1] >= H)
    expected[2][outside] = 1.0
    assert torch.equal(got, expected)
    assert take.any() and (~take).any()


def test_unknown_padding_is_refused():
    with pytest.raises(ValueError, match="padding"):
        CandidateSelector(H, W, "cpu", THRESHOLD, padding="reflection")


def test_unknown_fallback_is_refused():
    with pytest.raises(ValueError):
        CandidateSelector(H, W, "cpu", THRESHOLD, fallback="best")


@pytest.mark.parametrize("bands", [None, 1, 2, 3, 4, 5, 7, 64])
@pytest.mark.parametrize("shape", [(24, 35), (23, 31)])
def test_select_in_bands_equals_the_plain_arithmetic_bit_for_bit(bands, shape):
    # grid_sample gets the pixels as several batch entries (for its threads): no value may change,
    # whatever the number of bands and whether it divides H * W (23 * 31 has no divisor below 23)
    generator = torch.Generator().manual_seed(11)
    results = [_random(generator, 4.0, shape) for _ in range(7)]
    pairs = [_random(generator, 3.0, shape) for _ in range(7)]
    results[2], pairs[2] = results[1], pairs[1]
    for r in results:
        r.occlusion[:, :3] = 1.0
    expected = _reference(results, pairs)
    selector = CandidateSelector(*shape, "cpu", THRESHOLD, bands=bands)
    got = selector.select([as_block(r) for r in results], pairs)
    assert torch.equal(got[:2], expected.flow)
    assert torch.equal(got[2:3], expected.occlusion)
    assert torch.equal(got[3:4], expected.sigma)
    if bands is not None:
        assert (shape[0] * shape[1]) % selector._bands() == 0 and selector._bands() <= bands


def test_bands_follow_the_threads_torch_uses():
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert CandidateSelector(24, 35, "cpu", THRESHOLD)._bands() == 2
        assert CandidateSelector(23, 31, "cpu", THRESHOLD)._bands() == 1  # 713 = 23 * 31: no divisor 2
        torch.set_num_threads(1)
        assert CandidateSelector(24, 35, "cpu", THRESHOLD)._bands() == 1
    finally:
        torch.set_num_threads(threads)


def test_selector_reuses_its_buffers_across_frames():
    generator = torch.Generator().manual_seed(0)
    selector = CandidateSelector(H, W, "cpu", THRESHOLD)
    for _ in range(3):
        results = [_random(generator, 2.0) for _ in range(4)]
        pairs = [_random(generator, 2.0) for _ in range(4)]
        expected = _reference(results, pairs)
        got = as_pair_flow(selector.select([as_block(r) for r in results], pairs))
        assert torch.equal(got.flow, expected.flow) and torch.equal(got.sigma, expected.sigma)


def test_as_block_views_adjacent_fields_and_copies_others():
    block = torch.arange(4 * H * W, dtype=torch.float32).view(4, H, W)
    assert as_block(as_pair_flow(block)).data_ptr() == block.data_ptr()
    separate = PairFlow(block[:2].clone(), block[2:3].clone(), block[3:].clone())
    copied = as_block(separate)
    assert torch.equal(copied, block) and copied.data_ptr() != block.data_ptr()
