"""The classical backend on synthetic pairs with exact ground-truth flow."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from mft_propagate.errors import UsageError
from mft_propagate.estimators.classical import OCCLUSION_THRESHOLD, ClassicalConfig, ClassicalEstimator, build
from mft_propagate.estimators.registry import EstimatorOptions, build_estimator, occlusion_threshold
from mft_propagate.types import PairFlow

H, W = 180, 240


def texture(height: int, width: int, seed: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB noise summed over octaves: texture at every scale, like a photo."""
    rng = np.random.default_rng(seed)
    acc = np.zeros((height, width, 3), np.float32)
    for cell in (2, 4, 8, 16, 32):
        noise = rng.normal(size=(height // cell + 2, width // cell + 2, 3)).astype(np.float32)
        acc += cv2.resize(noise, (width + 2 * cell, height + 2 * cell), interpolation=cv2.INTER_CUBIC)[cell : cell + height, cell : cell + width] * cell**0.5
    return ((acc - acc.min()) / (acc.max() - acc.min()) * 255).astype(np.uint8)


def warp_pair(flow: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(source, target) with source(p) = target(p + flow(p)): `flow` is the exact source->target flow."""
    target = texture(H, W, seed)
    x, y = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    source = cv2.remap(target, x + flow[..., 0], y + flow[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return source, target


def landing(flow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    return x + flow[..., 0], y + flow[..., 1]


def interior(flow: np.ndarray, margin: float = 6) -> np.ndarray:
    tx, ty = landing(flow)
    return (tx > margin) & (tx < W - 1 - margin) & (ty > margin) & (ty < H - 1 - margin)


def epe(result, flow: np.ndarray) -> np.ndarray:
    return np.linalg.norm(result.flow.numpy().transpose(1, 2, 0) - flow, axis=2)


def shift(dx: float, dy: float) -> np.ndarray:
    return np.broadcast_to(np.array([dx, dy], np.float32), (H, W, 2)).copy()


def smooth_field() -> np.ndarray:
    x, y = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    return np.stack([4 * np.sin(x / 40) + 2 * np.cos(y / 50) + 3, 3 * np.cos(x / 60) * np.sin(y / 35) - 1], -1).astype(np.float32)


@pytest.fixture(scope="module")
def estimator() -> ClassicalEstimator:
    return ClassicalEstimator()


def test_translation_is_recovered_to_a_tenth_of_a_pixel(estimator):
    flow = shift(6.3, -3.6)
    result = estimator(*warp_pair(flow))
    errors = epe(result, flow)[interior(flow)]
    assert np.median(errors) < 0.1
    assert np.percentile(errors, 95) < 0.3


def test_smooth_warp_is_recovered(estimator):
    flow = smooth_field()
    result = estimator(*warp_pair(flow, seed=1))
    errors = epe(result, flow)[interior(flow)]
    assert np.median(errors) < 0.2
    assert np.percentile(errors, 95) < 0.6


def test_occluded_patch_is_flagged_and_the_rest_is_not(estimator):
    flow = shift(5.0, 2.0)
    source, target = warp_pair(flow, seed=2)
    target[60:120, 100:170] = texture(60, 70, seed=9)  # new content covers part of the source
    result = estimator(source, target)
    occlusion, sigma = result.occlusion[0].numpy(), result.sigma[0].numpy()
    tx, ty = landing(flow)
    hidden = (tx >= 100) & (tx < 170) & (ty >= 60) & (ty < 120)
    core = (tx >= 106) & (tx < 164) & (ty >= 66) & (ty < 114)
    clear = interior(flow) & ~(cv2.dilate(hidden.astype(np.uint8), np.ones((11, 11), np.uint8)) > 0)
    assert (occlusion[core] > OCCLUSION_THRESHOLD).mean() > 0.8
    assert (occlusion[clear] > OCCLUSION_THRESHOLD).mean() < 0.01
    assert np.median(sigma[core]) > 3 * np.median(sigma[clear])


def test_pixels_leaving_the_frame_are_occluded(estimator):
    flow = shift(12.0, 0.0)
    result = estimator(*warp_pair(flow, seed=3))
    tx, _ = landing(flow)
    occlusion = result.occlusion[0].numpy()
    assert (occlusion[:, tx[0] >= W + 1] > 0.99).all()
    assert (occlusion[20:-20, 20 : W - 30] < 0.1).mean() > 0.99


def test_sigma_grows_where_forward_and_backward_disagree(estimator):
    flow = shift(4.0, 3.0)
    source, target = warp_pair(flow, seed=4)
    consistent = estimator(source, target)
    # Flat grey in the target where the source is textured: the flow there is guessed, so
    # the backward flow cannot confirm it.
    target[50:130, 70:170] = 128
    inconsistent = estimator(source, target)
    tx, ty = landing(flow)
    region = (tx >= 80) & (tx < 160) & (ty >= 60) & (ty < 120)
    assert np.median(inconsistent.sigma[0].numpy()[region]) > 2 * np.median(consistent.sigma[0].numpy()[region])


def test_pairs_equal_single_calls_and_reset_forgets_keys(estimator):
    flow = smooth_field()
    source, target = warp_pair(flow, seed=5)
    other = texture(H, W, seed=6)
    batch = estimator.pairs([(0, source), (1, other)], (2, target))
    for key_result, image in zip(batch, (source, other)):
        single = estimator(image, target)
        for name in ("flow", "occlusion", "sigma"):
            # numpy's vectorised exp may round the last bit differently with memory alignment.
            assert torch.allclose(getattr(key_result, name), getattr(single, name), rtol=0.0, atol=1e-6)
    estimator.reset()
    # After reset key 0 names a different frame; the estimator must not reuse the old one.
    again = estimator.pairs([(0, other)], (2, target))[0]
    assert torch.equal(again.flow, estimator(other, target).flow)


def test_outputs_are_float32_on_the_source_grid_in_range():
    estimator = ClassicalEstimator(ClassicalConfig(max_side=120))  # flows computed at half size
    flow = shift(4.0, -2.0)
    result = estimator(*warp_pair(flow, seed=7))
    assert result.flow.shape == (2, H, W) and result.occlusion.shape == (1, H, W) and result.sigma.shape == (1, H, W)
    for tensor in (result.flow, result.occlusion, result.sigma):
        assert tensor.dtype == torch.float32 and tensor.device.type == "cpu"
    assert 0.0 <= float(result.occlusion.min()) and float(result.occlusion.max()) <= 1.0
    assert float(result.sigma.min()) >= 0.0
    # Displacements are rescaled back to input pixels.
    assert np.median(epe(result, flow)[interior(flow)]) < 0.3


def test_registry_builds_the_default_backend_with_overrides():
    estimator = build_estimator("classical", EstimatorOptions(device="cpu", extra={"preset": "fast", "max_side": "320"}))
    assert isinstance(estimator, ClassicalEstimator)
    assert estimator.config.preset == "fast" and estimator.config.max_side == 320
    assert occlusion_threshold("classical") == OCCLUSION_THRESHOLD


def test_refine_recovers_a_motion_dis_cannot_find_from_zero(estimator):
    flow = shift(45.0, -12.0)  # beyond what DIS's pyramid finds on this small frame from zero
    source, target = warp_pair(flow, seed=11)
    inside = interior(flow)
    from_zero = estimator(source, target)
    assert np.median(epe(from_zero, flow)[inside]) > 2.0
    near = PairFlow(torch.from_numpy((flow + np.array([1.5, -1.0], np.float32)).transpose(2, 0, 1).copy()), torch.zeros(1, H, W), torch.zeros(1, H, W))
    refined = estimator.refine((0, source), (1, target), near)
    assert np.median(epe(refined, flow)[inside]) < 0.1
    assert (refined.occlusion[0].numpy()[inside] <= OCCLUSION_THRESHOLD).mean() > 0.95
    # A pure function of its inputs: the same call again gives the same bits.
    again = estimator.refine((0, source), (1, target), near)
    assert torch.equal(again.flow, refined.flow) and torch.equal(again.occlusion, refined.occlusion)


def test_scale_lowers_the_working_grid_and_the_quality_presets_are_settings():
    from mft_propagate.estimators.registry import quality_settings

    assert build(EstimatorOptions(device="cpu")).config.max_side == 640
    assert build(EstimatorOptions(device="cpu", scale=0.5)).config.max_side == 320
    image = np.zeros((720, 1280, 3), np.uint8)
    assert build(EstimatorOptions(device="cpu", scale=0.5))._prepare(image).grey.shape == (180, 320)
    assert build(EstimatorOptions(device="cpu", extra=quality_settings("classical", "draft"))).config.finest_scale == 1
    assert build(EstimatorOptions(device="cpu", extra=quality_settings("classical", "best"))).config.max_side == 1280
    with pytest.raises(UsageError):
        quality_settings("classical", "ultra")


@pytest.mark.parametrize(
    "extra",
    [{"nonsense": 1}, {"preset": "slowest"}, {"max_side": "big"}, {"patch_stride": 8}, {"finest_scale": 7}, {"occlusion_median": 4}],
)
def test_bad_settings_are_usage_errors(extra):
    with pytest.raises(UsageError):
        build(EstimatorOptions(device="cpu", extra=extra))


def test_the_occlusion_is_the_median_of_the_per_pixel_evidence():
    # content contracting towards the centre: no pixel lands outside, so the occlusion is the
    # checks' own everywhere; the working grid is the frame itself (240 px < max_side)
    x, y = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    flow = np.stack([(x - W / 2) * -0.04, (y - H / 2) * -0.04], -1).astype(np.float32)
    source, target = warp_pair(flow, seed=11)
    plain = ClassicalEstimator(ClassicalConfig(occlusion_median=1))(source, target)
    median = ClassicalEstimator()(source, target)
    assert ClassicalConfig().occlusion_median == 5
    tx, ty = landing(plain.flow.numpy().transpose(1, 2, 0))
    assert not ((tx < 0) | (tx >= W) | (ty < 0) | (ty >= H)).any()
    assert torch.equal(median.flow, plain.flow)
    expected = cv2.medianBlur(plain.occlusion[0].numpy(), 5)
    assert torch.equal(median.occlusion[0], torch.from_numpy(expected))
    assert not torch.equal(median.occlusion, plain.occlusion)


def test_flat_letterbox_bars_give_finite_outputs(estimator):
    flow = shift(3.0, 0.0)
    source, target = warp_pair(flow, seed=8)
    for image in (source, target):
        image[:30] = 0
        image[-30:] = 0
    result = estimator(source, target)
    for tensor in (result.flow, result.occlusion, result.sigma):
        assert torch.isfinite(tensor).all()


def test_a_pair_does_not_depend_on_what_was_estimated_before() -> None:
    # DIS changes its own pyramid depth on images too small for the preset; the estimator
    # must undo that, or farm tasks and repeated runs would disagree.
    from mft_propagate.estimators.classical_common import DenseFlow

    rng = np.random.default_rng(3)
    a, b, c = (cv2.GaussianBlur(rng.integers(0, 255, (40, 40), dtype=np.uint8), (0, 0), 1.5) for _ in range(3))
    flow = DenseFlow(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    first = flow(a, b)
    flow(b, c)
    assert np.array_equal(first, flow(a, b))
