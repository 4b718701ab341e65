"""The MFT tracker against the official implementation's outputs, and its contract."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mft_oracle import OracleEstimator, OraclePairEstimator, decode_frame, encode_frame, oracle_pair
from mft_propagate import MFT, PairFlow
from mft_propagate.errors import UsageError
from mft_propagate.tracking.mft import STRATEGIES

VECTORS = sorted((Path(__file__).parents[1] / "data" / "mft_chain").glob("*.npz"))


def _load(path: Path) -> dict:
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def _frames(n: int, height: int, width: int) -> list[np.ndarray]:
    return [encode_frame(i, height, width) for i in range(n)]


def _deltas(vector: dict) -> tuple[float, ...]:
    return tuple(math.inf if d == -1 else int(d) for d in vector["deltas"])


def _track(vector: dict, estimator) -> dict[int, PairFlow]:
    tracker = MFT(estimator, deltas=_deltas(vector), occlusion_threshold=float(vector["occlusion_threshold"]))
    frames = _frames(int(vector["n_frames"]), int(vector["height"]), int(vector["width"]))
    return dict(tracker.track(frames, reference=int(vector["reference"])))


def _design_lefts(t: int, reference: int, deltas: tuple[float, ...]) -> list[int]:
    """The lefts of frame t as docs/DESIGN.md's step 1 states them, written out independently
    of tracking.schedule: inf first (the reference), then increasing finite deltas, left = t -
    s * delta, a left before the reference skipped, a left met again computed once."""
    s = 1 if t > reference else -1
    lefts: list[int] = []
    for delta in sorted(deltas, key=lambda d: (d != math.inf, d)):
        left = reference if delta == math.inf else t - s * int(delta)
        if (left - reference) * s >= 0 and left not in lefts:
            lefts.append(left)
    return lefts


def _assert_matches(vector: dict, results: dict[int, PairFlow]) -> None:
    """The README's tolerance: per frame >= 99% of pixels within 1e-4, median flow error < 1e-5."""
    for k, t in enumerate(vector["frames"].tolist()):
        got = results[t]
        flow_err = (got.flow.numpy() - vector["flow"][k]).__abs__().max(axis=0)
        occ_err = np.abs(got.occlusion.numpy() - vector["occlusion"][k])[0]
        sigma_err = (np.abs(got.sigma.numpy() - vector["sigma"][k]) / (1 + vector["sigma"][k]))[0]
        agree = (flow_err <= 1e-4) & (occ_err <= 1e-4) & (sigma_err <= 1e-4)
        assert agree.mean() >= 0.99, f"frame {t}: only {agree.mean():.3%} of pixels agree"
        assert np.median(flow_err) < 1e-5, f"frame {t}: median flow error {np.median(flow_err)}"


@pytest.fixture(params=VECTORS, ids=[p.stem for p in VECTORS])
def vector(request) -> dict:
    return _load(request.param)


def test_reproduces_official_outputs(vector):
    params = {k: float(vector[k]) for k in ("A", "D", "P")}
    results = _track(vector, OracleEstimator(**params))
    reference = int(vector["reference"])
    assert sorted(results) == sorted([reference, *vector["frames"].tolist()])
    identity = results[reference]
    assert not identity.flow.any() and not identity.occlusion.any() and not identity.sigma.any()
    _assert_matches(vector, results)


def test_pairs_path_matches_per_pair_path_and_batches_per_target(vector):
    params = {k: float(vector[k]) for k in ("A", "D", "P")}
    per_pair = _track(vector, OracleEstimator(**params))
    batched_estimator = OraclePairEstimator(**params)
    batched = _track(vector, batched_estimator)
    for t, result in per_pair.items():
        assert torch.equal(result.flow, batched[t].flow)
        assert torch.equal(result.occlusion, batched[t].occlusion)
        assert torch.equal(result.sigma, batched[t].sigma)
    n, reference = int(vector["n_frames"]), int(vector["reference"])
    order = [*range(reference + 1, n), *range(reference - 1, -1, -1)]  # docs/DESIGN.md's order
    expected = [(_design_lefts(t, reference, _deltas(vector)), t) for t in order]
    assert batched_estimator.batches == expected
    assert batched_estimator.resets == 1


def test_frames_come_in_schedule_order():
    tracker = MFT(OracleEstimator())
    order = [t for t, _ in tracker.track(_frames(7, 6, 8), reference=3)]
    assert order == [3, 4, 5, 6, 2, 1, 0]


class _CountingFrames:
    """A lazy shot that counts how often each frame is read."""

    def __init__(self, n: int, height: int, width: int) -> None:
        self.frames, self.reads = _frames(n, height, width), [0] * n

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> np.ndarray:
        self.reads[index] += 1
        return self.frames[index]


def test_a_lazy_shot_is_read_once_per_frame():
    frames = _CountingFrames(12, 4, 6)
    list(MFT(OracleEstimator()).track(frames, reference=5))
    assert frames.reads == [1] * 12


