"""The keyframe nodes as ComfyUI calls them: track from several references (each keyframe's
EXRs those of the one-reference node, a source tracked as `--ref 10,14` is), warp one mask per
keyframe (each taken where its keyframe is surer), reading the flows per frame."""
from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from comfy_harness import run_node, textured_clip

from mft_propagate.cli import main
from mft_propagate.errors import UsageError

ALPHA = "alpha (1 = paint)"


@pytest.fixture
def images():
    return torch.from_numpy(np.stack(textured_clip(n_frames=6))).float() / 255


@pytest.fixture
def keyframes(pack, images):
    (handle,) = run_node(pack, "MFTTrackKeyframes", images=images, references="0,5", device="cpu")
    return handle


def _tensors_in(value, seen=None) -> list:
    """Every tensor or array reachable from `value` (dataclass fields, dicts, lists)."""
    seen = set() if seen is None else seen
    if id(value) in seen:
        return []
    seen.add(id(value))
    if isinstance(value, (torch.Tensor, np.ndarray)):
        return [value]
    children = []
    if isinstance(value, dict):
        children = [*value.keys(), *value.values()]
    elif isinstance(value, (list, tuple, set)):
        children = list(value)
    elif hasattr(value, "__dict__"):
        children = list(vars(value).values())
    return [found for child in children for found in _tensors_in(child, seen)]


def test_each_keyframe_equals_the_one_reference_node(pack, images, keyframes):
    assert keyframes.references == [0, 5] and len(keyframes) == 6
    assert [flows.path.name for flows in keyframes.flows.values()] == ["ref0000", "ref0005"]
    assert all(flows.path.parent == keyframes.folder for flows in keyframes.flows.values())
    for r in (0, 5):
        (flows,) = run_node(pack, "MFTTrack", images=images, reference=r, device="cpu")
        ours = keyframes.flows[r]
        assert ours.reference == r and ours.frame_numbers == flows.frame_numbers
        assert ours.occlusion_threshold == flows.occlusion_threshold
        assert [p.name for p in ours.files()] == [p.name for p in flows.files()]
        assert all(a.read_bytes() == b.read_bytes() for a, b in zip(ours.files(), flows.files()))  # the same EXRs


def test_a_source_is_tracked_as_the_command_line_tracks_ref_list(pack, clip_sequence, tmp_path):
    source, *_ = run_node(pack, "MFTLoadFrames", path=str(clip_sequence))
    (handle,) = run_node(pack, "MFTTrackKeyframes", source=source, references="10,14", device="cpu")
    assert handle.references == [10, 14] and handle.first.frame_numbers == [10, 11, 12, 13, 14]
    assert main([str(clip_sequence), "--ref", "10,14", "--out", str(tmp_path / "cli")]) == 0
    for r, flows in handle.flows.items():
        cli = sorted((tmp_path / "cli" / f"ref{r:04d}").glob("*.exr"))
        assert [p.name for p in cli] == [p.name for p in flows.files()]
        assert all(a.read_bytes() == b.read_bytes() for a, b in zip(cli, flows.files()))


def test_tracking_goes_to_comfyuis_temp_folder_with_one_bar_over_all_references(comfyui, pack, images):
    (handle,) = run_node(pack, "MFTTrackKeyframes", images=images, references="0,3,5", device="auto")
    assert handle.folder.parent == comfyui["root"] / "temp"
    assert sorted(p.name for p in handle.folder.iterdir()) == ["ref0000", "ref0003", "ref0005"]
    (bar,) = comfyui["bars"]
    assert bar.total == bar.current == 18


def test_the_handle_holds_paths_not_the_shot(keyframes):
    """MFT_KEYFRAMES is folders and headers: nothing in it grows with the shot's frames."""
    assert _tensors_in(keyframes) == []
    assert len(pickle.dumps(keyframes)) < 4096


