"""`mft-propagate ... --backend raft` end to end on a short generated clip, synthetic weights."""
from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest
import torch
from synthetic_weights import synthetic_state_dict

from mft_propagate.cli import main
from mft_propagate.estimators.raft.checkpoint import CHECKPOINT
from mft_propagate.output.exr import read_frame
from mft_propagate.weights import schema_of


# Network tests run on one intra-op thread (see tests/conftest.py).
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture
def clip(tmp_path) -> Path:
    """Four 64x80 frames of a texture panning 2 px right per frame, MPEG-4."""
    rng = np.random.default_rng(1)
    texture = np.kron(rng.uniform(0, 255, (10, 14, 3)), np.ones((8, 8, 1))).astype(np.uint8)
    path = tmp_path / "pan.mp4"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("mpeg4", rate=24)
        stream.width, stream.height, stream.pix_fmt = 80, 64, "yuv420p"
        for t in range(4):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(texture[:64, 2 * t : 2 * t + 80]), format="rgb24")
            container.mux(stream.encode(frame))
        container.mux(stream.encode())
    return path


def test_raft_backend_writes_every_frame_with_weights_from_the_folder(clip, tmp_path, monkeypatch):
    monkeypatch.delenv("MFT_PROPAGATE_WEIGHTS", raising=False)
    weights = tmp_path / "weights"
    weights.mkdir()
    torch.save(synthetic_state_dict(schema_of(CHECKPOINT)), weights / CHECKPOINT)
    out = tmp_path / "flows"
    assert main([str(clip), "--ref", "0", "--out", str(out), "--backend", "raft", "--weights", str(weights), "--device", "cpu"]) == 0
    files = sorted(out.glob("pan.*.exr"))
    assert [f.name for f in files] == [f"pan.{i:04d}.exr" for i in range(4)]
    last = read_frame(files[-1])
    assert last.info.backend == "raft" and last.info.occlusion_threshold == pytest.approx(0.02)
    assert last.result.flow.shape == (2, 64, 80) and torch.isfinite(last.result.flow).all()


def test_missing_weights_stop_the_run_before_any_output(clip, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("MFT_PROPAGATE_WEIGHTS", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    out = tmp_path / "flows"
    assert main([str(clip), "--ref", "0", "--out", str(out), "--backend", "raft", "--weights", str(tmp_path / "none"), "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert CHECKPOINT in err and "https://github.com/serycjon/MFT" in err
    assert not out.exists() or not any(out.iterdir())
