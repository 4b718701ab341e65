"""Paint on several keyframes: the per-pixel choice, the seam, the hand-over in time, the
keyframe layer, and every user mistake of `warp --paint K=...`."""
from __future__ import annotations

import math

import numpy as np
import OpenImageIO as oiio
import pytest
import torch
from synthetic_shot import Pan, write_flows, write_paint_exr

from mft_propagate.cli import main
from mft_propagate.composite.keyframes import BlendRule, KeyframeFlows, blend_keyframes, keyframe_weights, warp_keyframes
from mft_propagate.errors import UsageError
from mft_propagate.types import PairFlow


def _read(path):
    image = oiio.ImageInput.open(str(path))
    names = image.spec().channelnames
    pixels = image.read_image(oiio.FLOAT)
    image.close()
    return {name: torch.from_numpy(np.ascontiguousarray(pixels[..., i])) for i, name in enumerate(names)}


def _log_sigma(value: float, shape=(1, 4, 4)) -> torch.Tensor:
    return torch.full(shape, math.log(value + 0.1))


def test_the_surer_keyframe_wins_and_equal_sigma_blends_half_and_half():
    coverage = torch.ones(2, 1, 4, 4)
    rule = BlendRule()
    red, blue = torch.tensor([1.0, 0, 0, 1]).view(4, 1, 1).expand(4, 4, 4), torch.tensor([0, 0, 1.0, 1]).view(4, 1, 1).expand(4, 4, 4)
    edits = torch.stack([red, blue])
    # sigma 0.9 against 1.9 px: (s + 0.1) ratio 2 = the seam ratio, so 90 % to the surer
    weights = keyframe_weights(coverage, torch.stack([_log_sigma(0.9), _log_sigma(1.9)]), rule.exponent)
    edit, keyframe, share = blend_keyframes(edits, weights, [0, 80])
    assert torch.allclose(edit[0], torch.full((4, 4), 0.9)) and torch.allclose(edit[2], torch.full((4, 4), 0.1))
    assert (keyframe == 0).all() and torch.allclose(share, torch.full_like(share, 0.9))
    # the other way round: keyframe 80 is surer
    weights = keyframe_weights(coverage, torch.stack([_log_sigma(5.0), _log_sigma(0.5)]), rule.exponent)
    _, keyframe, _ = blend_keyframes(edits, weights, [0, 80])
    assert (keyframe == 80).all()
    # equal sigma: the seam, half and half
    weights = keyframe_weights(coverage, torch.stack([_log_sigma(1.0), _log_sigma(1.0)]), rule.exponent)
    edit, _, share = blend_keyframes(edits, weights, [0, 80])
    assert torch.allclose(edit[0], torch.full((4, 4), 0.5)) and torch.allclose(share, torch.full_like(share, 0.5))


def test_a_keyframe_whose_content_is_hidden_gives_nothing_however_sure():
    coverage = torch.stack([torch.zeros(1, 4, 4), torch.ones(1, 4, 4)])
    weights = keyframe_weights(coverage, torch.stack([_log_sigma(0.0), _log_sigma(30.0)]), BlendRule().exponent)
    paint = torch.ones(4, 4, 4)
    edit, keyframe, share = blend_keyframes(torch.stack([paint * 0, paint * 0.5]), weights, [0, 80])
    assert (keyframe == 80).all() and torch.allclose(share, torch.ones_like(share))
    assert torch.allclose(edit, paint * 0.5)
    nothing = keyframe_weights(torch.zeros(2, 1, 4, 4), torch.zeros(2, 1, 4, 4), 3.0)
    edit, keyframe, _ = blend_keyframes(torch.zeros(2, 4, 4, 4), nothing, [0, 80])
    assert (keyframe == -1).all() and (edit == 0).all()


def test_a_stroke_on_one_keyframe_shows_where_its_content_is_visible_and_shared_edges_are_the_surer_ones():
    h, w = 24, 40
    coverage = torch.ones(2, 1, h, w)
    # keyframe 0 is far surer everywhere
    weights = keyframe_weights(coverage, torch.stack([_log_sigma(0.1, (1, h, w)), _log_sigma(5.0, (1, h, w))]), BlendRule().exponent)
    first, second = torch.zeros(4, h, w), torch.zeros(4, h, w)
    first[:, 4:12, 4:12] = 1.0  # a stroke both keyframes have, keyframe 80's two pixels wider
    second[:, 4:12, 4:14] = 0.5
    second[:, 14:20, 28:36] = 0.5  # a stroke only keyframe 80 has
    edit, keyframe, _ = blend_keyframes(torch.stack([first, second]), weights, [0, 80], reach=4)
    assert torch.allclose(edit[:, 14:20, 28:36], torch.full((4, 6, 8), 0.5))  # shows, though keyframe 0 is surer
    assert (keyframe[0, 14:20, 28:36] == 80).all()
    assert torch.allclose(edit[:, 4:12, 4:12], torch.ones(4, 8, 8), atol=1e-3)  # the surer keyframe's paint
    assert edit[3, 4:12, 12:14].max() < 0.01  # and its edge: no halo from the other's wider stroke


