"""The output folder of a run: never a folder of the inputs, one writer at a time, and the
files an earlier run left there replaced (--overwrite), kept when made with the same settings
(--resume) or refused."""
from __future__ import annotations

import contextlib
import glob
import os
from pathlib import Path
from typing import Iterable, Iterator

from ..errors import UsageError
from .atomic import remove_stale_temporaries
from .exr import PREFIX, first_difference, read_header
from .frame import FrameInfo
from .lock import FolderLock


def refuse_input_folder(folder: str | os.PathLike, inputs: Iterable[str | os.PathLike], option: str = "--out") -> None:
    """UsageError when `folder` (an output folder) is the folder of any of the input files:
    what is written there could replace them, or mix with them."""
    target = Path(folder).resolve()
    for file in inputs:
        if Path(file).resolve().parent == target:
            raise UsageError(
                f"{option} {folder} holds the input {Path(file).name}; write to another folder so that the inputs are never overwritten."
            )


def refuse_input_files(outputs: Iterable[str | os.PathLike], inputs: Iterable[str | os.PathLike], option: str) -> None:
    """UsageError when an output file would replace an input file."""
    sources = {Path(file).resolve() for file in inputs}
    for output in outputs:
        if Path(output).resolve() in sources:
            raise UsageError(f"{option} {output} is one of the inputs; write to another file so that the inputs are never overwritten.")


@contextlib.contextmanager
def claim_output(folder: Path, name: str, info: FrameInfo, overwrite: bool, resume: bool) -> Iterator[Path]:
    """Hold the output folder of the run whose files are `<name>.<frame>.exr` with header `info`.

    Creates the folder, takes its lock (output.lock), removes temporary files of writers that
    died, and checks what an earlier run left: files are refused unless `overwrite` or
    `resume`; with `resume` alone, complete files made with other settings are refused.
    A folder this call created is removed again when the run fails before writing into it.
    """
    folder = Path(folder)
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create the output folder {folder} ({exc.strerror or exc}); choose another --out.") from None
    if not os.access(folder, os.W_OK):
        raise UsageError(f"the output folder {folder} cannot be written; choose another --out.")
    try:
        with FolderLock(folder):
            remove_stale_temporaries(folder)
            _check_existing(folder, name, info, overwrite, resume)
            yield folder
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only succeeds when the run left nothing there
        raise


def _check_existing(folder: Path, name: str, info: FrameInfo, overwrite: bool, resume: bool) -> None:
    existing = sorted(folder.glob(f"{glob.escape(name)}.*.exr"))
    if not existing or overwrite:
        return
    if not resume:
        raise UsageError(
            f"{folder} already holds {len(existing)} output file(s) such as {existing[0].name}; pass --overwrite to replace them."
        )
    for path in existing:
        try:
            found, _ = read_header(path)
        except UsageError:
            continue  # incomplete or foreign: it is written again
        difference = first_difference(found, info)
        if difference is not None:
            key, theirs, ours = difference
            raise UsageError(
                f"{path} was made with other settings ({PREFIX}{key} {theirs!r}, this run {ours!r}); "
                "pass --overwrite to replace such frames, or choose another --out."
            )
