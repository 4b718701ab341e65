"""Nodes: save MFT_FLOWS as an EXR sequence, read such a sequence back, and the occlusion as MASK."""
from __future__ import annotations

import os
import shutil

import torch

from mft_propagate.errors import UsageError

from .comfy import CATEGORY, node_errors, output_folder
from .flows import FLOWS_TYPE, FlowSequence
from .progress import Progress


class MFTWriteFlows:
    """Saves the flows as OUT/<name>.<frame>.exr: copies of the EXRs MFT Track wrote (flows,
    occlusion, variance, STMap and the mftPropagate/* attributes), byte for byte the files
    `mft-propagate track` writes."""

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {
                "flows": (FLOWS_TYPE, {"tooltip": "flows from MFT Track or MFT Read Flows"}),
                "folder": ("STRING", {"default": "mft_flows", "tooltip": "output folder; a relative folder is inside ComfyUI's output folder"}),
                "name": ("STRING", {"default": "shot", "tooltip": "file name stem: <name>.<frame>.exr"}),
                "overwrite": ("BOOLEAN", {"default": False, "tooltip": "replace files of these names that already exist"}),
            }
        }

    RETURN_TYPES = ("STRING",)
    RETURN_NAMES = ("folder",)
    OUTPUT_TOOLTIPS = ("the folder written, as an absolute path",)
    FUNCTION = "write"
    CATEGORY = CATEGORY
    OUTPUT_NODE = True
    DESCRIPTION = "Save the flows as a per-frame multichannel OpenEXR sequence for compositors."

    def write(self, flows: FlowSequence, folder: str, name: str, overwrite: bool):
        from mft_propagate.output.atomic import atomic_write
        from mft_propagate.output.exr import frame_path

        with node_errors():
            out = output_folder(folder)
            stem = name.strip()
            if not stem or "/" in stem or os.sep in stem:
                raise UsageError(f"the name '{name}' cannot be a file name stem; use letters, digits, '_' or '-'.")
            targets = [frame_path(out, stem, number) for number in flows.frame_numbers]
            if out.resolve() == flows.path.resolve() and [t.name for t in targets] == [f.name for f in flows.files()]:
                return (str(out.resolve()),)  # already there under these names
            existing = [p for p in targets if p.exists()]
            if existing and not overwrite:
                raise UsageError(f"{existing[0]} already exists ({len(existing)} of the files do); switch overwrite on to replace them.")
            progress = Progress(len(flows))
            for done, (source, target) in enumerate(zip(flows.files(), targets), start=1):
                atomic_write(target, lambda temporary, source=source: shutil.copyfile(source, temporary))
                progress(done, len(targets))
        return (str(out.resolve()),)


class MFTReadFlows:
    """Opens a folder of flow EXRs (from `mft-propagate track` or MFT Write Flows) as
    MFT_FLOWS, after checking that it is one complete shot; frames are read where used."""

    @classmethod
    def INPUT_TYPES(cls):
        return {"required": {"folder": ("STRING", {"default": "", "tooltip": "folder holding <name>.<frame>.exr; a relative folder is inside ComfyUI's output folder"})}}

    RETURN_TYPES = (FLOWS_TYPE,)
    RETURN_NAMES = ("flows",)
    OUTPUT_TOOLTIPS = ("the flows, read per frame by the nodes that take them",)
    FUNCTION = "read"
    CATEGORY = CATEGORY
    DESCRIPTION = "Open a per-frame flow EXR sequence (flows, occlusion, STMap)."

    @classmethod
    def IS_CHANGED(cls, folder):
        try:
            path = output_folder(folder)
        except UsageError:
            return ""
        if not path.is_dir():
            return ""
        return ";".join(f"{p.name}:{p.stat().st_mtime_ns}" for p in sorted(path.glob("*.exr")))

    def read(self, folder: str):
        with node_errors():
            return (FlowSequence.open(output_folder(folder)),)


class MFTOcclusionMask:
    """The occlusion of frames of the flows as MASK, on the reference frame's grid: 1 where
    the reference pixel is hidden or outside in that frame. A MASK is float32 in memory
    (about 3.7 MB a 720p frame): take the frames you need."""

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {"flows": (FLOWS_TYPE, {"tooltip": "flows from MFT Track or MFT Read Flows"})},
            "optional": {
                "first_frame": ("INT", {"default": -1, "min": -1, "max": 10_000_000, "tooltip": "first source frame number; -1: the flows' first"}),
                "last_frame": ("INT", {"default": -1, "min": -1, "max": 10_000_000, "tooltip": "last source frame number; -1: the flows' last"}),
            },
        }

    RETURN_TYPES = ("MASK",)
    RETURN_NAMES = ("occlusion",)
    OUTPUT_TOOLTIPS = ("probability that each reference pixel is hidden in each frame (1 = hidden)",)
    FUNCTION = "mask"
    CATEGORY = CATEGORY
    DESCRIPTION = "Per-frame occlusion of the reference frame's pixels as MASK."

    def mask(self, flows: FlowSequence, first_frame: int = -1, last_frame: int = -1):
        with node_errors():
            flows.folder.require(("flow", "occlusion"), "MFT Occlusion Mask")
            numbers = flows.frame_numbers
            first = numbers[0] if first_frame < 0 else first_frame
            last = numbers[-1] if last_frame < 0 else last_frame
            chosen = [i for i, n in enumerate(numbers) if first <= n <= last]
            if not chosen:
                raise UsageError(f"the flows cover frames {numbers[0]}-{numbers[-1]}, none in {first}-{last}; set first_frame and last_frame inside them.")
            masks = torch.empty(len(chosen), flows.height, flows.width)
            progress = Progress(len(chosen))
            for slot, index in enumerate(chosen):
                masks[slot] = flows.frame(index).result.occlusion[0]
                progress(slot + 1, len(chosen))
        return (masks,)
