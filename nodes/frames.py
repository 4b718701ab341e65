"""Nodes: open a video or an image sequence as a lazy MFT_SOURCE, and decode one as IMAGE."""
from __future__ import annotations


import torch

from mft_propagate.errors import UsageError

from .comfy import CATEGORY, input_path, node_errors
from .progress import Progress
from .source import SOURCE_TYPE, SourceHandle

_PATH_TIP = (
    "video file, image sequence (shot.%04d.exr, shot.####.png) or folder of frames; "
    "a relative path is looked up in ComfyUI's input folder"
)


class MFTLoadFrames:
    """A video (through PyAV) or an image sequence (through OpenImageIO) as MFT_SOURCE: a
    handle that MFT Track decodes frame by frame, as the command line does, so a shot of any
    length costs a few frames of memory. MFT Frames To IMAGE decodes it for other nodes."""

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {
                "path": ("STRING", {"default": "", "tooltip": _PATH_TIP}),
                "first_frame": ("INT", {"default": -1, "min": -1, "max": 10_000_000, "tooltip": "first source frame number to use (videos count from 0, sequences use the numbers in the file names); -1: the shot's first"}),
                "last_frame": ("INT", {"default": -1, "min": -1, "max": 10_000_000, "tooltip": "last source frame number to use; -1: the shot's last"}),
            }
        }

    RETURN_TYPES = (SOURCE_TYPE, "INT", "FLOAT", "INT")
    RETURN_NAMES = ("source", "first_frame_number", "fps", "frame_count")
    OUTPUT_TOOLTIPS = (
        "the shot, decoded on demand (connect to MFT Track, MFT Warp To Video or MFT Frames To IMAGE)",
        "source frame number of the first frame used",
        "frames per second (0 when the source does not say)",
        "number of frames used",
    )
    FUNCTION = "load"
    CATEGORY = CATEGORY
    DESCRIPTION = "Open a video or an image sequence without decoding it (frames at source resolution, RGB)."

    @classmethod
    def IS_CHANGED(cls, path, first_frame, last_frame):
        # Re-run when the file (or the folder of a sequence) changes on disk.
        try:
            target = input_path(path)
        except UsageError:
            return ""
        probe = target if target.exists() else target.parent
        return f"{probe.stat().st_mtime_ns if probe.exists() else 0}:{first_frame}:{last_frame}"

    def load(self, path: str, first_frame: int, last_frame: int):
        from mft_propagate.frames import open_source

        with node_errors():
            where = input_path(path)
            shot = open_source(where)
            numbers = list(shot.frame_numbers)
            first = numbers[0] if first_frame < 0 else first_frame
            last = numbers[-1] if last_frame < 0 else last_frame
            chosen = [n for n in numbers if first <= n <= last]
            if not chosen:
                raise UsageError(
                    f"{path} has frames {numbers[0]}-{numbers[-1]}, none in {first}-{last}; set first_frame and last_frame inside the shot."
                )
            fps = float(shot.fps) if getattr(shot, "fps", None) else None
            handle = SourceHandle(where, (chosen[0], chosen[-1]), tuple(chosen), shot.height, shot.width, fps)
        return (handle, int(chosen[0]), fps or 0.0, len(chosen))


class MFTFramesToImages:
    """Decodes an MFT_SOURCE as an IMAGE batch, for nodes that take IMAGE. An IMAGE batch is
    float32 (4 bytes per channel: about 11 MB a 720p frame), so decode short ranges only."""

    @classmethod
    def INPUT_TYPES(cls):
        return {
            "required": {
                "source": (SOURCE_TYPE, {"tooltip": "the shot from MFT Load Frames"}),
            },
            "optional": {
                "first_frame": ("INT", {"default": -1, "min": -1, "max": 10_000_000, "tooltip": "first source frame number to decode; -1: the source's first"}),
                "last_frame": ("INT", {"default": -1, "min": -1, "max": 10_000_000, "tooltip": "last source frame number to decode; -1: the source's last"}),
            },
        }

    RETURN_TYPES = ("IMAGE", "INT")
    RETURN_NAMES = ("images", "first_frame_number")
    FUNCTION = "decode"
    CATEGORY = CATEGORY
    DESCRIPTION = "Decode frames of an MFT source into an IMAGE batch (RGB, [0, 1])."

    def decode(self, source: SourceHandle, first_frame: int = -1, last_frame: int = -1):
        with node_errors():
            numbers = list(source.frame_numbers)
            first = numbers[0] if first_frame < 0 else first_frame
            last = numbers[-1] if last_frame < 0 else last_frame
            chosen = [i for i, n in enumerate(numbers) if first <= n <= last]
            if not chosen:
                raise UsageError(
                    f"{source.path} is loaded with frames {numbers[0]}-{numbers[-1]}, none in {first}-{last}; "
                    "set first_frame and last_frame inside them."
                )
            frames = source.open()
            progress = Progress(len(chosen))
            images = torch.empty(len(chosen), source.height, source.width, 3, dtype=torch.float32)
            for slot, index in enumerate(chosen):
                images[slot] = torch.from_numpy(frames[index]).float() / 255.0
                progress(slot + 1, len(chosen))
        return (images, int(numbers[chosen[0]]))