def test_two_keyframes_follow_the_exact_answer_and_name_the_nearer_keyframe(tmp_path):
    pan = Pan()
    last = pan.n_frames - 1
    flows = KeyframeFlows.open(pan.write(tmp_path / "flows", [0, last]))
    paints = {k: write_paint_exr(tmp_path / f"paint{k}.exr", pan.paint(k)) for k in (0, last)}
    summary = warp_keyframes(flows, paints, tmp_path / "out")
    assert [p.name for p in summary.edits] == [f"keyframes.{t:04d}.exr" for t in range(pan.n_frames)]
    one = warp_keyframes(flows, {0: paints[0]}, tmp_path / "one")
    inner = (slice(2, -2), slice(2, -2))
    for t in range(pan.n_frames):
        channels = _read(summary.edits[t])
        edit = torch.stack([channels[c] for c in "RGBA"])
        exact = pan.paint(t)
        assert (edit - exact)[(slice(None), *inner)].abs().max() < 0.02, t  # everywhere: one keyframe or the other saw it
        keyframe = channels["keyframe.Y"]
        nearer = 0 if t < last / 2 else last
        if t != last / 2:
            # where both see the content, the nearer one in time is surer
            both = slice(int(pan.speed * (last - t)) + 2, int(pan.width - pan.speed * t) - 2)
            assert (keyframe[2:-2, both] == nearer).all(), t
        if t >= 2:
            # new content keyframe 0 never saw comes from the last keyframe, which one keyframe cannot show
            unseen = slice(int(pan.width - pan.speed * t) + 2, pan.width - 2)
            assert (keyframe[2:-2, unseen] == last).all(), t
            assert _read(one.edits[t])["A"][2:-2, unseen].max() < 0.01


def test_the_hand_over_fades_over_frames_where_a_hard_choice_flickers(tmp_path):
    """Still content seen by both keyframes with sigmas that cross over the shot and jitter by
    +-20 % from frame to frame (as MFT's do): the default rule moves each pixel's weights by a
    bounded step per frame; the lowest sigma without seam or smoothing flips back and forth."""
    h, w, n = 12, 12, 16
    rng = np.random.default_rng(0)
    for k, r in enumerate((0, n - 1)):
        results = []
        for t in range(n):
            base = 0.2 + 0.15 * abs(t - r)
            jitter = torch.from_numpy(rng.uniform(0.8, 1.2, (1, h, w)).astype(np.float32))
            sigma = torch.zeros(1, h, w) if t == r else base * jitter
            results.append(PairFlow(torch.zeros(2, h, w), torch.zeros(1, h, w), sigma))
        write_flows(tmp_path / "flows" / f"ref{r:04d}", results, reference=r, threshold=0.5)
    flows = KeyframeFlows.open(tmp_path / "flows")
    red, blue = torch.zeros(4, h, w), torch.zeros(4, h, w)
    red[[0, 3]] = 1.0
    blue[[2, 3]] = 1.0
    paints = {0: write_paint_exr(tmp_path / "red.exr", red), n - 1: write_paint_exr(tmp_path / "blue.exr", blue)}

    def red_weight(out, rule):
        summary = warp_keyframes(flows, paints, tmp_path / out, rule=rule)
        return torch.stack([_read(path)["R"] for path in summary.edits])  # = keyframe 0's weight

    soft = red_weight("soft", BlendRule())
    hard = red_weight("hard", BlendRule(seam_ratio=1.0 + 1e-6, smoothing=0))
    assert soft[0].min() > 0.99 and soft[-1].max() < 0.01  # each keyframe owns its own frame
    assert (soft[1:] - soft[:-1]).abs().max() < 0.3
    flips = ((hard[1:] - hard[:-1]).abs() > 0.9).sum(dim=0)
    assert flips.max() >= 3  # the test can fail: a hard choice flickers here


