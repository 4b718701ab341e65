"""RAFT as an MFT estimator: the published pre/post-processing, per-frame caching, batching."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from synthetic_weights import synthetic_state_dict

from mft_propagate.errors import UsageError
from mft_propagate.estimators.raft import OCCLUSION_THRESHOLD, build
from mft_propagate.estimators.raft.adapter import Padding, RaftEstimator
from mft_propagate.estimators.raft.settings import RaftSettings
from mft_propagate.estimators.raft.checkpoint import CHECKPOINT
from mft_propagate.estimators.registry import EstimatorOptions, build_estimator, occlusion_threshold
from mft_propagate.types import PairFlow
from mft_propagate.weights import schema_of

VECTORS = sorted((Path(__file__).parents[1] / "data" / "raft_mft").glob("raft_mft_*.npz"))


# Network tests run on one intra-op thread (see tests/conftest.py).
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def weights_dir(tmp_path_factory) -> Path:
    """A folder holding synthetic weights under the published file name (with `module.` keys)."""
    folder = tmp_path_factory.mktemp("weights")
    torch.save(synthetic_state_dict(schema_of(CHECKPOINT)), folder / CHECKPOINT)
    return folder


@pytest.fixture
def no_other_weights(tmp_path, monkeypatch) -> None:
    """Lookup sees neither the user's $MFT_PROPAGATE_WEIGHTS nor their ~/.cache."""
    monkeypatch.delenv("MFT_PROPAGATE_WEIGHTS", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))


@pytest.fixture(scope="module")
def estimator(weights_dir) -> RaftEstimator:
    return build(EstimatorOptions(device="cpu", weights_dir=weights_dir))


@pytest.fixture(scope="module")
def clip() -> list[np.ndarray]:
    """Five 72x100 frames (width not a multiple of 8) cut from the vectors' images, sliding."""
    data = np.load(VECTORS[0])
    a, b = data["image1_rgb"], data["image2_rgb"]
    return [a[8:80, 10:110], b[8:80, 14:114], a[12:84, 18:118], b[16:88, 20:120], a[20:92, 26:126]]


def assert_same(a: PairFlow, b: PairFlow) -> None:
    """Equal within the vectors' tolerances: flow 1e-3 px, occlusion 1e-4, log-variance 1e-3."""
    torch.testing.assert_close(a.flow, b.flow, atol=1e-3, rtol=0)
    torch.testing.assert_close(a.occlusion, b.occlusion, atol=1e-4, rtol=0)
    finite = torch.isfinite(a.sigma) & torch.isfinite(b.sigma) & (a.sigma > 1e-17) & (b.sigma > 1e-17)
    assert finite.float().mean() > 0.5
    torch.testing.assert_close(2 * torch.log(a.sigma[finite]), 2 * torch.log(b.sigma[finite]), atol=1e-3, rtol=0)


def test_occlusion_threshold_is_the_papers():
    assert OCCLUSION_THRESHOLD == 0.02
    assert occlusion_threshold("raft") == 0.02


def test_padding_splits_evenly_and_replicates():
    padding = Padding(133, 178)
    assert padding.pads == (3, 3, 1, 2)
    x = torch.arange(133 * 178, dtype=torch.float32).reshape(1, 1, 133, 178)
    padded = padding.pad(x)
    assert padded.shape[-2:] == (136, 184)
    assert torch.equal(padded[..., 0, 3:-3], x[..., 0, :]) and torch.equal(padded[..., -1, 3:-3], x[..., -1, :])
    assert torch.equal(padding.unpad(padded), x)


@pytest.mark.parametrize("vector", VECTORS, ids=[v.stem for v in VECTORS])
def test_estimator_matches_the_official_outputs(estimator, vector):
    data = np.load(vector)
    result = estimator(data["image1_rgb"], data["image2_rgb"])
    h, w = data["image1_rgb"].shape[:2]
    for tensor, channels in ((result.flow, 2), (result.occlusion, 1), (result.sigma, 1)):
        assert tensor.shape == (channels, h, w) and tensor.dtype == torch.float32 and tensor.device.type == "cpu"
    np.testing.assert_allclose(result.flow.numpy(), data["flow"], atol=1e-3, rtol=0)
    np.testing.assert_allclose(result.occlusion.numpy(), data["occlusion"], atol=1e-4, rtol=0)
    # Where exp(log-variance) is a normal float32 (not inf, not subnormal), sigma keeps its bits.
    finite = np.isfinite(data["sigma"]) & (data["uncertainty"] > -80)
    np.testing.assert_allclose(2 * np.log(result.sigma.numpy()[finite]), data["uncertainty"][finite], atol=1e-3, rtol=0)
    assert np.array_equal(np.isinf(result.sigma.numpy()), np.isinf(data["sigma"]))


def test_pairs_equal_uncached_pairs_across_batches(estimator, clip):
    cached = RaftEstimator(estimator.model, estimator.device, settings=RaftSettings(max_batch=2))
    sources = [(0, clip[0]), (2, clip[2]), (1, clip[1])]
    results = cached.pairs(sources, (3, clip[3]))
    assert len(results) == 3
    for (_, image), result in zip(sources, results):
        assert_same(result, estimator(image, clip[3]))


