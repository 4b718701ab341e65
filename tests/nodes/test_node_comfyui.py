"""Inside ComfyUI (its modules as stand-ins, comfyui_stub): folders, weights and devices the
ComfyUI way."""
from __future__ import annotations

import sys

import pytest
import torch
from comfy_harness import run_node

from mft_propagate.errors import UsageError


def test_relative_folders_are_comfyuis(comfyui, pack, clip_sequence, tmp_path):
    root = comfyui["root"]
    source, *_ = run_node(pack, "MFTLoadFrames", path=str(clip_sequence))
    (flows,) = run_node(pack, "MFTTrack", source=source, reference=0, device="cpu")
    assert flows.path.parent == root / "temp"  # scratch EXRs in ComfyUI's temp folder
    (folder,) = run_node(pack, "MFTWriteFlows", flows=flows, folder="shots/flows", name="clip")
    assert folder == str((root / "output" / "shots" / "flows").resolve()) and len(list((root / "output" / "shots" / "flows").glob("*.exr"))) == 5
    (back,) = run_node(pack, "MFTReadFlows", folder="shots/flows")
    assert back.frame_numbers == flows.frame_numbers
    (saved,) = run_node(pack, "MFTTrack", source=source, reference=0, device="cpu", folder="direct")
    assert saved.path == root / "output" / "direct"
    # a relative input path is looked up in ComfyUI's input folder
    (root / "input" / "clip").symlink_to(clip_sequence.parent, target_is_directory=True)
    relative, *_ = run_node(pack, "MFTLoadFrames", path="clip/clip.%04d.png")
    assert relative.path == root / "input" / "clip" / "clip.%04d.png"


def test_weights_are_looked_up_in_comfyuis_models_folder(comfyui, pack):
    import folder_paths

    models = comfyui["root"] / "models" / "mft_propagate"
    assert folder_paths.get_folder_paths("mft_propagate") == [str(models)]  # registered when the pack loads
    images = torch.rand(3, 32, 32, 3)
    with pytest.raises(UsageError) as error:
        run_node(pack, "MFTTrack", images=images, reference=0, device="cpu", backend="raft")
    message = str(error.value)
    assert str(models) in message and "--" not in message.replace("--weights", "")


def test_auto_is_comfyuis_device(comfyui, pack, monkeypatch):
    comfy_module = sys.modules[f"{pack.__name__}.nodes.comfy"]
    assert comfy_module.torch_device("auto") == "cpu"  # what ComfyUI's model management says (e.g. with --cpu)
    comfyui["device"] = "mps"
    assert comfy_module.torch_device("auto") == "mps"
    assert comfy_module.torch_device("cpu") == "cpu"


def test_without_comfyui_folders_are_plain(pack, tmp_path, monkeypatch):
    comfy_module = sys.modules[f"{pack.__name__}.nodes.comfy"]
    monkeypatch.chdir(tmp_path)
    assert comfy_module.output_folder("out") == tmp_path.joinpath("out").relative_to(tmp_path)
    assert comfy_module.weights_dir("raft") is None and comfy_module.torch_device("auto") == "auto"
