"""One parser for every backend's settings: quality presets, `--backend-option KEY=VALUE` and
Python dicts all go through `parse_settings`.

A backend's settings are a dataclass with a default for every field; the field's annotation
says how a value is read:
    int              a whole number (an int, or a string of one; not a bool, not 2.5)
    float            a number (or a string of one)
    str              as given
    Size             a size, 'WIDTHxHEIGHT' as everywhere in the package (e.g. 720x540), or one
                     whole number N for N x N; stored as (height, width), like torch's shapes
    Size | None      the same, or None / 'none' / 'off' to switch the pass off
    dict             a mapping (Python callers only, e.g. RoMa's weights_files)
A name the dataclass does not have is a UsageError (with the closest name, so `iteratons`
says "did you mean iterations?"); the dataclass checks ranges in its `__post_init__`, so that
settings made directly in Python are checked too.
"""
from __future__ import annotations

import dataclasses
import difflib
import re
import typing
from typing import Any, Mapping, Optional, TypeVar

from ..errors import UsageError

S = TypeVar("S")
Size = tuple[int, int]
OFF = ("none", "off", "")

_SIZE = re.compile(r"\s*(\d+)\s*(?:[xX]\s*(\d+)\s*)?")


def parse_size(value: Any, what: str, minimum: int = 1) -> Size:
    """(height, width) of a size written 'WIDTHxHEIGHT' or N (N x N), or given as an int N;
    UsageError naming `what` when it is not one or a side is below `minimum` pixels."""
    match = _SIZE.fullmatch(value) if isinstance(value, str) else None
    if match is not None:
        width = int(match[1])
        height = int(match[2]) if match[2] is not None else width
    elif isinstance(value, int) and not isinstance(value, bool):
        width = height = value
    else:
        raise UsageError(f"{what} '{value}' is not a size; write WIDTHxHEIGHT in pixels, e.g. 720x540, or one number for a square.")
    if min(width, height) < minimum:
        raise UsageError(f"{what} '{value}' is too small; use at least {minimum}x{minimum}.")
    return height, width


def format_size(size: Size) -> str:
    """(height, width) -> 'WIDTHxHEIGHT', the form parse_size reads."""
    return f"{size[1]}x{size[0]}"


def setting_names(settings_type: type) -> list[str]:
    """The names a settings dataclass takes, sorted."""
    return sorted(f.name for f in dataclasses.fields(settings_type))


def parse_settings(settings_type: type[S], extra: Mapping[str, Any], backend: str) -> S:
    """`settings_type` (a dataclass) from its defaults overridden by `extra` (name -> value), each
    value read by its field's annotation (see the module docstring); UsageError for an unknown
    name, an unreadable value, or what the dataclass's __post_init__ refuses."""
    names = setting_names(settings_type)
    hints = typing.get_type_hints(settings_type)
    values: dict[str, Any] = {}
    for name, value in extra.items():
        if name not in names:
            close = difflib.get_close_matches(name, names, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise UsageError(f"the {backend} backend has no setting '{name}'{hint}; its settings are: {', '.join(names)}.")
        values[name] = _read(value, hints[name], f"the {backend} setting {name}")
    return settings_type(**values)


def _read(value: Any, kind: Any, what: str) -> Any:
    """One value read as `kind` (an annotation of the module docstring's table)."""
    if kind == Optional[Size]:
        if value is None or (isinstance(value, str) and value.strip().lower() in OFF):
            return None
        kind = Size
    if kind == Size:
        return parse_size(value, what)
    if kind is dict:
        if not isinstance(value, Mapping):
            raise UsageError(f"{what} must be a mapping, got {value!r}.")
        return dict(value)
    if kind is str:
        return str(value)
    if kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, str) and re.fullmatch(r"\s*[-+]?\d+\s*", value):
            return int(value)
        raise UsageError(f"{what} must be a whole number, got {value!r}.")
    if kind is float:
        try:
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        except (TypeError, ValueError):
            raise UsageError(f"{what} must be a number, got {value!r}.") from None
    raise TypeError(f"settings fields are int, float, str, Size, Size | None or dict, not {kind!r}")


def at_least_one(settings: Any, backend: str, *names: str) -> None:
    """UsageError unless each named whole-number setting is at least 1 (cache sizes, batches)."""
    for name in names:
        value = getattr(settings, name)
        if value < 1:
            raise UsageError(f"the {backend} setting {name}={value!r} must be a whole number of at least 1.")


def certainty(value: float, backend: str, name: str = "theta_rho") -> None:
    """UsageError unless value is a certainty in [0, 1]."""
    if not 0.0 <= value <= 1.0:
        raise UsageError(f"the {backend} setting {name}={value!r} must be a certainty between 0 and 1.")
