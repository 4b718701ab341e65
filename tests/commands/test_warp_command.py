"""`mft-propagate warp FLOWS_DIR --paint PAINT --out DIR [--plate] [--preview]`."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from synthetic_shot import Shot, paint_field, write_paint_exr

from mft_propagate.cli import main


def test_warp_command_writes_the_sequence_and_summarises(tmp_path, shot: Shot, shot_flows, capsys):
    plate = tmp_path / "plate"
    plate.mkdir()
    for n in range(shot.n_frames):
        cv2.imwrite(str(plate / f"plate.{n:04d}.png"), np.full((shot.height, shot.width, 3), 40 * n, np.uint8))
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    out = tmp_path / "out"
    code = main(["warp", str(shot_flows), "--paint", str(tmp_path / "paint.exr"), "--out", str(out), "--plate", str(plate),
                 "--preview", str(out / "check.mp4"), "--mode", "stmap", "--format", "png"])
    printed = capsys.readouterr().out
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"paint.{n:04d}.png" for n in range(4)] + [f"paint_over.{n:04d}.png" for n in range(4)] + ["check.mp4"]
    )
    assert "warped 4 frames" in printed and "paint.####.png" in printed and "check.mp4" in printed


def test_user_mistakes_are_one_line_and_exit_2(tmp_path, shot: Shot, shot_flows, capsys):
    cv2.imwrite(str(tmp_path / "texture.png"), np.zeros((shot.height, shot.width, 3), np.uint8))
    code = main(["warp", str(shot_flows), "--paint", str(tmp_path / "texture.png"), "--out", str(tmp_path / "out")])
    error = capsys.readouterr().err.strip()
    assert code == 2
    assert error.startswith("mft-propagate: error: ") and "no alpha channel" in error and "\n" not in error
    assert not (tmp_path / "out").exists()


def test_alpha_warning_is_printed(tmp_path, shot: Shot, shot_flows, capsys):
    alpha = np.tile(np.linspace(0, 1, shot.width), (shot.height, 1))
    bgra = np.dstack([alpha * 0.2, alpha * 0.5, alpha * 0.9, alpha])  # premultiplied data in a PNG
    cv2.imwrite(str(tmp_path / "paint.png"), np.round(bgra * 255).astype(np.uint8))
    code = main(["warp", str(shot_flows), "--paint", str(tmp_path / "paint.png"), "--out", str(tmp_path / "out")])
    assert code == 0
    assert "mft-propagate: warning: " in capsys.readouterr().err


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without a CUDA GPU")
def test_cuda_without_a_gpu_is_a_usage_error(tmp_path, shot: Shot, shot_flows, capsys):
    write_paint_exr(tmp_path / "paint.exr", paint_field(*shot.grid()))
    code = main(["warp", str(shot_flows), "--paint", str(tmp_path / "paint.exr"), "--out", str(tmp_path / "out"), "--device", "cuda"])
    assert code == 2 and "no CUDA GPU" in capsys.readouterr().err
