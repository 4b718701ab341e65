"""Each node run on small inputs, chained as in a ComfyUI graph: load -> track -> write ->
read -> occlusion / warp; the EXRs are the command line's, byte for byte."""
from __future__ import annotations

import av
import numpy as np
import pytest
import torch
from comfy_harness import run_node, textured_clip

from mft_propagate.cli import main
from mft_propagate.errors import UsageError


def test_load_frames_is_lazy_and_decodes_a_range(pack, clip_sequence):
    source, first, fps, count = run_node(pack, "MFTLoadFrames", path=str(clip_sequence), first_frame=11, last_frame=13)
    assert source.frame_numbers == (11, 12, 13) and (source.height, source.width) == (48, 64)
    assert first == 11 and count == 3 and fps == 0.0
    images, first_number = run_node(pack, "MFTFramesToImages", source=source, last_frame=12)
    assert images.dtype == torch.float32 and images.shape == (2, 48, 64, 3) and first_number == 11
    assert torch.equal((images[0] * 255).round().to(torch.uint8), torch.from_numpy(textured_clip()[1]))
    with pytest.raises(UsageError, match="none in 20-30"):
        run_node(pack, "MFTFramesToImages", source=source, first_frame=20, last_frame=30)


def test_load_frames_from_a_video(pack, tmp_path):
    path = tmp_path / "clip.mp4"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=24)
        stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
        for frame in textured_clip(n_frames=6):
            container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
        container.mux(stream.encode(None))
    source, first, fps, count = run_node(pack, "MFTLoadFrames", path=str(path))
    assert count == 6 and first == 0 and fps == pytest.approx(24.0)
    with pytest.raises(UsageError, match="none in 50-60; set first_frame and last_frame inside the shot"):
        run_node(pack, "MFTLoadFrames", path=str(path), first_frame=50, last_frame=60)


@pytest.fixture
def tracked(pack, clip_sequence):
    source, *_ = run_node(pack, "MFTLoadFrames", path=str(clip_sequence))
    (flows,) = run_node(pack, "MFTTrack", source=source, reference=0, device="cpu")
    return source, flows


def test_track_a_source_writes_what_the_command_line_writes(tracked, clip_sequence, tmp_path):
    source, flows = tracked
    assert len(flows) == 5 and flows.frame_numbers == [10, 11, 12, 13, 14] and flows.backend == "classical"
    assert flows.source == str(clip_sequence)  # the clip's path, as the command line records it
    assert main([str(clip_sequence), "--ref", "10", "--out", str(tmp_path / "cli")]) == 0
    cli = sorted((tmp_path / "cli").glob("*.exr"))
    assert [p.name for p in cli] == [p.name for p in flows.files()]
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(cli, flows.files()))


def test_track_follows_the_motion(tracked):
    _, flows = tracked
    assert torch.equal(flows.frame(0).result.flow, torch.zeros(2, 48, 64))
    last = flows.frame(4).result
    interior = (slice(None), slice(12, -12), slice(16, -16))
    # the texture moves by (2, 1) pixels per frame
    assert torch.allclose(last.flow[interior].median(-1).values.median(-1).values, torch.tensor([8.0, 4.0]), atol=0.3)
    assert last.occlusion[0, 12:-12, 16:-16].mean() < 0.1
    landing_x = torch.arange(64).float() + last.flow[0]
    assert (landing_x >= 64).sum() > 0 and (last.occlusion[0][landing_x >= 64] == 1).all()


def test_track_an_image_batch_names_the_clip_when_told(pack, clip_sequence, tracked):
    source, from_source = tracked
    images, _ = run_node(pack, "MFTFramesToImages", source=source)
    (flows,) = run_node(pack, "MFTTrack", images=images, reference=0, device="cpu", first_frame_number=10)
    assert flows.frame_numbers == [10, 11, 12, 13, 14] and flows.source == "ComfyUI IMAGE batch"
    assert torch.equal(flows.frame(3).result.flow, from_source.frame(3).result.flow)  # the same frames, the same result
    (named,) = run_node(pack, "MFTTrack", images=images, reference=2, device="cpu", source_name="/shots/clip.%04d.png", scale=0.5, quality="draft")
    assert named.source == "/shots/clip.%04d.png" and named.reference == 2 and named.files()[0].name == "clip.0000.exr"
    info = named.frame(0).info
    assert (info.scale, info.quality) == (0.5, "draft")


def test_write_copies_and_read_opens(pack, tracked, tmp_path):
    _, flows = tracked
    (folder,) = run_node(pack, "MFTWriteFlows", flows=flows, folder=str(tmp_path / "flows"), name="clip")
    written = sorted((tmp_path / "flows").iterdir())
    assert [p.name for p in written] == [f"clip.{n:04d}.exr" for n in range(10, 15)]
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(written, flows.files()))
    with pytest.raises(UsageError, match="already exists .* switch overwrite on"):
        run_node(pack, "MFTWriteFlows", flows=flows, folder=folder, name="clip")
    (back,) = run_node(pack, "MFTReadFlows", folder=folder)
    assert back.frame_numbers == flows.frame_numbers and back.reference == 0
    assert back.occlusion_threshold == pytest.approx(flows.occlusion_threshold)
    assert torch.equal(back.frame(3).stmap, flows.frame(3).stmap)


