"""Real-texture scenes: the generated-scene machinery with frames of the shipped example clip
as textures; reproducible, and their ground truth is as exact as the procedural scenes'."""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from mft_propagate.errors import UsageError
from mft_propagate.evaluation import scenes
from mft_propagate.evaluation.scenes import EXAMPLE_CLIP, SceneConfig, generate_scene, real_texture_scenes

CLIP = str(EXAMPLE_CLIP)
TINY = SceneConfig(height=48, width=64, n_frames=8, seed=5, texture_clip=CLIP)
# Static camera, rigid sprites that only translate: the truth is known in closed form.
TRANSLATION = SceneConfig(
    height=64, width=80, n_frames=10, seed=3, reference=3, camera=0, deformation=0, sprite_spin=0, sprite_zoom=0,
    noise=0, blur=0, brightness=0, texture_clip=CLIP,
)


def _bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(H, W, 3) image sampled bilinearly at float pixel positions (pixel centres at integers,
    the edge pixels' values up to the frame border): (N, 3)."""
    h, w = image.shape[:2]
    x, y = np.clip(x, 0, w - 1), np.clip(y, 0, h - 1)
    x0, y0 = np.minimum(np.floor(x).astype(int), w - 2), np.minimum(np.floor(y).astype(int), h - 2)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    img = image.astype(np.float64)
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def _clip_frames() -> np.ndarray:
    import av

    with av.open(CLIP) as container:
        return np.stack([frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)])


def test_the_real_set_is_fixed_and_uses_the_example_clip():
    configs = real_texture_scenes()
    assert configs == real_texture_scenes()
    assert len(configs) == 5 and len({c.seed for c in configs}) == 5
    assert all((c.height, c.width, c.n_frames, c.texture_clip) == (256, 256, 48, CLIP) for c in configs)
    # the same motions, occlusions, brightness and noise as the standard set: only textures differ
    assert {dataclasses.replace(c, seed=0, texture_clip=None) for c in configs} == {SceneConfig(seed=0)}


def test_same_config_same_scene_and_textures_come_from_the_clip():
    a, b = generate_scene(TINY), generate_scene(TINY)
    for name in ("frames", "positions", "visible", "layer"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    other = generate_scene(dataclasses.replace(TINY, seed=6))
    assert np.abs(other.frames.astype(int) - a.frames).mean() > 10
    procedural = generate_scene(dataclasses.replace(TINY, texture_clip=None))
    assert np.abs(procedural.frames.astype(int) - a.frames).mean() > 10
    # At the clip's own size no resampling happens: the background texture holds one
    # decoded frame of the clip, pixel for pixel, mirrored into the margin around it.
    layers = scenes._layers(dataclasses.replace(TINY, height=270, width=480))
    margin = int(np.ceil(0.4 * 480))
    centre = layers[0].texture[margin : margin + 270, margin : margin + 480]
    assert any(np.array_equal(centre, frame.astype(np.float32)) for frame in _clip_frames())


def test_translation_scene_tracks_equal_the_analytic_displacement():
    scene = generate_scene(TRANSLATION)
    layers = scenes._layers(TRANSLATION)
    reference = TRANSLATION.reference
    assert [int((scene.layer == k).sum() > 20) for k in range(4)] == [1, 1, 1, 1]
    for t in range(TRANSLATION.n_frames):
        flow = scene.flow[t]
        np.testing.assert_allclose(flow[:, scene.layer == 0], 0, atol=1e-4)  # static camera
        for k in range(1, 4):
            expected = layers[k].position(t) - layers[k].position(reference)
            np.testing.assert_allclose(flow[:, scene.layer == k].T, np.broadcast_to(expected, (int((scene.layer == k).sum()), 2)), atol=1e-3)
    assert np.abs(scene.flow).max() > 3  # the sprites do move


def test_translation_scene_background_is_unchanged_where_visible():
    # Static camera, no noise, blur or brightness change: a visible background pixel away
    # from the sprites' antialiased edges keeps its value exactly.
    scene = generate_scene(TRANSLATION)
    for t in (0, 6, 9):
        uncovered = scene.visible[t, 0] & (scene.layer == 0)
        far = cv2.erode(uncovered.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        assert far.mean() > 0.2
        np.testing.assert_array_equal(scene.frames[t][far], scene.frames[TRANSLATION.reference][far])


def test_warping_back_by_the_truth_reproduces_the_reference_up_to_noise():
    # Moving camera, deforming sprites, noise of 2 levels; blur and brightness off so colours compare.
    config = SceneConfig(height=128, width=128, n_frames=12, seed=8, blur=0, brightness=0, texture_clip=CLIP)
    scene = generate_scene(config)
    reference = scene.frames[0].astype(np.float64)
    block = np.ones((5, 5), np.uint8)
    interior = np.zeros(scene.layer.shape, bool)
    for k in range(4):
        interior |= cv2.erode((scene.layer == k).astype(np.uint8), block, borderType=cv2.BORDER_REPLICATE) > 0
    for t in (3, 7, 11):
        shown = scene.visible[t, 0] & interior & (cv2.erode(scene.visible[t, 0].astype(np.uint8), block) > 0)
        x, y = scene.positions[t, 0][shown], scene.positions[t, 1][shown]
        residual = _bilinear(scene.frames[t], x, y) - reference[shown]
        control = _bilinear(scene.frames[t], x + 3, y) - reference[shown]  # a truth 3 px off
        assert shown.mean() > 0.3, t
        # two frames' noise (std 2 each) and bilinear interpolation of footage grain, unbiased
        assert abs(residual.mean()) < 0.5 and residual.std() < 4.0, t
        assert np.median(np.abs(residual).max(axis=1)) < 5.0, t
        assert np.median(np.abs(control).max(axis=1)) > 20, t
        for k in range(4):
            assert np.percentile(np.abs(residual).max(axis=1)[scene.layer[shown] == k], 90) < 10, (t, k)


def test_real_scenes_occlude_disocclude_leave_the_frame_and_change_brightness():
    scene = generate_scene(SceneConfig(height=64, width=64, n_frames=24, seed=1, texture_clip=CLIP))
    visible = scene.visible[:, 0].reshape(24, -1)
    x, y = scene.positions[:, 0].reshape(24, -1), scene.positions[:, 1].reshape(24, -1)
    inside = (x >= 0) & (x < 64) & (y >= 0) & (y < 64)
    covered = inside & ~visible
    assert covered.any(axis=0).mean() > 0.02
    assert (covered[:-1] & visible[1:]).any(axis=0).mean() > 0.01
    assert (~inside).any(axis=0).mean() > 0.02
    bright = generate_scene(SceneConfig(height=48, width=48, n_frames=20, seed=4, noise=0, blur=0, brightness=0.3, texture_clip=CLIP))
    means = bright.frames.reshape(20, -1).mean(axis=1)
    assert means.max() - means.min() > 10


def test_a_missing_or_unreadable_clip_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="does not exist"):
        real_texture_scenes(tmp_path / "missing.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_text("not a video")
    with pytest.raises(UsageError, match="not a readable video"):
        generate_scene(dataclasses.replace(TINY, texture_clip=str(junk)))
