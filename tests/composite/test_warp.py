"""Forward (splat) and backward (STMap) warping against exactly known answers."""
from __future__ import annotations

import pytest
import torch
from synthetic_shot import Shot, away_from_edges, paint_field

from mft_propagate.output.flows import FlowsFolder
from mft_propagate.composite.warp import occlusion_alpha, warp_forward, warp_stmap
from mft_propagate.output.stmap import compute_stmap, stmap_to_pixels
from mft_propagate.splat import visibility
from mft_propagate.types import PairFlow


def _warp(mode: str, paint: torch.Tensor, frame) -> torch.Tensor:
    if mode == "stmap":
        return warp_stmap(paint, stmap_to_pixels(frame.stmap), frame.stmap_alpha)
    return warp_forward(paint, frame.result.flow, occlusion_alpha(frame.result.occlusion, frame.info.occlusion_threshold))


@pytest.mark.parametrize("mode", ["flow", "stmap"])
def test_translation_with_occluder_matches_the_exact_answer(shot: Shot, shot_flows, mode):
    """Background and occluder translate by fractional offsets; away from the 1-pixel edges of
    motion boundaries the warped paint equals the analytically shifted paint (bilinear
    interpolation error of the smooth paint only), and new content has no paint."""
    flows = FlowsFolder.open(shot_flows)
    paint = paint_field(*shot.grid())
    for t in flows.frame_numbers[1:]:
        exact, label = shot.exact(t)
        keep = away_from_edges(label)
        error = (_warp(mode, paint, flows.read(t)) - exact).abs().amax(0)
        background, new = keep & (label == 1), keep & (label == 0)
        assert background.sum() > 500 and new.sum() > 40
        assert error[background].max() < 5e-3
        assert error[new].max() < 1e-6
        # the occluder's own paint moves with it, fully visible over the hidden background
        assert error[keep & (label == 2)].max() < 5e-3


def test_hidden_paint_comes_back_when_visible_again():
    """A reference pixel behind the occluder in frame 1 shows again in frame 2 when the
    occluder has moved on (occlusion in MFT's results is per frame, not sticky)."""
    shot = Shot(occluder=(20, 16, 8, 8), occluder_velocity=(12.0, 0.0), velocity=(0.0, 0.0), n_frames=3)
    paint = paint_field(*shot.grid())
    hidden_then_visible = None
    for t in (1, 2):
        result = shot.result(t)
        edit = warp_forward(paint, result.flow, occlusion_alpha(result.occlusion, 0.5))
        exact, label = shot.exact(t)
        if t == 1:
            hidden_then_visible = (result.occlusion[0] > 0.5) & ~shot.result(2).occlusion[0].bool()
            assert hidden_then_visible.sum() > 20
            # where those reference pixels would be (no background motion), frame 1 shows the occluder's paint
            assert torch.allclose(edit[:, hidden_then_visible], exact[:, hidden_then_visible], atol=1e-2)
        else:
            assert torch.allclose(edit[:, hidden_then_visible], paint[:, hidden_then_visible], atol=1e-2)


def test_modes_agree_on_smooth_motion():
    """A smooth non-rigid deformation without occlusion: splatting and STMap lookup agree."""
    height, width = 48, 64
    x, y = Shot(height=height, width=width).grid()
    flow = torch.stack([1.5 + 1.2 * torch.sin(y / 9.0) + 0.04 * (x - 32), -0.8 + 0.9 * torch.cos(x / 11.0) - 0.03 * (y - 24)])
    inside = (x + flow[0] >= 0) & (x + flow[0] <= width - 1) & (y + flow[1] >= 0) & (y + flow[1] <= height - 1)
    occlusion = (~inside).float().unsqueeze(0)
    paint = paint_field(x, y)
    forward = warp_forward(paint, flow, occlusion_alpha(occlusion, 0.5))
    stmap, alpha = compute_stmap(flow, occlusion, 0.5)
    backward = warp_stmap(paint, stmap_to_pixels(stmap), alpha)
    interior = (slice(None), slice(4, -4), slice(4, -4))
    difference = (forward - backward)[interior].abs()
    assert difference.mean() < 2e-3
    assert difference.max() < 2e-2


def test_forward_zoom_has_no_holes_and_contraction_no_double_cover():
    height, width = 40, 40
    x, y = Shot(height=height, width=width).grid()
    opaque = torch.cat([torch.full((3, height, width), 0.8), torch.ones(1, height, width)])
    centre = torch.stack([x - 19.5, y - 19.5])
    for scale in (2.2, 0.5):
        flow = centre * (scale - 1.0)
        landing = centre * scale + 19.5
        inside = ((landing >= 0) & (landing <= width - 1)).all(0)
        edit = warp_forward(opaque, flow, inside.float().unsqueeze(0))
        covered = slice(6, -6) if scale > 1 else slice(12, -12)  # where the warped square lies
        assert torch.allclose(edit[:, covered, covered], opaque[:, covered, covered], atol=1e-5)
    assert edit[3].max() <= 1.0 + 1e-6
    assert edit[3, :5, :5].max() == 0.0  # the contracted square leaves its surroundings empty


def test_occlusion_alpha_threshold_and_softness():
    occlusion = torch.tensor([0.0, 0.2, 0.3, 0.35, 0.4, 0.9]).view(1, 1, -1)
    soft = occlusion_alpha(occlusion, 0.3, 0.1)
    assert torch.allclose(soft.flatten(), torch.tensor([1.0, 1.0, 1.0, 0.5, 0.0, 0.0]), atol=1e-6)
    assert torch.equal(occlusion_alpha(occlusion, 0.3, 0.0).flatten(), torch.tensor([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]))
    assert torch.equal(occlusion_alpha(occlusion, 0.3), visibility(occlusion, 0.3))


def test_identity_reproduces_the_paint():
    x, y = Shot().grid()
    paint = paint_field(x, y)
    identity = PairFlow.identity(*x.shape)
    assert torch.allclose(warp_forward(paint, identity.flow, torch.ones(1, *x.shape)), paint, atol=1e-6)
    assert torch.allclose(warp_stmap(paint, torch.stack([x, y]), torch.ones(1, *x.shape)), paint, atol=1e-6)
