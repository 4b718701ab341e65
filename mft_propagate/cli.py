"""The `mft-propagate` command: `mft-propagate SOURCE --ref N --out DIR` and its subcommands."""
from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
from typing import Iterator

from . import __version__
from .errors import UsageError

# Each module defines `register(subparsers)`, adding its subcommand(s) with
# `set_defaults(run=callable(args) -> int)`. Modules import their heavy dependencies inside
# the run function so that `--help` stays fast.
COMMAND_MODULES = (
    "mft_propagate.commands.track",
    "mft_propagate.commands.info",
    "mft_propagate.commands.weights",
    "mft_propagate.commands.warp",
    "mft_propagate.commands.points",
    "mft_propagate.commands.evaluate",
    "mft_propagate.commands.bench",
    "mft_propagate.commands.farm",
)
DEFAULT_COMMAND = "track"


class _Parser(argparse.ArgumentParser):
    """argparse's own complaints (a missing option, a value outside its choices) become one
    sentence with exit status 2 like every other user mistake, instead of usage plus error."""

    def error(self, message: str):
        raise UsageError(f"{message}; see `{self.prog} --help`.")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mft-propagate",
        description="Track every pixel of a reference frame through a shot (MFT) and write per-frame OpenEXR flows. "
        "`mft-propagate SOURCE --ref N --out DIR` is short for `mft-propagate track SOURCE ...`.",
    )
    parser.add_argument("--version", action="version", version=f"mft-propagate {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name).register(subparsers)
    return parser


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
    parser = build_parser()
    commands = set(parser._subparsers._group_actions[0].choices)  # the registered subcommand names
    if argv and argv[0] not in commands and not argv[0].startswith("-"):
        argv.insert(0, DEFAULT_COMMAND)
    with _sigterm_as_interrupt():
        try:
            args = parser.parse_args(argv)  # inside: option types raise UsageError too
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
