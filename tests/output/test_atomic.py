"""The one atomic writer, the stale-temporary sweep and the output-folder lock."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mft_propagate.errors import UsageError
from mft_propagate.output.atomic import NAME_MAX, atomic_write, remove_stale_temporaries, temporary_path
from mft_propagate.output.lock import LOCK_NAME, FolderLock


def test_a_write_appears_whole_or_not_at_all(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "table.csv"
    assert atomic_write(target, lambda temporary: temporary.write_text("a,b\n")) == target
    assert target.read_text() == "a,b\n" and os.listdir(target.parent) == ["table.csv"]

    def interrupted(temporary: Path) -> None:
        temporary.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, interrupted)
    assert target.read_text() == "a,b\n" and os.listdir(target.parent) == ["table.csv"]


def test_an_os_error_is_one_sentence_naming_the_file(tmp_path: Path) -> None:
    def full(temporary: Path) -> None:
        temporary.write_text("x")
        raise OSError(28, "No space left on device")

    with pytest.raises(UsageError, match=r"cannot write .*out\.exr: No space left on device"):
        atomic_write(tmp_path / "out.exr", full)
    assert os.listdir(tmp_path) == []
    with pytest.raises(UsageError, match="longer than the file system allows"):
        atomic_write(tmp_path / ("x" * 300), lambda temporary: temporary.write_text("x"))


def test_a_temporary_name_fits_and_ends_in_tmp(tmp_path: Path) -> None:
    name = temporary_path(tmp_path / ("a" * 250 + ".exr")).name
    assert len(name) <= NAME_MAX and name.startswith(".") and name.endswith(".tmp") and f".{os.getpid()}-" in name


def test_only_temporaries_of_dead_writers_are_swept(tmp_path: Path) -> None:
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    dead = tmp_path / f".shot.0001.exr.{process.pid}-0123abcd.tmp"
    alive = tmp_path / f".shot.0002.exr.{os.getpid()}-0123abcd.tmp"
    mine = tmp_path / ".notes.tmp"
    for path in (dead, alive, mine):
        path.write_text("x")
    assert remove_stale_temporaries(tmp_path) == [dead]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([alive.name, mine.name])


def test_the_lock_admits_one_holder_and_is_gone_after(tmp_path: Path) -> None:
    with FolderLock(tmp_path):
        assert (tmp_path / LOCK_NAME).read_text() == f"{os.getpid()}\n"
        with pytest.raises(UsageError, match=f"another mft-propagate run \\(pid {os.getpid()}\\)"):
            FolderLock(tmp_path).acquire()
    assert not (tmp_path / LOCK_NAME).exists()
    (tmp_path / LOCK_NAME).write_text("999999\n")  # left by a killed run: no one holds its flock
    with FolderLock(tmp_path):
        assert (tmp_path / LOCK_NAME).read_text() == f"{os.getpid()}\n"