def test_direct_strategy_flows_every_frame_from_the_reference():
    estimator = OracleEstimator()
    frames = _frames(6, 5, 7)
    results = dict(MFT(estimator, deltas=STRATEGIES["direct"]).track(frames, reference=2))
    assert sorted(estimator.calls) == sorted((2, t) for t in (0, 1, 3, 4, 5))
    direct = oracle_pair(2, 5, 5, 7)
    expected = _chained_with_identity(direct)
    # sampling at the pixel centres themselves only rounds
    assert torch.allclose(results[5].flow, expected.flow, atol=1e-5)
    assert torch.allclose(results[5].occlusion, expected.occlusion, atol=1e-6)
    assert torch.allclose(results[5].sigma, expected.sigma, rtol=1e-6)


def _chained_with_identity(pair: PairFlow) -> PairFlow:
    """A pair estimate as MFT reports it from the reference: outside pixels occluded."""
    h, w = pair.height, pair.width
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    x, y = xs + pair.flow[0], ys + pair.flow[1]
    outside = (x < 0) | (x >= w) | (y < 0) | (y >= h)
    return PairFlow(pair.flow, torch.where(outside[None], 1.0, pair.occlusion), pair.sigma)


def test_chain_strategy_accumulates_consecutive_flows():
    estimator = _Recording(_Shift(0.25, 0.125))
    results = dict(MFT(estimator, deltas=STRATEGIES["chain"]).track(_frames(5, 6, 9), reference=0))
    assert estimator.calls == [(0, 1), (1, 2), (2, 3), (3, 4)]
    # four steps of (0.25, 0.125) px, each with sigma 0.5: the variances add up to 1
    assert torch.allclose(results[4].flow[:, :4, :7], torch.tensor([1.0, 0.5]).view(2, 1, 1).expand(2, 4, 7))
    assert torch.allclose(results[4].sigma[:, :4, :7], torch.ones(1, 4, 7))
    assert torch.allclose(results[2].sigma[:, :4, :7], torch.full((1, 4, 7), math.sqrt(0.5)))


def test_memory_holds_at_most_max_delta_plus_one_results():
    tracker = MFT(OracleEstimator(), deltas=(math.inf, 1, 2, 4))
    sizes = [len(tracker.stored_frames) for _ in tracker.track(_frames(14, 4, 5), reference=6)]
    assert max(sizes) == 5
    chain_only = MFT(OracleEstimator(), deltas=STRATEGIES["chain"])
    assert max(len(chain_only.stored_frames) for _ in chain_only.track(_frames(6, 4, 5), reference=0)) <= 2
    direct = MFT(OracleEstimator(), deltas=STRATEGIES["direct"])
    assert {tuple(direct.stored_frames) for _ in direct.track(_frames(6, 4, 5), reference=2)} <= {(2,), ()}


def test_closing_the_generator_releases_the_memory():
    tracker = MFT(OracleEstimator())
    results = tracker.track(_frames(10, 4, 5), reference=0)
    for _ in range(4):
        next(results)
    assert tracker.stored_frames == [0, 1, 2, 3]
    results.close()
    assert tracker.stored_frames == []


class _Shift:
    """Moves everything by (dx, dy) pixels per frame of gap (or per pair), fully visible, constant sigma."""

    def __init__(self, dx: float, dy: float, sigma: float = 0.5, per_frame: bool = True) -> None:
        self.dx, self.dy, self.sigma, self.per_frame = dx, dy, sigma, per_frame

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        h, w = source.shape[:2]
        gap = decode_frame(target) - decode_frame(source) if self.per_frame else 1
        flow = torch.empty(2, h, w)
        flow[0], flow[1] = self.dx * gap, self.dy * gap
        return PairFlow(flow, torch.zeros(1, h, w), torch.full((1, h, w), self.sigma))


class _Recording:
    """Wraps an estimator and records the frame indices of every pair it is asked for."""

    def __init__(self, estimator) -> None:
        self.estimator, self.calls = estimator, []

    def __call__(self, source: np.ndarray, target: np.ndarray) -> PairFlow:
        self.calls.append((decode_frame(source), decode_frame(target)))
        return self.estimator(source, target)


def test_pixels_leaving_the_image_are_occluded():
    results = dict(MFT(_Shift(1.5, 0.0)).track(_frames(3, 4, 6), reference=0))
    # after two frames the reference pixels moved 3 px right: columns 3..5 left the 6-px image
    assert torch.allclose(results[2].flow[0], torch.full((4, 6), 3.0))
    occlusion = results[2].occlusion[0]
    assert torch.equal(occlusion[:, 3:], torch.ones(4, 3))
    assert torch.equal(occlusion[:, :3], torch.zeros(4, 3))
    up = dict(MFT(_Shift(0.0, -0.25)).track(_frames(2, 4, 6), reference=0))
    assert torch.equal(up[1].occlusion[0, 0], torch.ones(6)) and not up[1].occlusion[0, 1:].any()


