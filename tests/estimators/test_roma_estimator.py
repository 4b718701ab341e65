"""The RoMa MFT adapter: settings, weights, warp -> PairFlow, caching and pair batching.

Runs the real network with the recipe's synthetic weights at a tiny working resolution
(coarse 28 x 28, upsample 56 x 56).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mft_propagate.errors import UsageError
from mft_propagate.types import PairFlow
from mft_propagate.estimators.registry import EstimatorOptions, build_estimator, occlusion_threshold
from mft_propagate.estimators.roma import build
from mft_propagate.estimators.roma.estimator import RoMaEstimator, out_of_memory_advice, pair_flow
from mft_propagate.estimators.roma.settings import RoMaSettings
from mft_propagate.estimators.dense_matching.memory import is_out_of_memory, out_of_memory_as_usage_error
from mft_propagate.coordinates import normalised_grid
from mft_propagate.estimators.roma.model import MatchResult, RoMa
from test_roma_model import synthetic_roma  # the session's one synthetic RoMa

TINY = RoMaSettings(coarse_resolution=(28, 28), upsample_resolution=(56, 56))


@pytest.fixture
def model() -> RoMa:
    return synthetic_roma()


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    """Five 40 x 60 frames of a textured pattern drifting right by 2 px per frame."""
    ys, xs = np.mgrid[0:40, 0:90].astype(np.float32)
    texture = np.stack([np.sin(xs / 3.0 + k) * np.cos(ys / 4.0 - k) for k in range(3)], axis=-1)
    texture = ((texture + 1) * 127.5).astype(np.uint8)
    return [np.ascontiguousarray(texture[:, 20 - 2 * t : 80 - 2 * t]) for t in range(5)]


def _match(h: int, w: int, to_b, certainty: float) -> MatchResult:
    a = normalised_grid(h, w).permute(1, 2, 0)
    return MatchResult(torch.cat((a, to_b(a)), dim=-1)[None], torch.full((1, h, w), certainty))


def test_identity_warp_is_zero_flow_on_the_source_grid():
    flow = pair_flow(_match(8, 8, lambda a: a, 0.9), 0, (30, 45), (30, 45), theta_rho=0.5)
    assert flow.flow.shape == (2, 30, 45) and flow.occlusion.shape == flow.sigma.shape == (1, 30, 45)
    assert torch.allclose(flow.flow, torch.zeros_like(flow.flow), atol=1e-5)


def test_a_known_shift_comes_out_in_source_pixels():
    h, w = 24, 36
    shift = torch.tensor([4.0 * 2 / w, -2.0 * 2 / h])  # +4 px in x, -2 px in y
    flow = pair_flow(_match(14, 14, lambda a: a + shift, 0.9), 0, (h, w), (h, w), theta_rho=0.5)
    assert torch.allclose(flow.flow[0], torch.full((h, w), 4.0), atol=1e-4)
    assert torch.allclose(flow.flow[1], torch.full((h, w), -2.0), atol=1e-4)


def test_occlusion_is_one_minus_certainty_and_sigma_is_thresholded():
    big = math.sqrt(1000.0)
    for rho, sigma in ((0.9, 0.0), (0.51, 0.0), (0.3, big), (0.04, big)):
        out = pair_flow(_match(4, 4, lambda a: a, rho), 0, (8, 8), (8, 8), theta_rho=0.5)
        assert torch.allclose(out.occlusion, torch.full((1, 8, 8), 1 - rho))
        assert torch.allclose(out.sigma, torch.full((1, 8, 8), sigma))
    lenient = pair_flow(_match(4, 4, lambda a: a, 0.3), 0, (8, 8), (8, 8), theta_rho=0.05)
    assert torch.allclose(lenient.sigma, torch.zeros((1, 8, 8)))


@pytest.fixture(scope="module")
def single(frames) -> PairFlow:
    """estimator(frames[0], frames[4]) at the tiny resolution, computed once."""
    return RoMaEstimator(synthetic_roma(), TINY, torch.device("cpu"))(frames[0], frames[4])


def test_call_gives_a_pair_flow_on_the_source_grid(single):
    assert single.flow.shape == (2, 40, 60) and single.flow.dtype == torch.float32
    assert single.occlusion.shape == single.sigma.shape == (1, 40, 60)
    assert torch.isfinite(single.flow).all()
    assert ((single.occlusion >= 0) & (single.occlusion <= 1)).all()
    certain = 1 - single.occlusion > TINY.theta_rho
    assert torch.equal(single.sigma == 0, certain)
    assert torch.allclose(single.sigma[~certain], torch.full_like(single.sigma[~certain], math.sqrt(1000.0)))


def test_pairs_equal_single_calls_and_reuse_cached_frames(model, frames, single):
    estimator = RoMaEstimator(model, RoMaSettings(coarse_resolution=(28, 28), upsample_resolution=(56, 56), max_batch=2), torch.device("cpu"))
    batched = estimator.pairs([(0, frames[0]), (2, frames[2]), (3, frames[3])], (4, frames[4]))  # batches of 2 and 1
    assert len(batched) == 3
    for got, expected in zip(batched, (single, estimator(frames[2], frames[4]), estimator(frames[3], frames[4]))):
        for name in ("flow", "occlusion", "sigma"):
            assert torch.allclose(getattr(got, name), getattr(expected, name), atol=1e-4), name
    cached = estimator._cache.get(0)
    estimator.pairs([(0, frames[0])], (4, frames[4]))
    assert estimator._cache.get(0) is cached
    estimator.reset()
    assert len(estimator._cache) == 0


def test_coarse_only_lru_cache_keeps_the_most_recent_frames(model, frames):
    settings = RoMaSettings(coarse_resolution=(28, 42), upsample_resolution=None, cache_size=2)
    estimator = RoMaEstimator(model, settings, torch.device("cpu"))
    estimator.pairs([(0, frames[0])], (1, frames[1]))
    (out,) = estimator.pairs([(0, frames[0])], (2, frames[2]))  # 0 is used again, so 1 goes
    assert sorted(estimator._cache.keys()) == [0, 2]
    assert out.flow.shape == (2, 40, 60)
    assert estimator._cache.get(0).fine is None and estimator._cache.get(0).coarse[1].shape[-2:] == (28, 42)


def test_settings_reject_sizes_dino_cannot_take():
    with pytest.raises(UsageError, match="multiples of 14"):
        RoMaSettings(coarse_resolution=(100, 100))
    with pytest.raises(UsageError, match="theta_rho"):
        RoMaSettings(theta_rho=2.0)


def test_out_of_memory_becomes_a_usage_error_suggesting_a_lower_resolution():
    with pytest.raises(UsageError, match="lower resolution"):
        with out_of_memory_as_usage_error(out_of_memory_advice(TINY, torch.device("cpu"))):
            raise RuntimeError("[enforce fail at alloc_cpu.cpp:118] . DefaultCPUAllocator: not enough memory: you tried to allocate 9 GB.")
    with pytest.raises(UsageError, match="coarse 28x28 and upsample 56x56"):
        with out_of_memory_as_usage_error(out_of_memory_advice(TINY, torch.device("cuda"))):
            raise torch.cuda.OutOfMemoryError("CUDA out of memory. Tried to allocate 2.00 GiB")
    with pytest.raises(RuntimeError, match="shape mismatch"):
        with out_of_memory_as_usage_error(out_of_memory_advice(TINY, torch.device("cpu"))):
            raise RuntimeError("shape mismatch")
    assert not is_out_of_memory(ValueError("out of memory"))


def test_the_registry_knows_roma_and_its_threshold():
    assert occlusion_threshold("roma") == 0.95


def test_missing_weights_are_a_usage_error_before_any_frame(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("MFT_PROPAGATE_WEIGHTS", raising=False)
    with pytest.raises(UsageError, match="roma_outdoor.pth"):
        build_estimator("roma", EstimatorOptions(device="cpu", weights_dir=tmp_path))
    files = {"roma_outdoor.pth": tmp_path / "nope.pth", "dinov2_vitl14_pretrain.pth": tmp_path / "nope2.pth"}
    with pytest.raises(UsageError, match="nope.pth does not exist"):
        build(EstimatorOptions(device="cpu", extra={"weights_files": files}))


def test_files_with_another_layout_are_a_usage_error(tmp_path):
    files = {}
    for name in ("roma_outdoor.pth", "dinov2_vitl14_pretrain.pth"):
        files[name] = tmp_path / name
        torch.save({"conv.weight": torch.zeros(1)}, files[name])
    with pytest.raises(UsageError, match=r"tensor layout of roma_outdoor.pth \(encoder.cnn.layers.0.weight is missing\)"):
        build(EstimatorOptions(device="cpu", extra={"weights_files": files}))
    (tmp_path / "broken.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(UsageError, match="broken.pth cannot be read"):
        build(EstimatorOptions(device="cpu", extra={"weights_files": {**files, "roma_outdoor.pth": tmp_path / "broken.pth"}}))


def test_bad_settings_are_a_usage_error_before_loading(tmp_path):
    with pytest.raises(UsageError, match="coarse_resolution"):
        build(EstimatorOptions(device="cpu", weights_dir=tmp_path, extra={"coarse_resolution": "big"}))


@pytest.mark.slow
def test_build_loads_published_files_and_tracks(model, frames, tmp_path):
    torch.save(model.matcher.state_dict(), tmp_path / "roma_outdoor.pth")
    torch.save(model.dinov2.state_dict(), tmp_path / "dinov2_vitl14_pretrain.pth")
    options = EstimatorOptions(device="cpu", weights_dir=tmp_path, extra={"coarse_resolution": 28, "upsample_resolution": 56})
    estimator = build(options)
    got = estimator.pairs([(0, frames[0])], (1, frames[1]))[0]
    expected = RoMaEstimator(model, TINY, torch.device("cpu"))(frames[0], frames[1])
    assert torch.allclose(got.flow, expected.flow, atol=1e-4)
