"""Node: load a video or an image sequence as an IMAGE batch."""
from __future__ import annotations

import os
from pathlib import Path

import torch

from mft_propagate.errors import UsageError

from .progress import Progress


class MFTLoadFrames:
    """A video (through PyAV) or an image sequence (through OpenImageIO) as IMAGE, with the
    source frame number of its first frame and its frame rate."""

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {
                "path": ("STRING", {"default": "", "tooltip": "video file, image sequence (shot.%04d.exr, shot.####.png) or folder of frames"}),
                "first_frame": ("INT", {"default": -1, "min": -1, "max": 10_000_000, "tooltip": "first source frame number to load; -1: the shot's first"}),
                "last_frame": ("INT", {"default": -1, "min": -1, "max": 10_000_000, "tooltip": "last source frame number to load; -1: the shot's last"}),
            }
        }

    RETURN_TYPES = ("IMAGE", "INT", "FLOAT")
    RETURN_NAMES = ("images", "first_frame_number", "fps")
    FUNCTION = "load"
    CATEGORY = "MFT"
    DESCRIPTION = "Load a video or an image sequence (frames decoded at source resolution, RGB)."

    @classmethod
    def IS_CHANGED(cls, path, first_frame, last_frame):
        # Re-run when the file (or the folder of a sequence) changes on disk.
        target = Path(path)
        probe = target if target.exists() else target.parent
        return f"{probe.stat().st_mtime_ns if probe.exists() else 0}:{first_frame}:{last_frame}"

    def load(self, path: str, first_frame: int, last_frame: int):
        from mft_propagate.frames import open_source

        source = open_source(Path(os.path.expanduser(path.strip())))
        numbers = list(source.frame_numbers)
        first = numbers[0] if first_frame < 0 else first_frame
        last = numbers[-1] if last_frame < 0 else last_frame
        indices = [i for i, n in enumerate(numbers) if first <= n <= last]
        if not indices:
            raise UsageError(
                f"{path} has frames {numbers[0]}-{numbers[-1]}, none in {first}-{last}; choose a range inside the shot."
            )
        progress = Progress(len(indices))
        images = torch.empty(len(indices), source.height, source.width, 3, dtype=torch.float32)
        for slot, index in enumerate(indices):
            images[slot] = torch.from_numpy(source[index]).float() / 255.0
            progress(slot + 1, len(indices))
        fps = float(source.fps) if getattr(source, "fps", None) else 0.0
        return (images, int(numbers[indices[0]]), fps)
