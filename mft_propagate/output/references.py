"""Several reference frames of one shot: the `--ref` list and the output layout.

One reference keeps the ordinary layout (`OUT/<name>.<frame>.exr`); several write each
reference's sequence into its own folder, `OUT/ref0000/`, `OUT/ref0080/` (`reference_folder`),
which `warp` recognises (`reference_folders`).
"""
from __future__ import annotations

import re
from collections import Counter
from pathlib import Path
from typing import Iterable

from ..errors import UsageError

_FOLDER = "ref{:04d}"
_FOLDER_NAME = re.compile(r"^ref(\d{4,})$")


def parse_references(text: str) -> list[int]:
    """'0,80' -> [0, 80]: reference frame numbers, increasing, each once (UsageError otherwise)."""
    items = [item.strip() for item in str(text).split(",")]
    # negative numbers parse: the shot says whether they are frames (--start-number is checked there)
    if not all(re.fullmatch(r"-?\d+", item) for item in items):
        raise UsageError(f"--ref '{text}' is not a list of frame numbers; write e.g. --ref 0 or --ref 0,80.")
    numbers = [int(item) for item in items]
    repeated = sorted(n for n, count in Counter(numbers).items() if count > 1)
    if repeated:
        raise UsageError(f"--ref {text} names frame {repeated[0]} more than once; give each reference frame once.")
    if numbers != sorted(numbers):
        raise UsageError(f"--ref {text} is not in increasing order; write the reference frames in increasing order, e.g. --ref {','.join(map(str, sorted(numbers)))}.")
    return numbers


def check_references(references: Iterable[int], frame_numbers: list[int]) -> None:
    """UsageError naming the first reference that is not a frame of the shot."""
    outside = [n for n in references if n not in set(frame_numbers)]
    if outside:
        raise UsageError(
            f"--ref {outside[0]} is outside the shot, whose frames are {frame_numbers[0]}-{frame_numbers[-1]}; "
            "choose reference frames in that range."
        )


def reference_folder(out_dir: Path | str, reference: int) -> Path:
    """Where the EXRs tracked from `reference` (a source frame number) go: OUT/ref0080/."""
    return Path(out_dir) / _FOLDER.format(reference)


def reference_folders(out_dir: Path | str) -> dict[int, Path]:
    """The reference folders under out_dir (reference frame number -> folder), ascending;
    empty for a single-reference layout."""
    folder = Path(out_dir)
    if not folder.is_dir():
        return {}
    found = {int(m[1]): path for path in folder.iterdir() if path.is_dir() and (m := _FOLDER_NAME.match(path.name))}
    return dict(sorted(found.items()))
