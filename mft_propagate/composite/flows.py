"""A folder of per-frame flow EXRs, checked to be one complete shot before anything is warped."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import UsageError
from ..output.exr import LAYERS, PREFIX, first_difference, frame_path, layer_names, read_frame, read_header
from ..output.frame import FlowFrame

_NAME = re.compile(r"^(?P<name>[^.].*)\.(?P<frame>\d+)\.exr$")


@dataclass
class FlowsFolder:
    """The EXR sequence `folder/<name>.<frame>.exr` of one tracking run.

    frame_numbers: the source frame numbers it covers, ascending, without gaps; height, width:
    the shot's size; reference_frame, backend, source, occlusion_threshold, layers (the EXR
    layers the run wrote, output.exr.LAYERS): from the files' mftPropagate/* attributes,
    identical in all of them.
    """

    folder: Path
    name: str
    frame_numbers: list[int]
    reference_frame: int
    backend: str
    source: str
    occlusion_threshold: float
    height: int
    width: int
    layers: tuple[str, ...] = tuple(LAYERS)

    @classmethod
    def open(cls, folder: Path | str) -> "FlowsFolder":
        """Scan and check a flows folder (headers only).

        Raises UsageError when the folder is missing or holds no flows, holds several shots,
        misses frames inside its range or the reference frame, when a file is truncated, or
        when a file's attributes or size disagree with the others' (a file from another run
        or shot).
        """
        folder = Path(folder)
        if not folder.is_dir():
            raise UsageError(f"the flows folder {folder} does not exist; pass the --out folder of `mft-propagate track`.")
        by_name: dict[str, dict[int, Path]] = {}
        for path in folder.iterdir():
            match = _NAME.match(path.name)
            if match and path.is_file():
                by_name.setdefault(match["name"], {})[int(match["frame"])] = path
        if not by_name:
            raise UsageError(f"{folder} holds no flow files (<name>.<frame>.exr); run `mft-propagate track ... --out {folder}` first.")
        if len(by_name) > 1:
            raise UsageError(
                f"{folder} holds the flows of several shots ({', '.join(sorted(by_name))}); keep one shot per folder."
            )
        name, files = next(iter(by_name.items()))
        numbers = sorted(files)
        missing = sorted(set(range(numbers[0], numbers[-1] + 1)) - set(numbers))
        if missing:
            raise UsageError(
                f"{folder} is missing frame(s) {_ranges(missing)} of {name} {numbers[0]}-{numbers[-1]}; "
                "re-run the tracker for them (e.g. with --resume)."
            )

        first, size = read_header(files[numbers[0]])
        for number in numbers:
            path = files[number]
            header, header_size = (first, size) if number == numbers[0] else read_header(path)
            if header.frame != number:
                raise UsageError(f"{path} says it holds frame {header.frame}, not {number}; the file was renamed or copied from elsewhere.")
            difference = first_difference(header, first)
            if difference is not None:
                key, theirs, ours = difference
                raise UsageError(
                    f"{path} comes from another tracking run ({PREFIX}{key} is {theirs!r}, "
                    f"not {ours!r} as in {files[numbers[0]].name}); keep one run per folder."
                )
            if header_size != size:
                raise UsageError(
                    f"{path} is {_size(header_size)} but {files[numbers[0]].name} is {_size(size)}; the folder mixes shots."
                )
        if first.reference_frame not in files:
            raise UsageError(
                f"{folder} lacks the reference frame {first.reference_frame} of {name} (it has {numbers[0]}-{numbers[-1]}); "
                "keep the whole tracked range together."
            )
        return cls(
            folder=folder,
            name=name,
            frame_numbers=numbers,
            reference_frame=first.reference_frame,
            backend=first.backend,
            source=first.source,
            occlusion_threshold=first.occlusion_threshold,
            height=size[0],
            width=size[1],
            layers=layer_names(first.layers),
        )

    def require(self, layers: tuple[str, ...], use: str) -> None:
        """UsageError naming `use` (e.g. 'warp --mode flow') when the run wrote none of some of `layers`."""
        missing = [layer for layer in layers if layer not in self.layers]
        if missing:
            raise UsageError(
                f"the flows in {self.folder} were written with --layers {','.join(self.layers)}; {use} needs "
                f"{', '.join(missing)} too, so track again with --layers {','.join(sorted(set(self.layers) | set(missing), key=list(LAYERS).index))}."
            )

    def __len__(self) -> int:
        return len(self.frame_numbers)

    def path(self, frame_number: int) -> Path:
        return frame_path(self.folder, self.name, frame_number)

    def read(self, frame_number: int) -> FlowFrame:
        """The frame's flows, STMap and header (float32 CPU tensors)."""
        return read_frame(self.path(frame_number))


def _size(size: tuple[int, int]) -> str:
    return f"{size[1]}x{size[0]}"


def _ranges(numbers: list[int]) -> str:
    """[3, 4, 5, 9] -> '3-5, 9' (at most the first five runs)."""
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][1] + 1:
            runs[-1][1] = n
        else:
            runs.append([n, n])
    text = [f"{a}-{b}" if a != b else f"{a}" for a, b in runs[:5]]
    return ", ".join(text) + (", ..." if len(runs) > 5 else "")
