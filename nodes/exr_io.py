"""Nodes: write MFT_FLOWS as the per-frame EXR sequence, and read such a sequence back."""
from __future__ import annotations

import os
from pathlib import Path

import torch

from mft_propagate.errors import UsageError
from mft_propagate.types import PairFlow

from .flows import FLOWS_TYPE, FlowSequence
from .progress import Progress


def _folder(text: str) -> Path:
    if not text.strip():
        raise UsageError("the folder is empty; give the folder of the EXR sequence.")
    return Path(os.path.expanduser(text.strip()))


class MFTWriteFlows:
    """Writes OUT/<name>.<frame>.exr per frame (flows, occlusion, variance, STMap and the
    mftPropagate/* attributes), the same files `mft-propagate track` writes."""

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {
                "flows": (FLOWS_TYPE,),
                "folder": ("STRING", {"default": "", "tooltip": "output folder for the EXR sequence"}),
                "name": ("STRING", {"default": "shot", "tooltip": "file name stem: <name>.<frame>.exr"}),
                "overwrite": ("BOOLEAN", {"default": False}),
            }
        }

    RETURN_TYPES = ("STRING",)
    RETURN_NAMES = ("folder",)
    FUNCTION = "write"
    CATEGORY = "MFT"
    OUTPUT_NODE = True
    DESCRIPTION = "Write the flows as a per-frame multichannel OpenEXR sequence for compositors."

    def write(self, flows: FlowSequence, folder: str, name: str, overwrite: bool):
        from mft_propagate.output.exr import frame_path, write_frame
        from mft_propagate.output.frame import FlowFrame, FrameInfo

        out = _folder(folder)
        stem = name.strip()
        if not stem or "/" in stem or os.sep in stem:
            raise UsageError(f"the name '{name}' cannot be a file name stem; use letters, digits, '_' or '-'.")
        paths = [frame_path(out, stem, number) for number in flows.frame_numbers]
        existing = [p for p in paths if p.exists()]
        if existing and not overwrite:
            raise UsageError(f"{existing[0]} already exists ({len(existing)} of the files do); switch overwrite on to replace them.")
        reference_number = flows.frame_numbers[flows.reference]
        progress = Progress(len(flows))
        for index, path in enumerate(paths):
            result = PairFlow(flows.flow[index], flows.occlusion[index], flows.sigma[index])
            info = FrameInfo(
                frame=flows.frame_numbers[index],
                reference_frame=reference_number,
                backend=flows.backend,
                source=flows.source,
                occlusion_threshold=flows.occlusion_threshold,
            )
            if flows.stmap is not None and flows.stmap_alpha is not None:
                frame = FlowFrame(result, flows.stmap[index], flows.stmap_alpha[index], info)
            else:
                frame = FlowFrame.from_result(result, info)
            write_frame(path, frame)
            progress(index + 1, len(paths))
        return (str(out),)


class MFTReadFlows:
    """Reads a folder of flow EXRs (from `mft-propagate track` or MFT Write Flows) as
    MFT_FLOWS, after checking that it is one complete shot; also the occlusion as MASK."""

    @classmethod
    def INPUT_TYPES(cls):
        return {"required": {"folder": ("STRING", {"default": "", "tooltip": "folder holding <name>.<frame>.exr"})}}

    RETURN_TYPES = (FLOWS_TYPE, "MASK")
    RETURN_NAMES = ("flows", "occlusion")
    FUNCTION = "read"
    CATEGORY = "MFT"
    DESCRIPTION = "Read a per-frame flow EXR sequence back (flows, occlusion, STMap)."

    @classmethod
    def IS_CHANGED(cls, folder):
        path = Path(os.path.expanduser(folder.strip()))
        if not path.is_dir():
            return ""
        return ";".join(f"{p.name}:{p.stat().st_mtime_ns}" for p in sorted(path.glob("*.exr")))

    def read(self, folder: str):
        from mft_propagate.output.flows import FlowsFolder

        sequence = FlowsFolder.open(_folder(folder))
        n, height, width = len(sequence), sequence.height, sequence.width
        flow, occlusion, sigma = torch.zeros(n, 2, height, width), torch.zeros(n, 1, height, width), torch.zeros(n, 1, height, width)
        stmap, stmap_alpha = torch.zeros(n, 2, height, width), torch.zeros(n, 1, height, width)
        progress = Progress(n)
        for index, number in enumerate(sequence.frame_numbers):
            frame = sequence.read(number)
            flow[index], occlusion[index], sigma[index] = frame.result.flow, frame.result.occlusion, frame.result.sigma
            stmap[index], stmap_alpha[index] = frame.stmap, frame.stmap_alpha
            progress(index + 1, n)
        flows = FlowSequence(
            flow=flow,
            occlusion=occlusion,
            sigma=sigma,
            reference=sequence.frame_numbers.index(sequence.reference_frame),
            frame_numbers=list(sequence.frame_numbers),
            backend=sequence.backend,
            occlusion_threshold=sequence.occlusion_threshold,
            source=sequence.source,
            stmap=stmap,
            stmap_alpha=stmap_alpha,
        )
        return (flows, occlusion[:, 0].clone())
