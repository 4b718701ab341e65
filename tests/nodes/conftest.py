"""Fixtures of the node tests: the pack loaded as ComfyUI loads it, and a small clip."""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import pytest
import comfyui_stub
from comfy_harness import REPOSITORY, load_custom_node, textured_clip


@pytest.fixture
def comfyui(tmp_path, monkeypatch):
    """ComfyUI's modules as stand-ins (comfyui_stub), its folders under tmp_path/ComfyUI.
    Request it before `pack`, as ComfyUI is there before it loads custom nodes."""
    return comfyui_stub.install(monkeypatch, tmp_path / "ComfyUI")


@pytest.fixture
def pack(tmp_path, monkeypatch):
    """The repository cloned (here: linked) into a ComfyUI custom_nodes/ folder and loaded;
    scratch files that would go to the system's temporary folder go under tmp_path."""
    scratch = tmp_path / "system-temp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    custom_nodes = tmp_path / "ComfyUI" / "custom_nodes"
    custom_nodes.mkdir(parents=True, exist_ok=True)
    (custom_nodes / "mft-propagate").symlink_to(REPOSITORY, target_is_directory=True)
    module = load_custom_node(custom_nodes / "mft-propagate")
    yield module
    for name in [n for n in sys.modules if n.startswith(module.__name__)]:
        del sys.modules[name]


@pytest.fixture
def clip_sequence(tmp_path) -> Path:
    """The textured clip as a PNG sequence clip.0010.png .. clip.0014.png."""
    folder = tmp_path / "clip"
    folder.mkdir()
    for i, frame in enumerate(textured_clip()):
        cv2.imwrite(str(folder / f"clip.{10 + i:04d}.png"), frame[..., ::-1])
    return folder / "clip.%04d.png"
