"""classical-wide on a synthetic wide-baseline pair: a large homography plus new content."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from mft_propagate.errors import UsageError
from mft_propagate.estimators.classical_wide import OCCLUSION_THRESHOLD, WideConfig, WideEstimator, build
from mft_propagate.estimators.registry import EstimatorOptions, build_estimator, occlusion_threshold

H, W = 240, 320


def blobs(height: int, width: int, seed: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB: random coloured discs, the corner-and-blob texture SIFT keys on."""
    rng = np.random.default_rng(seed)
    image = np.full((height, width, 3), 128, np.uint8)
    for _ in range(height * width // 150):
        colour = tuple(int(v) for v in rng.integers(0, 256, 3))
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.circle(image, centre, int(rng.integers(2, 9)), colour, -1, lineType=cv2.LINE_AA)
    return cv2.GaussianBlur(image, (0, 0), 0.7)


def homography() -> np.ndarray:
    """Source -> target: 12 degrees rotation and 1.15 scale about the centre, a (30, -12) px shift, mild perspective."""
    centre = np.array([[1, 0, -W / 2], [0, 1, -H / 2], [0, 0, 1]])
    angle, scale = math.radians(12), 1.15
    rotate = np.array([[scale * math.cos(angle), -scale * math.sin(angle), 0], [scale * math.sin(angle), scale * math.cos(angle), 0], [0, 0, 1]])
    shift = np.array([[1, 0, 30], [0, 1, -12], [0, 0, 1]])
    matrix = np.linalg.inv(centre) @ shift @ rotate @ centre
    matrix[2, :2] = [2e-5, -1e-5]
    return matrix


@pytest.fixture(scope="module")
def scene():
    """(source, target, true flow (H, W, 2), valid (H, W) bool, new-content core (H, W) bool)."""
    x, y = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    mapped = np.stack([x, y, np.ones_like(x)], -1) @ homography().T
    tx, ty = (mapped[..., 0] / mapped[..., 2]).astype(np.float32), (mapped[..., 1] / mapped[..., 2]).astype(np.float32)
    plate = blobs(H, W, 0)
    source = cv2.remap(plate, tx, ty, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    target = plate.copy()
    target[150:230, 20:120] = blobs(80, 100, 7)  # content the source never saw
    new = (tx >= 20) & (tx < 120) & (ty >= 150) & (ty < 230)
    core = (tx >= 36) & (tx < 104) & (ty >= 166) & (ty < 214)
    valid = (tx > 3) & (tx < W - 4) & (ty > 3) & (ty < H - 4) & ~new
    return source, target, np.stack([tx - x, ty - y], -1), valid, core


@pytest.fixture(scope="module")
def result(scene):
    source, target, *_ = scene
    return WideEstimator().certainty(source, target)


def test_flow_is_accurate_where_certain(scene, result):
    _, _, flow, valid, _ = scene
    pair, rho = result
    certain = rho[0].numpy() > WideConfig().theta_rho
    error = np.linalg.norm(pair.flow.numpy().transpose(1, 2, 0) - flow, axis=2)
    assert certain[valid].mean() > 0.6  # a 30 px move with rotation: beyond plain coarse-to-fine flow
    assert np.median(error[valid & certain]) < 0.1
    assert np.percentile(error[valid & certain], 95) < 1.0


def test_new_content_is_uncertain(scene, result):
    *_, core = scene
    rho = result[1][0].numpy()
    assert rho[core].mean() < 0.1
    assert (rho[core] > WideConfig().theta_rho).mean() < 0.05


def test_mft_outputs_follow_the_dense_matcher_rule(result):
    pair, rho = result
    assert torch.allclose(pair.occlusion, 1.0 - rho)
    certain = rho > WideConfig().theta_rho
    assert torch.all(pair.sigma[certain] == WideConfig().certain_sigma)
    assert torch.allclose(pair.sigma[~certain], torch.tensor(math.sqrt(1000.0)))
    assert pair.flow.shape == (2, H, W) and pair.flow.dtype == torch.float32


def test_pairs_equal_single_calls(scene):
    source, target, *_ = scene
    estimator = WideEstimator(WideConfig(max_side=200))  # and an internal grid smaller than the input
    batch = estimator.pairs([(3, source), (4, target)], (5, target))
    for item, image in zip(batch, (source, target)):
        single = estimator(image, target)
        assert torch.equal(item.flow, single.flow) and torch.equal(item.occlusion, single.occlusion)
        assert item.flow.shape == (2, H, W)
    estimator.reset()


def test_registry_and_threshold():
    assert occlusion_threshold("classical-wide") == OCCLUSION_THRESHOLD == 0.95
    estimator = build_estimator("classical-wide", EstimatorOptions(device="cpu", extra={"theta_rho": "0.7"}))
    assert isinstance(estimator, WideEstimator) and estimator.config.theta_rho == 0.7


@pytest.mark.parametrize("extra", [{"theta_rho": 1.5}, {"refine": "best"}, {"cells": 3}])
def test_bad_settings_are_usage_errors(extra):
    with pytest.raises(UsageError):
        build(EstimatorOptions(device="cpu", extra=extra))
