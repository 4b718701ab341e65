"""Generated scenes: reproducible, ground truth consistent with the rendered frames, and
occlusion, disocclusion and leaving the frame all present."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from mft_propagate.evaluation.scenes import SceneConfig, generate_scene, standard_scenes

TINY = SceneConfig(height=64, width=80, n_frames=12, seed=5)


@pytest.fixture(scope="module")
def clean_scene():
    """Without noise, blur or brightness change, so colours can be compared exactly."""
    return generate_scene(SceneConfig(height=96, width=96, n_frames=16, seed=3, noise=0, blur=0, brightness=0))


def _bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(H, W, 3) image sampled at float pixel positions (pixel centres at integers): (N, 3)."""
    h, w = image.shape[:2]
    x0 = np.clip(np.floor(x).astype(int), 0, w - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, h - 2)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    img = image.astype(np.float64)
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def test_shapes_and_types():
    scene = generate_scene(TINY)
    assert scene.frames.shape == (12, 64, 80, 3) and scene.frames.dtype == np.uint8
    assert scene.positions.shape == (12, 2, 64, 80) and scene.positions.dtype == np.float32
    assert scene.visible.shape == (12, 1, 64, 80) and scene.visible.dtype == bool
    assert scene.layer.shape == (64, 80)
    assert scene.flow.shape == (12, 2, 64, 80)


def test_same_config_same_scene_and_seeds_differ():
    a, b = generate_scene(TINY), generate_scene(TINY)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.visible, b.visible)
    other = generate_scene(SceneConfig(height=64, width=80, n_frames=12, seed=6))
    assert np.abs(other.frames.astype(int) - a.frames).mean() > 10


@pytest.mark.parametrize("reference", [0, 7])
def test_reference_frame_is_the_identity(reference):
    scene = generate_scene(SceneConfig(height=48, width=48, n_frames=10, seed=2, reference=reference))
    np.testing.assert_array_equal(scene.flow[reference], 0)
    assert scene.visible[reference].all()
    assert np.abs(scene.flow[(reference + 3) % 10]).max() > 1  # and the others move


def test_visible_points_show_their_reference_colour(clean_scene):
    # Away from layer edges (where antialiasing blends what lies behind, which moves), the
    # colour at the true position in frame t is the reference colour up to interpolation.
    reference = clean_scene.frames[0].astype(np.float64)
    block = np.ones((5, 5), np.uint8)
    interior = np.zeros(clean_scene.layer.shape, bool)
    for k in range(4):
        interior |= cv2.erode((clean_scene.layer == k).astype(np.uint8), block, borderType=cv2.BORDER_REPLICATE) > 0
    for t in (3, 9, 15):
        away = cv2.erode(clean_scene.visible[t, 0].astype(np.uint8), block) > 0
        shown = clean_scene.visible[t, 0] & interior & away
        x, y = clean_scene.positions[t, 0][shown], clean_scene.positions[t, 1][shown]
        error = np.abs(_bilinear(clean_scene.frames[t], x, y) - reference[shown]).max(axis=1)
        # A position off by 3 px lands on other texture: the control that this test can fail.
        control = np.abs(_bilinear(clean_scene.frames[t], x + 3, y) - reference[shown]).max(axis=1)
        assert shown.sum() > 0.3 * shown.size, t
        assert np.median(error) < 1.5, t
        assert np.percentile(error, 99) < 8.0, t
        assert np.median(control) > 15, t
        for k in range(4):  # sprites as well as the background
            assert np.percentile(error[clean_scene.layer[shown] == k], 90) < 5.0, (t, k)


def test_background_follows_one_homography_per_frame(clean_scene):
    background = clean_scene.layer == 0
    ys, xs = np.nonzero(background)
    source = np.stack([xs, ys], 1).astype(np.float64)
    t = 11
    target = np.stack([clean_scene.positions[t, 0][background], clean_scene.positions[t, 1][background]], 1)
    homography, _ = cv2.findHomography(source, target.astype(np.float64), 0)
    mapped = cv2.perspectiveTransform(source[None], homography)[0]
    assert np.abs(mapped - target).max() < 1e-3
    assert np.abs(target - source).max() > 1  # the camera does move


