"""The `mft-propagate` command: `mft-propagate SOURCE --ref N --out DIR` and its subcommands."""
from __future__ import annotations

import argparse
import contextlib
import difflib
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Iterator

from . import __version__
from .commands import bench, evaluate, farm, info, points, track, warp, weights
from .errors import UsageError
from .memory import return_large_buffers

# The commands, in the order `--help` lists them. Each module defines `register(subparsers)`,
# adding its subcommand(s) with `set_defaults(run=callable(args) -> int)`, and imports its
# heavy dependencies inside the run function so that `--help` stays fast.
COMMANDS = (track, info, weights, warp, points, evaluate, bench, farm)
DEFAULT_COMMAND = "track"


class _Parser(argparse.ArgumentParser):
    """argparse's own complaints (a missing option, a value outside its choices) become one
    sentence with exit status 2 like every other user mistake, instead of usage plus error."""

    def error(self, message: str):
        raise UsageError(f"{message}; see `{self.prog} --help`.")


def build_parser() -> argparse.ArgumentParser:
    """The `mft-propagate` parser with every command of COMMANDS."""
    return _build()[0]


def _build() -> tuple[argparse.ArgumentParser, list[str]]:
    """The parser and the names of its subcommands."""
    parser = _Parser(
        prog="mft-propagate",
        description="Track every pixel of a reference frame through a shot (MFT) and write per-frame OpenEXR flows. "
        "`mft-propagate SOURCE --ref N --out DIR` is short for `mft-propagate track SOURCE ...`.",
    )
    parser.add_argument("--version", action="version", version=f"mft-propagate {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        command.register(subparsers)
    return parser, list(subparsers.choices)


def _with_command(argv: list[str], commands: list[str]) -> list[str]:
    """argv with the default command put first where it names none (`mft-propagate shot.mp4
    ...`); UsageError for a word that is close to a command and is no file (`mft-propagate
    wrap flows/`), which would otherwise be tracked as a source that does not exist."""
    if not argv or argv[0].startswith("-") or argv[0] in commands:
        return argv
    close = difflib.get_close_matches(argv[0], commands, n=1)
    if close and not Path(argv[0]).exists():
        raise UsageError(f"unknown command '{argv[0]}' (did you mean {close[0]}?); the commands are: {', '.join(commands)}.")
    return [DEFAULT_COMMAND, *argv]


class Terminated(KeyboardInterrupt):
    """SIGTERM (what farm managers and `kill` send to cancel a task), handled like Ctrl-C."""


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """While the command runs, SIGTERM raises Terminated in the main thread, so that every
    `finally` and every atomic write cleans up as on Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum, frame):
        raise Terminated

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return_large_buffers()  # the command line's process is ours: keep long 4K runs flat (memory.py)
    parser, commands = _build()
    with _sigterm_as_interrupt():
        try:
            args = parser.parse_args(_with_command(argv, commands))  # inside: option types raise UsageError too
            if args.command is None:
                parser.print_help()
                return 2
            return int(args.run(args) or 0)
        except UsageError as exc:
            print(f"mft-propagate: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt as exc:
            print("mft-propagate: interrupted; every file written is complete and no partial file was left.", file=sys.stderr)
            return 128 + signal.SIGTERM if isinstance(exc, Terminated) else 130
        except BrokenPipeError:
            # The reader of our output went away (`... | head -1`): not an error. Standard output
            # goes to /dev/null so that the flush at exit does not fail again.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0


if __name__ == "__main__":
    sys.exit(main())
