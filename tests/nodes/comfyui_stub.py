"""Stand-ins for the parts of ComfyUI the pack uses, with ComfyUI's interfaces (ComfyUI is
not installed here): `folder_paths` (models_dir, folder_names_and_paths,
add_model_folder_path, get_folder_paths, get_output_directory, get_temp_directory,
get_input_directory), `comfy.model_management` (get_torch_device,
throw_exception_if_processing_interrupted) and `comfy.utils.ProgressBar(total).update(n)`."""
from __future__ import annotations

import types
from pathlib import Path

import torch


class Interrupted(Exception):
    """What the stand-in raises when the user pressed Cancel."""


def install(monkeypatch, root: Path, device: str = "cpu") -> dict:
    """Put the stand-ins into sys.modules for one test, ComfyUI's folders under `root`;
    returns the state the test can read and change (bars, checks, interrupt_after, device)."""
    import sys

    state = {"bars": [], "checks": 0, "interrupt_after": None, "device": device, "root": root}
    for name in ("models", "output", "temp", "input"):
        (root / name).mkdir(parents=True, exist_ok=True)

    folder_paths = types.ModuleType("folder_paths")
    folder_paths.models_dir = str(root / "models")
    folder_paths.folder_names_and_paths = {"checkpoints": ([str(root / "models" / "checkpoints")], {".safetensors"})}

    def add_model_folder_path(folder_name, full_folder_path, is_default=False):
        paths, extensions = folder_paths.folder_names_and_paths.setdefault(folder_name, ([], set()))
        if full_folder_path not in paths:
            paths.insert(0, full_folder_path) if is_default else paths.append(full_folder_path)

    folder_paths.add_model_folder_path = add_model_folder_path
    folder_paths.get_folder_paths = lambda folder_name: list(folder_paths.folder_names_and_paths[folder_name][0])
    folder_paths.get_output_directory = lambda: str(root / "output")
    folder_paths.get_temp_directory = lambda: str(root / "temp")
    folder_paths.get_input_directory = lambda: str(root / "input")

    class ProgressBar:
        def __init__(self, total):
            self.total, self.current = total, 0
            state["bars"].append(self)

        def update(self, value):
            self.current += value

    def throw_exception_if_processing_interrupted():
        state["checks"] += 1
        if state["interrupt_after"] is not None and state["checks"] > state["interrupt_after"]:
            raise Interrupted()

    comfy = types.ModuleType("comfy")
    utils = types.ModuleType("comfy.utils")
    utils.ProgressBar = ProgressBar
    management = types.ModuleType("comfy.model_management")
    management.throw_exception_if_processing_interrupted = throw_exception_if_processing_interrupted
    management.get_torch_device = lambda: torch.device(state["device"])
    comfy.utils, comfy.model_management = utils, management
    for name, module in (("folder_paths", folder_paths), ("comfy", comfy), ("comfy.utils", utils), ("comfy.model_management", management)):
        monkeypatch.setitem(sys.modules, name, module)
    return state