def test_warp_keyframes_takes_each_mask_where_its_keyframe_is_surer(pack, keyframes):
    masks = torch.zeros(2, 48, 64)
    masks[0, 20:30, 20:30] = 1.0  # a square on keyframe 0
    masks[1, 10:16, 40:50] = 1.0  # another, only on keyframe 5
    image, alpha, keyframe = run_node(pack, "MFTWarpKeyframes", keyframes=keyframes, mode="flow", masks=masks, mask_is=ALPHA)
    assert image.shape == (6, 48, 64, 3) and alpha.shape == keyframe.shape == (6, 48, 64)
    assert torch.allclose(alpha[0][20:30, 20:30], torch.ones(10, 10), atol=1e-3)  # each keyframe's own frame
    assert torch.allclose(alpha[5][10:16, 40:50], torch.ones(6, 10), atol=1e-3)
    # the motion is (2, 1) px a frame: the keyframe-5 square shows on frame 1 moved back by (8, 4),
    # and it came from keyframe 5 (1 = the last keyframe)
    assert alpha[1][7:11, 33:41].mean() > 0.95 and (keyframe[1][7:11, 33:41] == 1.0).all()
    assert alpha[1][22:30, 22:30].mean() > 0.95 and (keyframe[1][22:30, 22:30] == 0.0).all()
    # ComfyUI's LoadImage polarity by default, as MFT Warp; a batch of the whole shot gives each keyframe its frame
    _, as_comfy, _ = run_node(pack, "MFTWarpKeyframes", keyframes=keyframes, mode="flow", masks=1.0 - masks)
    whole = torch.zeros(6, 48, 64)
    whole[0], whole[5] = masks[0], masks[1]
    _, from_shot, _ = run_node(pack, "MFTWarpKeyframes", keyframes=keyframes, mode="flow", masks=whole, mask_is=ALPHA)
    assert torch.equal(as_comfy, alpha) and torch.equal(from_shot, alpha)
    with pytest.raises(UsageError, match="give one mask per keyframe"):
        run_node(pack, "MFTWarpKeyframes", keyframes=keyframes, mode="flow", masks=masks[:1].expand(3, 48, 64))


def test_warp_keyframes_reads_per_frame_as_the_whole_shot_rule(pack, keyframes):
    """Sigma smoothed over a window of frames read one at a time gives what blending the
    whole-shot tensors gives (the composite.keyframes rule, as before the streaming port)."""
    from mft_propagate.composite.composite import unpremultiply
    from mft_propagate.composite.keyframes import BlendRule, KeyframeView, blend_views, log_sigma, smoothing_window
    from mft_propagate.output.stmap import stmap_to_pixels

    masks = torch.zeros(2, 48, 64)
    masks[0, 20:30, 20:30] = 1.0
    masks[1, 10:16, 40:50] = 1.0
    rule = BlendRule(seam_ratio=3.0, smoothing=2, reach=2)
    for mode in ("flow", "stmap"):
        _, alpha, _ = run_node(pack, "MFTWarpKeyframes", keyframes=keyframes, mode=mode, masks=masks, mask_is=ALPHA, seam=3.0, reach=2)
        frames = {r: [flows.frame(i) for i in range(6)] for r, flows in keyframes.flows.items()}
        logs = {r: torch.stack([log_sigma(f.result.sigma) for f in frames[r]]) for r in frames}
        paints = {r: torch.cat([m.expand(3, 48, 64), m[None]]) for r, m in zip((0, 5), masks)}
        for index in range(6):
            window = smoothing_window(index, 0, 5, rule.smoothing)
            views = [
                KeyframeView(
                    paints[r], f[index].result.flow, f[index].result.occlusion, logs[r][window].mean(dim=0), keyframes.flows[r].occlusion_threshold,
                    stmap_to_pixels(f[index].stmap) if mode == "stmap" else None, f[index].stmap_alpha if mode == "stmap" else None,
                )
                for r, f in frames.items()
            ]
            edit, _, _ = blend_views(views, [0, 5], rule, mode=mode)
            assert torch.equal(alpha[index], unpremultiply(edit)[3].clamp(0.0, 1.0)), (mode, index)


def test_track_keyframes_refuses_bad_input_in_one_sentence(pack, images):
    with pytest.raises(UsageError, match="references 5,0 is not in increasing order.*e.g. references 0,5"):
        run_node(pack, "MFTTrackKeyframes", images=images, references="5,0", device="cpu")
    with pytest.raises(UsageError, match="not a list of frame numbers"):
        run_node(pack, "MFTTrackKeyframes", images=images, references="0,x", device="cpu")
    with pytest.raises(UsageError, match="outside the shot, whose frames are 3-8") as error:
        run_node(pack, "MFTTrackKeyframes", images=images, references="0,5", first_frame_number=3, device="cpu")
    assert "--" not in str(error.value)
    with pytest.raises(UsageError, match="connect source .* or images"):
        run_node(pack, "MFTTrackKeyframes", references="0", device="cpu")


def test_keyframe_nodes_follow_the_packs_contract(pack):
    for name in ("MFTTrackKeyframes", "MFTWarpKeyframes"):
        cls = pack.NODE_CLASS_MAPPINGS[name]
        assert cls.CATEGORY == "MFT propagate" and len(cls.OUTPUT_TOOLTIPS) == len(cls.RETURN_TYPES)
        for section in ("required", "optional"):
            for argument, entry in cls.INPUT_TYPES()[section].items():
                assert len(entry) == 2 and entry[1].get("tooltip"), f"{name}.{argument} has no tooltip"
    mappings = pack.NODE_CLASS_MAPPINGS
    assert mappings["MFTTrackKeyframes"].RETURN_TYPES == (mappings["MFTWarpKeyframes"].INPUT_TYPES()["required"]["keyframes"][0],)
    assert mappings["MFTTrackKeyframes"].INPUT_TYPES()["optional"]["source"][0] == "MFT_SOURCE"
