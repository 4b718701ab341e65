"""DKM as an MFT estimator: settings, weights lookup, PairFlow outputs, pairs() and the cache,
and out-of-memory errors; synthetic weights at a tiny working resolution."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mft_propagate.errors import UsageError
from mft_propagate.estimators.dkm import OCCLUSION_THRESHOLD
from mft_propagate.estimators.dkm.checkpoint import dkm_from_state_dict
from mft_propagate.estimators.dense_matching.memory import out_of_memory_as_usage_error
from mft_propagate.estimators.dkm.estimator import DKMEstimator, out_of_memory_advice
from mft_propagate.estimators.dkm.settings import DKMSettings
from mft_propagate.estimators.settings import parse_settings
from mft_propagate.estimators.registry import EstimatorOptions, build_estimator, occlusion_threshold
from synthetic_weights import load_schema, synthetic_state_dict

SCHEMA = Path(__file__).resolve().parents[1] / "data" / "dkm" / "dkmv3_outdoor_schema.json"
TINY = {"coarse_resolution": "64x64", "upsample_resolution": "128x96"}


# Network tests run on one intra-op thread (see tests/conftest.py).
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def state_dict() -> dict[str, torch.Tensor]:
    return synthetic_state_dict(load_schema(SCHEMA))


@pytest.fixture(scope="module")
def estimator(state_dict) -> DKMEstimator:
    settings = parse_dkm({**TINY, "max_batch": 2, "cache_size": 3})
    return DKMEstimator(dkm_from_state_dict(state_dict), torch.device("cpu"), settings=settings)


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    """Four 40 x 56 frames of a smooth texture moving right by 2 px per frame."""
    ys, xs = np.mgrid[0:40, 0:80].astype(np.float32)
    texture = np.stack([np.sin(xs / 3.0) + np.cos(ys / 4.0), np.sin((xs + ys) / 5.0), np.cos(xs / 7.0 - ys / 2.5)], axis=-1)
    texture = ((texture - texture.min()) / np.ptp(texture) * 255).astype(np.uint8)
    return [np.ascontiguousarray(texture[:, 20 - 2 * i:76 - 2 * i]) for i in range(4)]


def test_registered_with_the_papers_occlusion_threshold():
    assert OCCLUSION_THRESHOLD == 0.95
    assert occlusion_threshold("dkm") == 0.95


def parse_dkm(extra: dict) -> DKMSettings:
    return parse_settings(DKMSettings, extra, "dkm")


def test_settings_defaults_are_dkmv3_outdoor():
    settings = parse_dkm({})
    assert settings.coarse_resolution == (540, 720)
    assert settings.upsample_resolution == (864, 1152)
    assert settings.theta_rho == 0.5


def test_settings_parse_resolutions():
    settings = parse_dkm({"coarse_resolution": "512x384", "upsample_resolution": "none", "theta_rho": 0.8})
    assert settings.coarse_resolution == (384, 512) and settings.upsample_resolution is None
    assert settings.theta_rho == 0.8
    assert parse_dkm({"coarse_resolution": 96, "upsample_resolution": "256x192"}).upsample_resolution == (192, 256)


def test_a_setting_dkm_does_not_have_is_a_usage_error():
    with pytest.raises(UsageError, match="no setting 'pair_batch'"):
        parse_dkm({"pair_batch": 3})


@pytest.mark.parametrize(
    "extra",
    [
        {"coarse_resolution": "540 by 720"},
        {"coarse_resolution": "720x16"},
        {"coarse_resolution": (540, 720)},  # sizes are written, not given as tuples
        {"upsample_resolution": "600x400"},  # below the default coarse 720x540
        {"theta_rho": 1.5},
        {"max_batch": 0},
        {"cache_size": "many"},
    ],
)
def test_bad_settings_are_usage_errors(extra):
    with pytest.raises(UsageError) as info:
        parse_dkm(extra)
    assert next(iter(extra)) in str(info.value)


def test_missing_weights_are_a_usage_error_before_any_frame(tmp_path, monkeypatch):
    monkeypatch.setenv("MFT_PROPAGATE_WEIGHTS", str(tmp_path / "env"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    with pytest.raises(UsageError) as info:
        build_estimator("dkm", EstimatorOptions(device="cpu", weights_dir=tmp_path / "weights"))
    assert "DKMv3_outdoor.pth" in str(info.value)


def test_weights_file_of_another_layout_is_a_usage_error(tmp_path):
    path = tmp_path / "other.pth"
    torch.save({"conv.weight": torch.zeros(3, 3)}, path)
    with pytest.raises(UsageError) as info:
        build_estimator("dkm", EstimatorOptions(device="cpu", extra={"weights_file": str(path)}))
    assert str(path) in str(info.value)


def test_build_from_an_explicit_weights_file(tmp_path, state_dict, frames):
    path = tmp_path / "DKMv3_outdoor.pth"
    torch.save(state_dict, path)
    built = build_estimator("dkm", EstimatorOptions(device="cpu", extra={**TINY, "weights_file": str(path), "upsample_resolution": None}))
    assert isinstance(built, DKMEstimator) and built.settings.upsample_resolution is None
    result = built(frames[0], frames[1])
    assert result.flow.shape == (2, 40, 56)


def test_call_gives_a_pair_flow_with_the_papers_rule(estimator, frames):
    result = estimator(frames[0], frames[1])
    assert result.flow.shape == (2, 40, 56) and result.flow.dtype == torch.float32
    assert result.occlusion.shape == (1, 40, 56) and result.sigma.shape == (1, 40, 56)
    assert torch.isfinite(result.flow).all()
    assert ((result.occlusion >= 0) & (result.occlusion <= 1)).all()
    certain = (1 - result.occlusion) > estimator.settings.theta_rho
    assert torch.equal(result.sigma == 0, certain)
    assert torch.allclose(result.sigma[~certain], torch.tensor(math.sqrt(1000.0)))


def test_pairs_equal_separate_calls(estimator, frames):
    estimator.reset()
    sources = [(0, frames[0]), (1, frames[1]), (2, frames[2])]
    batched = estimator.pairs(sources, (3, frames[3]))
    assert len(batched) == 3
    for (_, image), result in zip(sources, batched):
        single = estimator(image, frames[3])
        for name in ("flow", "occlusion", "sigma"):
            assert torch.allclose(getattr(result, name), getattr(single, name), atol=1e-4), name


def test_cache_is_bounded_reused_and_reset(estimator, frames):
    estimator.reset()
    first = estimator.pairs([(0, frames[0]), (1, frames[1]), (2, frames[2])], (3, frames[3]))
    assert len(estimator._cache) == estimator.settings.cache_size
    again = estimator.pairs([(2, frames[2])], (3, frames[3]))
    assert torch.equal(again[0].flow, first[2].flow)
    estimator.reset()
    assert len(estimator._cache) == 0
    assert estimator.pairs([], (3, frames[3])) == []


def test_reduced_precision_keeps_float32_outputs(estimator, frames):
    # bf16 autocast on the CPU walks the GPU's fp16 / bf16 path: the GP solve and the warps stay
    # float32, so the flow stays close to the float32 one
    half = DKMEstimator(estimator.model, torch.device("cpu"), torch.bfloat16, estimator.settings)
    reduced, full = half(frames[0], frames[1]), estimator(frames[0], frames[1])
    assert reduced.flow.dtype == reduced.occlusion.dtype == reduced.sigma.dtype == torch.float32
    assert torch.isfinite(reduced.flow).all()
    assert float((reduced.flow - full.flow).abs().median()) < 0.5


def test_frames_of_different_sizes_are_refused(estimator, frames):
    with pytest.raises(ValueError):
        estimator(frames[0], frames[1][:, :50])


def test_running_out_of_cpu_memory_is_a_usage_error():
    settings = DKMSettings()
    with pytest.raises(UsageError) as info:
        with out_of_memory_as_usage_error(out_of_memory_advice(torch.device("cpu"), settings)):
            torch.empty(1 << 60, dtype=torch.uint8)
    message = str(info.value)
    assert "720x540" in message and "coarse_resolution" in message


def test_running_out_of_gpu_memory_is_a_usage_error():
    with pytest.raises(UsageError) as info:
        with out_of_memory_as_usage_error(out_of_memory_advice(torch.device("cuda"), DKMSettings())):
            raise torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 2.00 GiB")
    assert "cuda memory" in str(info.value)


def test_other_runtime_errors_stay_tracebacks():
    with pytest.raises(RuntimeError, match="shape mismatch"):
        with out_of_memory_as_usage_error(out_of_memory_advice(torch.device("cpu"), DKMSettings())):
            raise RuntimeError("shape mismatch")
