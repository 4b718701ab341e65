"""ComfyUI's conventions for folders, weights, devices and error messages, when ComfyUI is
present; plain defaults when it is not (tests, scripts).

- Relative output folders are inside ComfyUI's output folder (`folder_paths.get_output_directory()`),
  relative input paths inside its input folder, scratch files in its temp folder (emptied when
  ComfyUI starts).
- Weights: ComfyUI's `models/mft_propagate/` is registered as the model folder "mft_propagate"
  and searched first, then the library's own lookup (`$MFT_PROPAGATE_WEIGHTS`, ~/.cache/mft_propagate).
- Device 'auto' is ComfyUI's device (`comfy.model_management.get_torch_device()`: honours
  --cpu, picks CUDA, MPS, ...).
"""
from __future__ import annotations

import contextlib
import os
import re
import tempfile
from pathlib import Path
from typing import Iterator

from mft_propagate.errors import UsageError

CATEGORY = "MFT propagate"
WEIGHTS_FOLDER = "mft_propagate"
DEVICES = ("auto", "cpu", "cuda", "mps")


def _folder_paths():
    try:
        import folder_paths
    except ImportError:
        return None
    return folder_paths


def register_weights_folder() -> None:
    """Make ComfyUI's models/mft_propagate/ a model folder (once; nothing outside ComfyUI)."""
    folder_paths = _folder_paths()
    if folder_paths is None or WEIGHTS_FOLDER in folder_paths.folder_names_and_paths:
        return
    folder_paths.add_model_folder_path(WEIGHTS_FOLDER, os.path.join(folder_paths.models_dir, WEIGHTS_FOLDER))


def weights_dir(backend: str) -> Path | None:
    """The ComfyUI model folder to look in first for `backend`'s weights files (an ensemble:
    any backend's): the first registered folder holding one of them, else the first registered
    one (so that a missing file's message names it); None outside ComfyUI."""
    from mft_propagate.weights import WEIGHT_FILES

    folder_paths = _folder_paths()
    if folder_paths is None:
        return None
    register_weights_folder()
    folders = [Path(f) for f in folder_paths.get_folder_paths(WEIGHTS_FOLDER)]
    wanted = [f.name for f in WEIGHT_FILES.values() if backend == "ensemble" or f.backend == backend]
    for folder in folders:
        if any((folder / name).is_file() for name in wanted):
            return folder
    return folders[0] if folders else None


def output_folder(text: str) -> Path:
    """A folder the user typed for outputs: absolute (or ~) as given, relative inside ComfyUI's
    output folder (the working directory outside ComfyUI)."""
    if not text.strip():
        raise UsageError("the folder is empty; give a folder name (relative names go into ComfyUI's output folder).")
    path = Path(os.path.expanduser(text.strip()))
    folder_paths = _folder_paths()
    if path.is_absolute() or folder_paths is None:
        return path
    return Path(folder_paths.get_output_directory()) / path


def input_path(text: str) -> Path:
    """A path the user typed for an input: absolute (or ~) as given; a relative one inside
    ComfyUI's input folder when it is there, else as given (relative to the working directory)."""
    if not text.strip():
        raise UsageError("the path is empty; give a video file, an image sequence pattern or a folder of frames.")
    path = Path(os.path.expanduser(text.strip()))
    folder_paths = _folder_paths()
    if path.is_absolute() or folder_paths is None:
        return path
    from mft_propagate.frames.sequence import is_pattern

    inside = Path(folder_paths.get_input_directory()) / path
    found = inside.exists() or (is_pattern(str(path)) and inside.parent.is_dir())
    return inside if found else path


def scratch_folder(prefix: str) -> Path:
    """A new empty folder for files a node hands to the next (flows read per frame): in
    ComfyUI's temp folder, else the system's."""
    folder_paths = _folder_paths()
    base = Path(folder_paths.get_temp_directory()) if folder_paths is not None else Path(tempfile.gettempdir())
    base.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=prefix, dir=base))


def torch_device(choice: str) -> str:
    """The device a node runs on: 'auto' is ComfyUI's (model management) inside ComfyUI, the
    library's choice outside; 'cpu', 'cuda', 'mps' as chosen, checked here in the node's terms."""
    import torch

    if choice not in DEVICES:
        raise UsageError(f"unknown device '{choice}'; choose one of {', '.join(DEVICES)}.")
    if choice == "auto":
        try:
            from comfy.model_management import get_torch_device
        except ImportError:
            return "auto"
        return str(get_torch_device())
    available = {"cpu": True, "cuda": torch.cuda.is_available(), "mps": torch.backends.mps.is_available()}[choice]
    if not available:
        raise UsageError(f"the node's device is set to {choice} but this machine has no such GPU; set device to auto or cpu.")
    return choice


# Command-line options in library messages -> the node inputs that set the same thing.
_OPTIONS = {
    "--device": "device",
    "--precision": "precision",
    "--scale": "scale",
    "--ref": "reference",
    "--frames": "first_frame / last_frame",
    "--occlusion-threshold": "occlusion_threshold",
    "--softness": "softness",
    "--overwrite": "overwrite",
    "--out": "folder",
    "--weights": f"ComfyUI's models/{WEIGHTS_FOLDER} folder",
    "--quality": "quality",
    "--strategy": "strategy",
    "--backend": "backend",
    "--colorspace": "colorspace",
}
_OPTION = re.compile(r"(?<![\w-])(" + "|".join(re.escape(o) for o in sorted(_OPTIONS, key=len, reverse=True)) + r")(?![\w-])")


def in_node_terms(message: str) -> str:
    """A library message with its command-line options named as the node inputs that set them
    ('pass --overwrite' -> 'switch overwrite on', 'a larger --scale' -> 'a larger scale')."""
    message = message.replace("pass --overwrite", "switch overwrite on")
    return _OPTION.sub(lambda m: _OPTIONS[m.group(1)], message)


@contextlib.contextmanager
def node_errors() -> Iterator[None]:
    """Re-raise a UsageError from the library in the node's terms (one sentence, as ComfyUI shows it)."""
    try:
        yield
    except UsageError as exc:
        raise UsageError(in_node_terms(str(exc))) from None
