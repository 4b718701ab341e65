"""The keyframe nodes as ComfyUI calls them: track from several references (each equal to the
one-reference node's result), warp one mask per keyframe."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from comfy_harness import run_node, textured_clip

from mft_propagate.errors import UsageError


@pytest.fixture
def images():
    return torch.from_numpy(np.stack(textured_clip(n_frames=6))).float() / 255


def test_each_keyframe_equals_the_one_reference_node(pack, images):
    (keyframes,) = run_node(pack, "MFTTrackKeyframes", images=images, references="0,5", device="cpu")
    assert list(keyframes.flows) == [0, 5] and len(keyframes) == 6
    for r in (0, 5):
        flows, _ = run_node(pack, "MFTTrack", images=images, reference=r, device="cpu")
        assert torch.equal(keyframes.flows[r].flow, flows.flow) and torch.equal(keyframes.flows[r].sigma, flows.sigma)
        assert keyframes.flows[r].occlusion_threshold == flows.occlusion_threshold


def test_warp_keyframes_takes_each_mask_where_its_keyframe_is_surer(pack, images):
    (keyframes,) = run_node(pack, "MFTTrackKeyframes", images=images, references="0,5", device="cpu")
    masks = torch.zeros(2, 48, 64)
    masks[0, 20:30, 20:30] = 1.0  # a square on keyframe 0
    masks[1, 10:16, 40:50] = 1.0  # another, only on keyframe 5
    image, alpha, keyframe = run_node(pack, "MFTWarpKeyframes", keyframes=keyframes, mode="flow", masks=masks)
    assert image.shape == (6, 48, 64, 3) and alpha.shape == keyframe.shape == (6, 48, 64)
    assert torch.allclose(alpha[0][20:30, 20:30], torch.ones(10, 10), atol=1e-3)  # each keyframe's own frame
    assert torch.allclose(alpha[5][10:16, 40:50], torch.ones(6, 10), atol=1e-3)
    # the motion is (2, 1) px a frame: the keyframe-5 square shows on frame 1 moved back by (8, 4),
    # and it came from keyframe 5 (1 = the last keyframe)
    assert alpha[1][7:11, 33:41].mean() > 0.95 and (keyframe[1][7:11, 33:41] == 1.0).all()
    assert alpha[1][22:30, 22:30].mean() > 0.95 and (keyframe[1][22:30, 22:30] == 0.0).all()
    with pytest.raises(UsageError, match="give one mask per keyframe"):
        run_node(pack, "MFTWarpKeyframes", keyframes=keyframes, mode="flow", masks=masks[:1].expand(3, 48, 64))


def test_track_keyframes_refuses_a_bad_list(pack, images):
    with pytest.raises(UsageError, match="not in increasing order"):
        run_node(pack, "MFTTrackKeyframes", images=images, references="5,0", device="cpu")
    with pytest.raises(UsageError, match="outside the shot"):
        run_node(pack, "MFTTrackKeyframes", images=images, references="0,9", device="cpu")
