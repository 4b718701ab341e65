"""Long node runs report progress and honour Cancel through ComfyUI's own hooks when present
(the stand-ins in comfyui_stub), are silent without ComfyUI, and give freed memory back
between frames."""
from __future__ import annotations

import sys

import pytest
import torch
from comfy_harness import run_node
from comfyui_stub import Interrupted

from mft_propagate.output.exr import frame_path, write_frame
from mft_propagate.output.frame import FlowFrame, FrameInfo
from mft_propagate.types import PairFlow


def _still_flows(pack, folder, n_frames: int = 4):
    """A shot that does not move, as flow EXRs, opened as MFT_FLOWS."""
    for number in range(n_frames):
        result = PairFlow(torch.zeros(2, 8, 8), torch.zeros(1, 8, 8), torch.zeros(1, 8, 8))
        info = FrameInfo(frame=number, reference_frame=0, backend="exact", source="still", occlusion_threshold=0.5)
        write_frame(frame_path(folder, "still", number), FlowFrame.from_result(result, info))
    return sys.modules[f"{pack.__name__}.nodes.flows"].FlowSequence.open(folder)


def test_progress_bar_advances_once_per_frame(comfyui, pack, tmp_path):
    image, alpha = run_node(pack, "MFTWarp", flows=_still_flows(pack, tmp_path / "f"), mode="flow", mask=torch.zeros(1, 8, 8))
    (bar,) = comfyui["bars"]
    assert bar.total == 4 and bar.current == 4 and comfyui["checks"] == 4
    assert torch.allclose(alpha, torch.ones(4, 8, 8))


def test_each_frame_gives_freed_memory_back(comfyui, pack, tmp_path, monkeypatch):
    # the effect itself is measured in test_node_memory.py (slow) and tests/test_memory.py
    releases = []
    monkeypatch.setattr(sys.modules[f"{pack.__name__}.nodes.progress"], "release_freed_memory", lambda: releases.append(1))
    run_node(pack, "MFTWarp", flows=_still_flows(pack, tmp_path / "f"), mode="flow", mask=torch.zeros(1, 8, 8))
    assert len(releases) == 4


def test_cancel_stops_the_run(comfyui, pack, tmp_path):
    comfyui["interrupt_after"] = 2
    with pytest.raises(Interrupted):
        run_node(pack, "MFTWarp", flows=_still_flows(pack, tmp_path / "f"), mode="stmap", mask=torch.zeros(1, 8, 8))
    assert comfyui["bars"][0].current == 2


def test_cancel_stops_tracking_and_leaves_no_partial_file(comfyui, pack, clip_sequence):
    source, *_ = run_node(pack, "MFTLoadFrames", path=str(clip_sequence))
    comfyui["interrupt_after"] = 2
    with pytest.raises(Interrupted):
        run_node(pack, "MFTTrack", source=source, reference=0, device="cpu")
    (scratch,) = (comfyui["root"] / "temp").iterdir()
    assert not [p for p in scratch.iterdir() if p.name.endswith(".tmp")]


def test_silent_without_comfyui(pack, tmp_path):
    assert "comfy" not in sys.modules
    _, alpha = run_node(pack, "MFTWarp", flows=_still_flows(pack, tmp_path / "f", 2), mode="flow", mask=torch.zeros(1, 8, 8))
    assert alpha.shape == (2, 8, 8)