def test_mode_stmap_gives_the_same_choice(tmp_path):
    pan = Pan()
    last = pan.n_frames - 1
    flows = KeyframeFlows.open(pan.write(tmp_path / "flows", [0, last]))
    paints = {k: write_paint_exr(tmp_path / f"paint{k}.exr", pan.paint(k)) for k in (0, last)}
    from mft_propagate.composite.shot import WarpOptions

    flow_mode = warp_keyframes(flows, paints, tmp_path / "flow")
    stmap_mode = warp_keyframes(flows, paints, tmp_path / "stmap", options=WarpOptions(mode="stmap"))
    for t, (a, b) in enumerate(zip(flow_mode.edits, stmap_mode.edits)):
        if t != last / 2:  # (there the two keyframes are equally sure)
            ka, kb = _read(a)["keyframe.Y"], _read(b)["keyframe.Y"]
            assert (ka[2:-2, 2:-2] == kb[2:-2, 2:-2]).float().mean() > 0.97, t


def _assert_one_sentence(err: str, *fragments: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mft-propagate: error: ") and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_warp_command_with_keyframes_and_its_mistakes(tmp_path, capsys):
    pan = Pan()
    last = pan.n_frames - 1
    flows = pan.write(tmp_path / "flows", [0, last])
    for k in (0, last):
        write_paint_exr(tmp_path / f"p{k}.exr", pan.paint(k))
    out = tmp_path / "out"
    assert main(["warp", str(flows), "--paint", f"0={tmp_path / 'p0.exr'}", "--paint", f"{last}={tmp_path / f'p{last}.exr'}", "--out", str(out), "--format", "png"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "keyframes.0000.png" in names and "keyframes_layers.0000.exr" in names
    assert set(_read(out / "keyframes_layers.0004.exr")) == {"keyframe.Y", "keyframe.weight"}
    capsys.readouterr()

    cases = [
        (["--paint", f"3={tmp_path / 'p0.exr'}"], "names a keyframe that was not tracked", "0, 8"),
        (["--paint", str(tmp_path / "p0.exr")], "say which keyframe", "--paint K="),
        (["--paint", f"0={tmp_path / 'p0.exr'}", "--paint", f"0={tmp_path / 'p0.exr'}"], "keyframe 0 twice"),
        (["--paint", f"0={tmp_path / 'p0.exr'}", "--paint", str(tmp_path / "p0.exr")], "does not say its keyframe"),
        (["--paint", f"0={tmp_path / 'p0.exr'}", "--seam", "0.5"], "--seam 0.5 must be above 1"),
    ]
    for extra, *fragments in cases:
        target = tmp_path / "bad"
        assert main(["warp", str(flows), *extra, "--out", str(target)]) == 2
        _assert_one_sentence(capsys.readouterr().err, *fragments)
        assert not target.exists()


def test_single_reference_flows_take_a_keyed_paint_of_their_reference_only(tmp_path, capsys):
    pan = Pan()
    single = tmp_path / "single"
    write_flows(single, [pan.result(t, 0) for t in range(pan.n_frames)], threshold=0.5)
    write_paint_exr(tmp_path / "p.exr", pan.paint(0))
    assert main(["warp", str(single), "--paint", f"0={tmp_path / 'p.exr'}", "--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "p.0003.exr").is_file()
    capsys.readouterr()
    assert main(["warp", str(single), "--paint", f"5={tmp_path / 'p.exr'}", "--out", str(tmp_path / "b")]) == 2
    _assert_one_sentence(capsys.readouterr().err, "was not tracked", "--ref 0,5")


def test_reference_folders_that_disagree_are_refused(tmp_path):
    pan = Pan()
    pan.write(tmp_path / "flows", [0])
    other = Pan(n_frames=7)
    write_flows(tmp_path / "flows" / "ref0004", [other.result(t, 4) for t in range(other.n_frames)], reference=4, threshold=0.5)
    with pytest.raises(UsageError, match="different tracking runs"):
        KeyframeFlows.open(tmp_path / "flows")
    write_flows(tmp_path / "flows2" / "ref0003", [pan.result(t, 0) for t in range(pan.n_frames)], reference=0, threshold=0.5)
    with pytest.raises(UsageError, match="tracked from frame 0, not 3"):
        KeyframeFlows.open(tmp_path / "flows2")
    assert KeyframeFlows.open(tmp_path / "nothing") is None
