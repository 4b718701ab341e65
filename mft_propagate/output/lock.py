"""One writer per output folder.

The lock is the file `.mft-propagate.lock` in the folder, holding the owner's pid, with an
exclusive `flock` on it while the owner runs. The kernel drops the flock when its process
dies however it dies, so a lock file left by a killed run is stale by construction: the next
run takes it over. The owner deletes the file when it is done.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

from ..errors import UsageError

LOCK_NAME = ".mft-propagate.lock"


class FolderLock:
    """Holds the lock of `folder` (which must exist) between acquire() and release(); also a
    context manager. acquire() raises UsageError when another live run holds it."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._descriptor: int | None = None

    def acquire(self) -> "FolderLock":
        while True:
            try:
                descriptor = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise UsageError(f"cannot lock the output folder {self.folder} ({exc.strerror or exc}); check that it can be written.") from None
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = _read_pid(descriptor)
                os.close(descriptor)
                raise UsageError(
                    f"another mft-propagate run (pid {owner or 'unknown'}) is writing to {self.folder}; "
                    "wait for it to finish or choose another --out."
                ) from None
            except OSError as exc:
                os.close(descriptor)
                raise UsageError(f"cannot lock the output folder {self.folder} ({exc.strerror or exc}); use a local folder for --out.") from None
            if _same_file(descriptor, self.path):
                break
            # The previous owner deleted the file between our open and our flock: lock the new one.
            os.close(descriptor)
        os.ftruncate(descriptor, 0)
        os.write(descriptor, f"{os.getpid()}\n".encode())
        self._descriptor = descriptor
        return self

    def release(self) -> None:
        if self._descriptor is None:
            return
        # Deleted while still locked, so that nobody can lock this file after we let go of it.
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(self._descriptor)
        self._descriptor = None

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_pid(descriptor: int) -> int | None:
    try:
        return int(os.pread(descriptor, 32, 0).decode().strip())
    except (OSError, ValueError):
        return None


def _same_file(descriptor: int, path: Path) -> bool:
    try:
        return os.fstat(descriptor).st_ino == os.stat(path).st_ino
    except FileNotFoundError:
        return False
