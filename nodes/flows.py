"""MFT_FLOWS: the value that travels between the tracking, I/O and warp nodes.

It is a handle on a folder of the per-frame flow EXRs (what `mft-propagate track` writes),
read one frame at a time where it is used, so a long shot never sits in memory."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mft_propagate.output.flows import FlowsFolder
from mft_propagate.output.frame import FlowFrame

FLOWS_TYPE = "MFT_FLOWS"


@dataclass(frozen=True)
class FlowSequence:
    """A checked folder of flow EXRs (output.flows.FlowsFolder), indexed 0 .. len - 1 in
    frame order.

    Convention (of each `frame(i)`, see output.frame.FlowFrame):
        - result.flow: (2, H, W) float32, pixels, x first, on the reference grid; the
          reference pixel p shows at p + flow(p) in frame i; pixel centres at integers
        - result.occlusion: (1, H, W) in [0, 1]; result.sigma: (1, H, W) pixels
        - stmap (2, H, W) Nuke (s, t) and stmap_alpha (1, H, W), on frame i's grid
    reference: index of the reference frame; frame_numbers: the source frame number of each index.
    """

    folder: FlowsFolder

    @classmethod
    def open(cls, folder: Path | str) -> "FlowSequence":
        """The flows in `folder`, checked to be one complete run (UsageError otherwise)."""
        return cls(FlowsFolder.open(folder))

    def __len__(self) -> int:
        return len(self.folder)

    @property
    def path(self) -> Path:
        return self.folder.folder

    @property
    def height(self) -> int:
        return self.folder.height

    @property
    def width(self) -> int:
        return self.folder.width

    @property
    def frame_numbers(self) -> list[int]:
        return self.folder.frame_numbers

    @property
    def reference(self) -> int:
        return self.folder.frame_numbers.index(self.folder.reference_frame)

    @property
    def backend(self) -> str:
        return self.folder.backend

    @property
    def source(self) -> str:
        return self.folder.source

    @property
    def occlusion_threshold(self) -> float:
        return self.folder.occlusion_threshold

    def frame(self, index: int) -> FlowFrame:
        """Frame `index` read from its EXR (float32 CPU tensors)."""
        return self.folder.read(self.folder.frame_numbers[index])

    def files(self) -> list[Path]:
        """The EXR files in frame order."""
        return [self.folder.path(n) for n in self.folder.frame_numbers]
