"""Writing a file so that it either appears complete or not at all.

Every file mft-propagate writes goes through here: it is written under a hidden temporary
name in its destination folder (`.<name>.<pid>-<token>.tmp`: the writer's pid, and a token
that tells threads apart), flushed to the disk and renamed over the destination. The name
ends in `.tmp`, so that no glob for finished files (`*.exr`, `*.npy`) ever matches it;
writers that pick a format by extension are told the format instead. Whatever interrupts the writer removes
the temporary file; only a hard kill can leave one behind, and `remove_stale_temporaries`
clears those of writers that are no longer running.
"""
from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
from pathlib import Path
from typing import Callable

from ..errors import UsageError

# The longest file name (bytes) the common file systems accept.
NAME_MAX = 255
_TEMPORARY = re.compile(r"^\..*\.(?P<pid>\d+)-[0-9a-f]{8}\.tmp$")


def temporary_path(path: Path) -> Path:
    """A fresh hidden temporary name for `path`, in its folder, at most NAME_MAX bytes long
    (a long name is shortened: it only has to be unique, not readable)."""
    tail = f".{os.getpid()}-{secrets.token_hex(4)}.tmp"
    name = path.name
    while name and len(f".{name}{tail}".encode()) > NAME_MAX:
        name = name[: len(name) - 8]
    return path.with_name(f".{name}{tail}")


class AtomicFile:
    """A file being written: write to `temporary`, then `commit()` or `discard()`.

    For writers that produce a file over time (a movie); everything else uses atomic_write.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _cannot_write(self.path, exc) from None
        self.temporary = temporary_path(self.path)

    def commit(self) -> Path:
        """Flush the temporary file to the disk and rename it over `path`; returns `path`."""
        try:
            descriptor = os.open(self.temporary, os.O_RDONLY)
            try:
                os.fsync(descriptor)
            finally:
                os.close(descriptor)
            os.replace(self.temporary, self.path)
        except OSError as exc:
            self.discard()
            raise _cannot_write(self.path, exc) from None
        return self.path

    def discard(self) -> None:
        """Remove the temporary file (nothing is left at `path` by this writer)."""
        with contextlib.suppress(OSError):
            os.unlink(self.temporary)


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """write(temporary) fills a temporary file, which then replaces `path`; returns `path`.

    Any exception (also Ctrl-C or SIGTERM) removes the temporary file; an OSError becomes a
    UsageError naming `path` (a full disk, a read-only or missing folder, a name too long).
    """
    file = AtomicFile(path)
    try:
        write(file.temporary)
    except OSError as exc:
        file.discard()
        raise _cannot_write(file.path, exc) from None
    except BaseException:
        file.discard()
        raise
    return file.commit()


def _cannot_write(path: Path, exc: OSError) -> UsageError:
    reason = exc.strerror or str(exc)
    if exc.errno == errno.ENAMETOOLONG:
        return UsageError(f"cannot write {path}: its name is longer than the file system allows; use a shorter name.")
    return UsageError(f"cannot write {path}: {reason}; check the folder, its permissions and free disk space.")


def pid_alive(pid: int) -> bool:
    """Whether a process with this id runs on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    return True


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Delete the temporary files in `folder` (not below it) whose writer no longer runs:
    what a hard-killed run leaves. Returns the files removed."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = _TEMPORARY.match(entry.name)
        if match is None or pid_alive(int(match["pid"])):
            continue
        with contextlib.suppress(OSError):
            entry.unlink()
            removed.append(entry)
    return removed