def test_content_panning_out_of_the_frame_leaves_it_with_border_padding():
    # 0.3 px right per frame through gaps of 1 only: with zero padding the last column's chain
    # reads ever fainter flow past x = W - 1 and creeps towards the border without crossing it
    # (still "visible" after 20 frames); with border padding it moves on and leaves.
    frames = _frames(21, 3, 8)
    zeros = dict(MFT(_Shift(0.3, 0.0), deltas=(1,)).track(frames, reference=0))
    border = dict(MFT(_Shift(0.3, 0.0), deltas=(1,), padding="border").track(frames, reference=0))
    assert zeros[20].occlusion[0, :, -1].max() == 0
    assert 7.0 < float(zeros[20].flow[0, 0, -1]) + 7 < 8.0
    assert torch.equal(border[20].occlusion[0, :, -1], torch.ones(3))
    assert torch.allclose(border[20].flow[0, :, -1], torch.full((3,), 6.0), atol=1e-4)
    # the pixels that stay between the pixel centres move the same with either padding
    assert torch.equal(border[20].flow[:, :, :1], zeros[20].flow[:, :, :1])


def test_ties_go_to_the_first_candidate():
    # 0.5 px per pair whatever the gap, sigma 0: every candidate ties, so the direct one (first)
    # wins everywhere and frame 3 is 0.5 px away, not a chain of 1.0 or more
    results = dict(MFT(_Shift(0.5, 0.0, sigma=0.0, per_frame=False)).track(_frames(4, 3, 8), reference=0))
    assert torch.equal(results[3].flow[0], torch.full((3, 8), 0.5))


def test_occluded_candidates_never_win():
    # the direct estimate says "occluded" (0.5 > 0.02) everywhere: the chain through frame 1 wins
    class DirectHidden(_Shift):
        def __call__(self, source, target):
            pair = super().__call__(source, target)
            if decode_frame(source) == 0 and decode_frame(target) == 2:
                pair.occlusion.fill_(0.5)
                pair.sigma.fill_(0.0)
            return pair

    results = dict(MFT(DirectHidden(0.25, 0.0)).track(_frames(3, 3, 8), reference=0))
    assert torch.allclose(results[2].sigma[0, :, :7], torch.full((3, 7), math.sqrt(0.5)))
    assert results[2].occlusion[0, :, :7].max() == 0


def test_bad_input_is_a_usage_error():
    tracker = MFT(OracleEstimator())
    with pytest.raises(UsageError, match="reference frame 5"):
        list(tracker.track(_frames(3, 4, 4), reference=5))
    frames = _frames(3, 4, 4)
    frames[2] = encode_frame(2, 5, 4)
    with pytest.raises(UsageError, match="frame 2 is 4x5"):
        list(tracker.track(frames, reference=0))
    with pytest.raises(UsageError, match="no frames"):
        list(tracker.track([], reference=0))
    with pytest.raises(UsageError, match="delta"):
        MFT(OracleEstimator(), deltas=(0, 1))
    with pytest.raises(UsageError, match="delta"):
        MFT(OracleEstimator(), deltas=(math.inf, 1.5))


class _Drifting:
    """Every pair is 0.5 px too far to the right; refine() returns the exact flow from the
    reference (frame value t: t px right of the reference) and records its calls."""

    def __init__(self):
        self.refined = []

    def __call__(self, source, target):
        h, w = source.shape[:2]
        d = float(target[0, 0, 0]) - float(source[0, 0, 0])
        flow = torch.zeros(2, h, w)
        flow[0] = d + 0.5
        return PairFlow(flow, torch.zeros(1, h, w), torch.full((1, h, w), 1.0))

    def refine(self, reference, target, result):
        self.refined.append((reference[0], target[0]))
        h, w = result.flow.shape[-2:]
        flow = torch.zeros(2, h, w)
        flow[0] = float(target[1][0, 0, 0]) - float(reference[1][0, 0, 0])
        return PairFlow(flow, torch.zeros(1, h, w), torch.full((1, h, w), 0.1))


def test_refinement_competes_as_a_candidate_and_stops_the_drift():
    frames = [np.full((6, 40, 3), t, np.uint8) for t in range(5)]
    plain = dict(MFT(_Drifting(), occlusion_threshold=0.5).track(frames, reference=0))
    estimator = _Drifting()
    refined = dict(MFT(estimator, occlusion_threshold=0.5, refine=True).track(frames, reference=0))
    assert estimator.refined == [(0, t) for t in range(1, 5)]
    assert float(plain[4].flow[0, 0, 0]) == pytest.approx(4.5)  # the drifting pair's own error
    for t in range(1, 5):
        assert float(refined[t].flow[0, 0, 0]) == pytest.approx(t)
        assert float(refined[t].sigma[0, 0, 0]) == pytest.approx(0.1)


def test_refine_false_never_calls_refine():
    estimator = _Drifting()
    list(MFT(estimator, occlusion_threshold=0.5).track([np.full((6, 40, 3), t, np.uint8) for t in range(3)], reference=0))
    assert estimator.refined == []