def test_each_frame_is_encoded_once(estimator, clip):
    cached = RaftEstimator(estimator.model, estimator.device, settings=RaftSettings(iterations=1))
    calls = {"fnet": 0, "cnet": 0}
    hooks = [getattr(cached.model, name).register_forward_hook(lambda *_, n=name: calls.__setitem__(n, calls[n] + 1)) for name in calls]
    try:
        cached.pairs([(0, clip[0])], (1, clip[1]))
        cached.pairs([(0, clip[0]), (1, clip[1])], (2, clip[2]))
        cached.pairs([(0, clip[0]), (2, clip[2]), (1, clip[1])], (3, clip[3]))
        assert calls == {"fnet": 4, "cnet": 3}
        cached.reset()
        cached.pairs([(0, clip[0])], (1, clip[1]))
        assert calls == {"fnet": 6, "cnet": 4}
    finally:
        for hook in hooks:
            hook.remove()


def test_the_cache_is_bounded_and_forgets_the_least_recent(estimator, clip):
    cached = RaftEstimator(estimator.model, estimator.device, settings=RaftSettings(iterations=1, cache_size=2))
    cached.pairs([(0, clip[0])], (1, clip[1]))
    cached.pairs([(0, clip[0])], (2, clip[2]))  # frame 0 used again: frame 1 is the oldest
    assert cached._features.keys() == [2, 0]
    cached.pairs([(3, clip[3])], (4, clip[4]))
    assert cached._features.keys() == [4, 3] and cached._contexts.keys() == [0, 3]


def test_frames_too_small_for_the_pyramid_are_a_usage_error(estimator):
    tiny = np.zeros((56, 96, 3), np.uint8)
    with pytest.raises(UsageError, match="96x56"):
        estimator(tiny, tiny)
    smallest = np.zeros((57, 57, 3), np.uint8)
    assert torch.isfinite(estimator(smallest, smallest).flow).all()


def test_build_finds_the_published_name_in_the_weights_folder(weights_dir, no_other_weights):
    assert isinstance(build_estimator("raft", EstimatorOptions(device="cpu", weights_dir=weights_dir)), RaftEstimator)


def test_build_finds_weights_through_the_environment(weights_dir, no_other_weights, monkeypatch):
    monkeypatch.setenv("MFT_PROPAGATE_WEIGHTS", str(weights_dir))
    assert isinstance(build(EstimatorOptions(device="cpu")), RaftEstimator)


def test_build_takes_an_explicit_weights_file(weights_dir, tmp_path, no_other_weights):
    renamed = tmp_path / "synthetic.pth"
    renamed.write_bytes((weights_dir / CHECKPOINT).read_bytes())
    estimator = build(EstimatorOptions(device="cpu", weights_dir=tmp_path / "empty", extra={"weights_file": str(renamed), "max_batch": 3}))
    assert estimator.settings.max_batch == 3


def test_missing_weights_name_the_file_and_where_it_is_published(tmp_path, no_other_weights):
    with pytest.raises(UsageError) as error:
        build(EstimatorOptions(device="cpu", weights_dir=tmp_path))
    message = str(error.value)
    assert CHECKPOINT in message and "https://github.com/serycjon/MFT" in message and str(tmp_path) in message


def test_a_missing_explicit_weights_file_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="nothere.pth"):
        build(EstimatorOptions(device="cpu", extra={"weights_file": str(tmp_path / "nothere.pth")}))


def test_a_file_of_another_layout_is_a_usage_error(tmp_path):
    other = tmp_path / CHECKPOINT
    torch.save({"module.fnet.conv1.weight": torch.zeros(64, 3, 3, 3)}, other)
    with pytest.raises(UsageError, match="published layout"):
        build(EstimatorOptions(device="cpu", weights_dir=tmp_path))


def test_a_file_that_is_not_a_checkpoint_is_a_usage_error(tmp_path):
    (tmp_path / CHECKPOINT).write_bytes(b"<html>not found</html>")
    with pytest.raises(UsageError, match="cannot be read"):
        build(EstimatorOptions(device="cpu", weights_dir=tmp_path))


@pytest.mark.parametrize("extra", [{"cache_size": 0}, {"max_batch": "four"}, {"iterations": 2.5}])
def test_bad_settings_are_usage_errors(weights_dir, extra):
    with pytest.raises(UsageError, match=next(iter(extra))):
        build(EstimatorOptions(device="cpu", weights_dir=weights_dir, extra=extra))


def test_half_precision_on_the_cpu_is_a_usage_error(weights_dir):
    with pytest.raises(UsageError, match="fp16"):
        build(EstimatorOptions(device="cpu", precision="fp16", weights_dir=weights_dir))


def test_reduced_precision_runs_the_network_under_autocast_and_returns_float32(estimator, clip):
    # bfloat16 autocast exists on the CPU too, so the mixed-dtype path is checked without a GPU.
    low = RaftEstimator(estimator.model, estimator.device, torch.bfloat16, RaftSettings(iterations=3))
    exact = RaftEstimator(estimator.model, estimator.device, settings=RaftSettings(iterations=3))
    result, reference = low.pairs([(0, clip[0])], (1, clip[1]))[0], exact(clip[0], clip[1])
    assert {result.flow.dtype, result.occlusion.dtype, result.sigma.dtype} == {torch.float32}
    assert torch.isfinite(result.flow).all()
    assert (result.flow - reference.flow).abs().median() < 0.5
