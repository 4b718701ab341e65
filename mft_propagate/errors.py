"""The one exception type for mistakes a user can act on."""


class UsageError(Exception):
    """A user mistake (bad file, bad option, missing weights, full disk).

    The message is one sentence that names the file or value and what to do; the CLI prints
    it and exits with status 2. Internal bugs are never raised as UsageError.
    """


def one_line(message: str, default: str = "no reason given") -> str:
    """A library's message (often several lines, repeating itself) as one line for a
    UsageError sentence: its first non-empty line without a trailing period, or `default`."""
    lines = [line.strip() for line in message.splitlines() if line.strip()]
    return lines[0].rstrip(".") if lines else default
