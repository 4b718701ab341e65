"""MFT_SOURCE: a shot handed between nodes as a lazy handle, decoded frame by frame where it
is used, as the command line decodes it; and an IMAGE batch seen as the same kind of source."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mft_propagate.errors import UsageError
from mft_propagate.frames import FrameSource

SOURCE_TYPE = "MFT_SOURCE"
IMAGE_BATCH = "ComfyUI IMAGE batch"


@dataclass(frozen=True)
class SourceHandle:
    """A video or image sequence, restricted to source frames frames = (A, B) (inclusive).

    Nothing is decoded until `open()`; frame_numbers, height, width and fps describe the range
    (fps None when unknown)."""

    path: Path
    frames: tuple[int, int]
    frame_numbers: tuple[int, ...]
    height: int
    width: int
    fps: float | None

    def open(self) -> FrameSource:
        """The range as a lazy FrameSource of (H, W, 3) uint8 RGB."""
        from mft_propagate.frames import open_source

        return open_source(self.path, frames=self.frames)

    def __len__(self) -> int:
        return len(self.frame_numbers)


class ImageBatchSource(FrameSource):
    """An IMAGE batch (B, H, W, C) float32 in [0, 1] as a FrameSource: each frame becomes
    (H, W, 3) uint8 RGB only when read (alpha dropped, grey repeated), so tracking a batch
    holds a few converted frames at a time, not a second copy of the batch.

    frame_numbers: first_frame_number + index; path: what the headers record as the source
    (`label`, e.g. the clip the batch was loaded from); name: the EXR file name stem."""

    def __init__(self, images: torch.Tensor, first_frame_number: int = 0, label: str = "", name: str = "shot"):
        if images.ndim != 4 or images.shape[0] == 0:
            raise UsageError(f"expected an IMAGE batch (B, H, W, C) with at least one image, got a tensor of shape {tuple(images.shape)}.")
        super().__init__(capacity=2)
        self.images = images
        self.path = Path(label.strip() or IMAGE_BATCH)
        self.files = []
        self.name = name
        self.height, self.width = int(images.shape[1]), int(images.shape[2])
        self.fps = None
        self.frame_numbers = list(range(first_frame_number, first_frame_number + int(images.shape[0])))

    def _load(self, index: int) -> np.ndarray:
        image = self.images[index]
        rgb = image[..., :3] if image.shape[-1] >= 3 else image[..., :1].expand(*image.shape[:2], 3)
        frame = (rgb.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8).cpu().numpy()
        return np.ascontiguousarray(frame)
