"""Each ensemble strategy's per-pixel rule on constructed results."""
import pytest
import torch

from mft_propagate.tracking.ensemble import Ensemble, combine
from mft_propagate.types import PairFlow

B_THRESHOLD = 0.95


def _constant(flow_x: float, occlusion: torch.Tensor, sigma: float) -> PairFlow:
    h, w = occlusion.shape[-2:]
    flow = torch.zeros(2, h, w)
    flow[0] = flow_x
    return PairFlow(flow, occlusion.reshape(1, h, w).float(), torch.full((1, h, w), sigma))


@pytest.fixture
def pair():
    # A: flow 1, occlusion alternates 0 / 1 by column; B: flow 5, occlusion by row: 0.5 (visible
    # for B), 0.99 (hidden for B).
    occ_a = torch.tensor([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    occ_b = torch.tensor([[0.5, 0.5, 0.5], [0.99, 0.99, 0.99]])
    return _constant(1.0, occ_a, 0.1), _constant(5.0, occ_b, 2.0)


def test_a_takes_everything_from_a(pair):
    a, b = pair
    out = combine(a, b, B_THRESHOLD, "a")
    assert torch.equal(out.flow, a.flow) and torch.equal(out.occlusion, a.occlusion) and torch.equal(out.sigma, a.sigma)
    assert out.position_source.sum() == 0


def test_b_takes_everything_from_b(pair):
    a, b = pair
    out = combine(a, b, B_THRESHOLD, "b")
    assert torch.equal(out.flow, b.flow) and torch.equal(out.occlusion, b.occlusion) and torch.equal(out.sigma, b.sigma)
    assert out.position_source.min() == 1


def test_position_b_keeps_a_occlusion(pair):
    a, b = pair
    out = combine(a, b, B_THRESHOLD, "position-b")
    assert torch.equal(out.flow, b.flow) and torch.equal(out.sigma, b.sigma)
    assert torch.equal(out.occlusion, a.occlusion)


def test_selective_uses_b_only_where_b_sees_the_pixel_and_is_more_certain():
    # A: flow 1, sigma 0.5 in column 0, 3.0 in columns 1 and 2; B: flow 5, sigma 2.0, visible in
    # row 0 only. B wins where it is visible and its sigma is below A's: row 0, columns 1 and 2.
    a = _constant(1.0, torch.zeros(2, 3), 3.0)
    a.sigma[..., 0] = 0.5
    b = _constant(5.0, torch.tensor([[0.5, 0.5, 0.5], [0.99, 0.99, 0.99]]), 2.0)
    out = combine(a, b, B_THRESHOLD, "selective")
    expected = torch.tensor([[0.0, 1, 1], [0, 0, 0]])
    assert torch.equal(out.position_source[0], expected)
    assert torch.equal(out.flow[0], 1.0 + 4.0 * expected) and torch.equal(out.flow[1], torch.zeros(2, 3))
    assert torch.equal(out.sigma[0], torch.where(expected > 0, 2.0, a.sigma[0]))
    assert torch.equal(out.occlusion, a.occlusion)


def test_selective_takes_a_certain_dense_match_wherever_it_is_visible(pair):
    # A dense matcher's certain chain has sigma 0 (the paper's MFT-RoMa): the paper's rule.
    a, b = pair
    b.sigma.zero_()
    out = combine(a, b, B_THRESHOLD, "selective")
    assert torch.equal(out.position_source[0], torch.tensor([[1.0, 1, 1], [0, 0, 0]]))


def test_selective_ties_go_to_a():
    a = _constant(1.0, torch.zeros(1, 2), 2.0)
    b = _constant(5.0, torch.zeros(1, 2), 2.0)
    assert combine(a, b, B_THRESHOLD, "selective").flow[0].max() == 1.0


def test_selective_threshold_is_inclusive_of_visible():
    a = _constant(1.0, torch.zeros(1, 2), 0.1)
    b = _constant(5.0, torch.tensor([[B_THRESHOLD, B_THRESHOLD + 1e-3]]), 0.0)
    out = combine(a, b, B_THRESHOLD, "selective")
    assert out.flow[0, 0].tolist() == [5.0, 1.0]


class _Replay:
    def __init__(self, results, threshold):
        self.results, self.occlusion_threshold = results, threshold

    def track(self, frames, reference):
        yield from self.results


def test_ensemble_runs_in_lockstep(pair):
    a, b = pair
    ensemble = Ensemble(_Replay([(0, a), (1, a)], 0.02), _Replay([(0, b), (1, b)], B_THRESHOLD))
    out = list(ensemble.track([None, None], 0))
    assert [i for i, _ in out] == [0, 1]
    assert ensemble.occlusion_threshold == 0.02
    with pytest.raises(RuntimeError):
        list(Ensemble(_Replay([(0, a), (1, a)], 0.02), _Replay([(0, b), (2, b)], B_THRESHOLD)).track([], 0))


def test_unknown_strategy_is_rejected(pair):
    with pytest.raises(ValueError):
        combine(*pair, B_THRESHOLD, "average")