def test_sprites_deform_non_rigidly(clean_scene):
    sprite = clean_scene.layer == 1
    ys, xs = np.nonzero(sprite)
    t = 10
    target = np.stack([clean_scene.positions[t, 0][sprite], clean_scene.positions[t, 1][sprite]], 1)
    design = np.stack([xs, ys, np.ones_like(xs)], 1).astype(np.float64)
    affine, *_ = np.linalg.lstsq(design, target, rcond=None)
    residual = np.abs(design @ affine - target).max()
    assert 0.2 < residual < 2 * SceneConfig().deformation + 2


@pytest.mark.parametrize("seed", [1, 2])
def test_points_get_occluded_come_back_and_leave_the_frame(seed):
    scene = generate_scene(SceneConfig(height=64, width=64, n_frames=24, seed=seed))
    visible = scene.visible[:, 0].reshape(24, -1)
    x, y = scene.positions[:, 0].reshape(24, -1), scene.positions[:, 1].reshape(24, -1)
    inside = (x >= 0) & (x < 64) & (y >= 0) & (y < 64)
    covered = inside & ~visible
    reappears = covered[:-1] & visible[1:]
    assert covered.any(axis=0).mean() > 0.02  # some points are hidden by another layer ...
    assert reappears.any(axis=0).mean() > 0.01  # ... and some of them come back
    assert (~inside).any(axis=0).mean() > 0.02  # some leave the frame
    assert visible.mean() > 0.4  # but most of the scene stays trackable
    for k in range(1, 4):  # every layer owns part of the reference frame
        assert (scene.layer == k).sum() > 20


def test_brightness_changes_over_time():
    dark = generate_scene(SceneConfig(height=48, width=48, n_frames=20, seed=4, noise=0, blur=0, brightness=0.3))
    means = dark.frames.reshape(20, -1).mean(axis=1)
    assert means.max() - means.min() > 10


def test_standard_set_is_fixed():
    configs = standard_scenes()
    assert 4 <= len(configs) <= 6
    assert len({c.seed for c in configs}) == len(configs)
    assert all((c.height, c.width, c.n_frames) == (256, 256, 48) for c in configs)
    assert configs == standard_scenes()


def test_reference_outside_the_shot_is_rejected():
    with pytest.raises(ValueError):
        generate_scene(SceneConfig(height=32, width=32, n_frames=4, reference=4))


def test_render_frames_streams_the_same_frames() -> None:
    from mft_propagate.evaluation.scenes import render_frames

    config = SceneConfig(height=40, width=50, n_frames=6, seed=4)
    streamed = list(render_frames(config))
    assert len(streamed) == 6
    assert np.array_equal(np.stack(streamed), generate_scene(config).frames)


def test_a_pan_moves_the_background_a_frame_width_and_the_layer_paint_moves_with_it():
    from mft_propagate.evaluation.scenes import paint_truth

    config = SceneConfig(height=32, width=48, n_frames=5, n_layers=0, camera=0.0, pan=0.5, noise=0.0, blur=0.0, brightness=0.0)
    scene = generate_scene(config)
    step = 0.5 * 48 / 4  # pan * width over the shot, per frame
    assert np.allclose(scene.flow[:, 0], -step * np.arange(5)[:, None, None], atol=1e-4)
    assert np.allclose(scene.flow[:, 1], 0.0, atol=1e-4)
    truth = paint_truth(config)
    assert truth.shape == (5, 32, 48) and 0.05 < truth[0].mean() < 0.5
    assert np.allclose(truth[2][:, : 48 - 12], truth[0][:, 12:], atol=1e-4)  # the discs are on the background