def test_occlusion_mask_of_a_range(pack, tracked):
    _, flows = tracked
    (mask,) = run_node(pack, "MFTOcclusionMask", flows=flows, first_frame=13)
    assert mask.shape == (2, 48, 64) and mask.dtype == torch.float32
    assert torch.equal(mask[1], flows.frame(4).result.occlusion[0])


def test_read_rejects_an_incomplete_folder(pack, tracked, tmp_path):
    _, flows = tracked
    (folder,) = run_node(pack, "MFTWriteFlows", flows=flows, folder=str(tmp_path / "flows"), name="clip")
    (tmp_path / "flows" / "clip.0012.exr").unlink()
    with pytest.raises(UsageError, match=r"missing frame\(s\) 12"):
        run_node(pack, "MFTReadFlows", folder=folder)


def _logo_mask() -> torch.Tensor:
    """What LoadImage gives for a logo PNG: MASK = 1 - alpha, 0 on the logo."""
    mask = torch.ones(1, 48, 64)
    mask[0, 20:30, 24:36] = 0.0
    return mask


@pytest.mark.parametrize("mode", ["flow", "stmap"])
def test_warp_follows_comfyuis_mask_convention_by_default(pack, tracked, mode):
    _, flows = tracked
    image, alpha = run_node(pack, "MFTWarp", flows=flows, mode=mode, mask=_logo_mask())
    assert image.shape == (5, 48, 64, 3) and alpha.shape == (5, 48, 64)
    expected = torch.zeros(48, 64)
    expected[24:34, 32:44] = 1.0  # the logo, moved by (8, 4) at frame 4
    assert (alpha[4] - expected).abs().mean() < 0.03
    assert torch.allclose(image[4][expected.bool()], torch.ones(3), atol=0.05)  # a mask warps as white
    _, as_alpha = run_node(pack, "MFTWarp", flows=flows, mode=mode, mask=1 - _logo_mask(), mask_is="alpha (1 = paint)")
    assert torch.allclose(as_alpha, alpha, atol=1e-6)


def test_warp_an_image_and_a_whole_batch(pack, tracked):
    source, flows = tracked
    images, _ = run_node(pack, "MFTFramesToImages", source=source)
    image, alpha = run_node(pack, "MFTWarp", flows=flows, mode="flow", image=images, mask=_logo_mask().expand(5, 48, 64))
    inside = (slice(25, 33), slice(33, 43))
    assert torch.allclose(alpha[4][inside], torch.ones(8, 10), atol=1e-3)
    # the warped colour is the reference frame's texture, now where frame 4 shows it
    assert (image[4][inside] - images[4][inside]).abs().mean() < 0.03
    with pytest.raises(UsageError, match="the image batch has 2 entries but the flows cover 5 frames"):
        run_node(pack, "MFTWarp", flows=flows, mode="flow", image=images[:2])
    with pytest.raises(UsageError, match="the mask is 32x48 but the flows are 64x48"):
        run_node(pack, "MFTWarp", flows=flows, mode="flow", mask=torch.ones(1, 48, 32))


def test_warp_to_video_streams_files_and_a_movie(pack, tracked, tmp_path):
    source, flows = tracked
    folder, video = run_node(pack, "MFTWarpToVideo", flows=flows, mode="stmap", mask=_logo_mask(), plate=source, folder=str(tmp_path / "warp"))
    names = sorted(p.name for p in (tmp_path / "warp").iterdir())
    assert names == sorted([f"paint.{n:04d}.exr" for n in range(10, 15)] + [f"paint_over.{n:04d}.exr" for n in range(10, 15)] + ["paint.mp4"])
    with av.open(video) as movie:
        assert sum(1 for _ in movie.decode(video=0)) == 5
    with pytest.raises(UsageError, match="already exists .* switch overwrite on"):
        run_node(pack, "MFTWarpToVideo", flows=flows, mode="stmap", mask=_logo_mask(), folder=folder)


def test_mistakes_are_one_sentence_in_the_nodes_terms(pack, clip_sequence):
    images = torch.from_numpy(np.stack(textured_clip(n_frames=2))).float() / 255
    with pytest.raises(UsageError, match="reference 5 is outside the 2 images given; use 0 to 1"):
        run_node(pack, "MFTTrack", images=images, reference=5, device="cpu")
    with pytest.raises(UsageError, match="connect source .* or images"):
        run_node(pack, "MFTTrack", reference=0, device="cpu")
    source, *_ = run_node(pack, "MFTLoadFrames", path=str(clip_sequence))
    with pytest.raises(UsageError) as error:
        run_node(pack, "MFTTrack", source=source, reference=0, device="cpu", scale=0.1)
    assert "--" not in str(error.value) and "use a larger scale" in str(error.value)
    if not torch.cuda.is_available():
        with pytest.raises(UsageError, match="the node's device is set to cuda but this machine has no such GPU; set device to auto or cpu"):
            run_node(pack, "MFTTrack", source=source, reference=0, device="cuda")
