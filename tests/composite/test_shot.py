"""The warp job end to end: flows folder + paint (+ plate) -> per-frame files and a preview."""
from __future__ import annotations

import shutil

import av
import cv2
import numpy as np
import OpenEXR
import pytest
import torch
from synthetic_shot import Shot, linear_to_srgb, paint_field, srgb_to_linear, write_flows, write_paint_exr

from mft_propagate.composite.shot import WarpOptions, warp_shot
from mft_propagate.errors import UsageError


def _plate(folder, shot: Shot, n_frames: int | None = None, size: tuple[int, int] | None = None):
    """A PNG sequence plate shot.0000.png ... (frame numbers as in the flows)."""
    folder.mkdir()
    height, width = size or (shot.height, shot.width)
    rng = np.random.default_rng(0)
    frames = []
    for number in range(n_frames or shot.n_frames):
        rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        cv2.imwrite(str(folder / f"plate.{number:04d}.png"), rgb[..., ::-1])
        frames.append(rgb)
    return folder / "plate.%04d.png", frames


def _straight_png(path, shot: Shot) -> torch.Tensor:
    """A straight-alpha 8-bit PNG of the paint field; returns its premultiplied value."""
    premultiplied = paint_field(*shot.grid())
    alpha = premultiplied[3:4]
    straight = torch.cat([premultiplied[:3] / alpha, alpha]).clamp(0, 1)
    pixels = (straight.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    cv2.imwrite(str(path), pixels[..., [2, 1, 0, 3]])
    quantised = torch.from_numpy(pixels.astype(np.float32) / 255).permute(2, 0, 1)
    linear = torch.from_numpy(srgb_to_linear(quantised[:3])).float()  # an 8-bit PNG holds sRGB code values
    return torch.cat([linear * quantised[3:4], quantised[3:4]])


def test_writes_edits_composites_and_preview(tmp_path, shot: Shot, shot_flows):
    plate, plate_frames = _plate(tmp_path / "plate", shot)
    paint = _straight_png(tmp_path / "paint.png", shot)
    out = tmp_path / "out"
    summary = warp_shot(shot_flows, tmp_path / "paint.png", out, plate=plate, preview=out / "preview.mp4")

    assert [p.name for p in summary.edits] == [f"paint.{n:04d}.exr" for n in range(shot.n_frames)]
    assert [p.name for p in summary.composites] == [f"paint_over.{n:04d}.exr" for n in range(shot.n_frames)]
    assert not list(out.glob(".*"))  # no temporary files left
    # The reference frame's edit is the paint itself, scene-linear, stored premultiplied in HALF.
    exr = OpenEXR.File(str(summary.edits[0]), separate_channels=True).channels()
    reference = np.stack([exr[c].pixels.astype(np.float32) for c in "RGBA"])
    np.testing.assert_allclose(reference, paint.numpy(), atol=2e-3)
    # Composite = edit over plate.
    edit = torch.from_numpy(np.stack([OpenEXR.File(str(summary.edits[2]), separate_channels=True).channels()[c].pixels.astype(np.float32) for c in "RGBA"]))
    comp = OpenEXR.File(str(summary.composites[2]), separate_channels=True).channels()
    composite = np.stack([comp[c].pixels.astype(np.float32) for c in "RGB"])
    background = torch.from_numpy(srgb_to_linear(plate_frames[2] / 255)).permute(2, 0, 1).float()
    np.testing.assert_allclose(composite, (edit[:3] + background * (1 - edit[3:4])).numpy(), atol=2e-3)
    # Where nothing of the paint shows, the plate is untouched.
    untouched = edit[3] == 0
    assert untouched.sum() > 40
    np.testing.assert_allclose(composite[:, untouched.numpy()], background[:, untouched].numpy(), atol=1e-3)
    # The preview is a real H.264 movie with one frame per flows frame.
    with av.open(str(summary.preview)) as movie:
        stream = movie.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert sum(1 for _ in movie.decode(stream)) == shot.n_frames
    assert summary.mean_alpha[0] == pytest.approx(1.0, abs=1e-6) and 0.3 < min(summary.mean_alpha) < 1.0


def test_png_output_is_straight_alpha(tmp_path, shot: Shot, shot_flows):
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    summary = warp_shot(shot_flows, tmp_path / "paint.exr", tmp_path / "out", options=WarpOptions(format="png"))
    stored = cv2.imread(str(summary.edits[0]), cv2.IMREAD_UNCHANGED)[..., [2, 1, 0, 3]].astype(np.float32) / 65535
    assert stored.dtype == np.float32 and cv2.imread(str(summary.edits[0]), cv2.IMREAD_UNCHANGED).dtype == np.uint16
    premultiplied = paint_field(*shot.grid()).permute(1, 2, 0).numpy()
    np.testing.assert_allclose(stored[..., 3], premultiplied[..., 3], atol=1e-4)
    # an EXR paint is scene-linear; the PNG holds its straight colour encoded as sRGB
    np.testing.assert_allclose(stored[..., :3], linear_to_srgb(premultiplied[..., :3] / premultiplied[..., 3:]), atol=1e-3)


def test_existing_outputs_need_overwrite(tmp_path, shot: Shot, shot_flows):
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    warp_shot(shot_flows, tmp_path / "paint.exr", tmp_path / "out")
    with pytest.raises(UsageError, match=r"paint\.0000\.exr already exists .* --overwrite"):
        warp_shot(shot_flows, tmp_path / "paint.exr", tmp_path / "out")
    warp_shot(shot_flows, tmp_path / "paint.exr", tmp_path / "out", options=WarpOptions(overwrite=True))


def test_size_mismatches(tmp_path, shot: Shot, shot_flows):
    x, y = Shot(height=shot.height + 4).grid()
    write_paint_exr(tmp_path / "big.exr", paint_field(x, y))
    with pytest.raises(UsageError, match=r"the paint .*big\.exr is 64x52 but the flows in .* are 64x48"):
        warp_shot(shot_flows, tmp_path / "big.exr", tmp_path / "out")
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    plate, _ = _plate(tmp_path / "plate", shot, size=(shot.height, shot.width + 2))
    with pytest.raises(UsageError, match=r"the plate .* is 66x48 but the flows are 64x48"):
        warp_shot(shot_flows, tmp_path / "paint.exr", tmp_path / "out", plate=plate)
    assert not (tmp_path / "out").exists()


def test_plate_without_the_tracked_frames(tmp_path, shot: Shot, shot_flows):
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    plate, _ = _plate(tmp_path / "plate", shot, n_frames=2)
    with pytest.raises(UsageError, match=r"the plate .* has frames 0-1 but the flows cover 0-3"):
        warp_shot(shot_flows, tmp_path / "paint.exr", tmp_path / "out", plate=plate)


def test_paint_without_alpha_and_no_matte(tmp_path, shot: Shot, shot_flows):
    cv2.imwrite(str(tmp_path / "texture.png"), np.zeros((shot.height, shot.width, 3), np.uint8))
    with pytest.raises(UsageError, match="no alpha channel"):
        warp_shot(shot_flows, tmp_path / "texture.png", tmp_path / "out")


def test_flows_folder_with_missing_frames(tmp_path, shot: Shot, shot_flows):
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    (shot_flows / "shot.0002.exr").unlink()
    with pytest.raises(UsageError, match=r"is missing frame\(s\) 2 of shot 0-3"):
        warp_shot(shot_flows, tmp_path / "paint.exr", tmp_path / "out")


def test_flows_folder_mixing_runs_or_shots(tmp_path, shot: Shot):
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    results = [shot.result(t) for t in range(shot.n_frames)]
    folder = tmp_path / "flows"
    write_flows(folder, results)
    other = tmp_path / "other"
    write_flows(other, results, source="another_take.mp4")
    shutil.copy(other / "shot.0003.exr", folder / "shot.0003.exr")
    with pytest.raises(UsageError, match=r"shot\.0003\.exr comes from another tracking run \(mftPropagate/source is 'another_take\.mp4'"):
        warp_shot(folder, tmp_path / "paint.exr", tmp_path / "out")
    write_flows(folder, results[:1], name="take2")
    with pytest.raises(UsageError, match=r"holds the flows of several shots \(shot, take2\)"):
        warp_shot(folder, tmp_path / "paint.exr", tmp_path / "out")


def test_flows_folder_of_another_size_and_empty(tmp_path, shot: Shot):
    results = [shot.result(t) for t in range(shot.n_frames)]
    folder = tmp_path / "flows"
    write_flows(folder, results)
    small = Shot(width=32)
    write_flows(tmp_path / "small", [small.result(t) for t in range(small.n_frames)])
    shutil.copy(tmp_path / "small" / "shot.0001.exr", folder / "shot.0001.exr")
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    with pytest.raises(UsageError, match=r"shot\.0001\.exr is 32x48 but shot\.0000\.exr is 64x48"):
        warp_shot(folder, tmp_path / "paint.exr", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(UsageError, match="holds no flow files"):
        warp_shot(tmp_path / "empty", tmp_path / "paint.exr", tmp_path / "out")
    with pytest.raises(UsageError, match="does not exist"):
        warp_shot(tmp_path / "nowhere", tmp_path / "paint.exr", tmp_path / "out")
    write_flows(folder, results)
    with pytest.raises(UsageError, match="is the flows folder"):
        warp_shot(folder, tmp_path / "paint.exr", folder)


def test_unwritable_output_leaves_no_file(tmp_path, shot: Shot, shot_flows):
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    (tmp_path / "blocker").write_text("a file where the output folder should be")
    with pytest.raises(UsageError, match=r"could not create the output folder .*blocker"):
        warp_shot(shot_flows, tmp_path / "paint.exr", tmp_path / "blocker" / "out")
