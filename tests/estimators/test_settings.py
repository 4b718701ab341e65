from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from mft_propagate.errors import UsageError
from mft_propagate.estimators.registry import BACKENDS, setting_names
from mft_propagate.estimators.settings import Size, format_size, parse_settings, parse_size


@dataclass
class Example:
    count: int = 3
    ratio: float = 0.5
    name: str = "medium"
    size: Size = (540, 720)
    refine: Size | None = (864, 1152)
    files: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.count < 1:
            raise UsageError(f"count {self.count} must be at least 1.")


@pytest.mark.parametrize(
    ("text", "expected"),
    [("1280x720", (720, 1280)), ("720X540", (540, 720)), (" 64 x 32 ", (32, 64)), ("560", (560, 560)), (448, (448, 448))],
)
def test_sizes_are_width_by_height_or_one_number(text, expected):
    assert parse_size(text, "--size") == expected


@pytest.mark.parametrize("text", ["540 by 720", "x720", "1280x", (540, 720), True, 2.5, "-4x4"])
def test_what_is_not_a_size_is_refused(text):
    with pytest.raises(UsageError, match="is not a size; write WIDTHxHEIGHT"):
        parse_size(text, "the option")


def test_a_size_below_the_minimum_is_refused_and_sizes_print_as_they_are_read():
    with pytest.raises(UsageError, match="too small; use at least 16x16"):
        parse_size("15x100", "--size", minimum=16)
    assert format_size((540, 720)) == "720x540"


def test_values_are_read_by_the_field_annotation():
    got = parse_settings(
        Example, {"count": "7", "ratio": 2, "name": 5, "size": "100x50", "refine": "none", "files": {"a": "b"}}, "example"
    )
    assert got == Example(count=7, ratio=2.0, name="5", size=(50, 100), refine=None, files={"a": "b"})
    assert parse_settings(Example, {"refine": None}, "example").refine is None
    assert parse_settings(Example, {"refine": "OFF"}, "example").refine is None
    assert parse_settings(Example, {}, "example") == Example()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"cuont": 3}, r"no setting 'cuont' \(did you mean count\?\); its settings are: count, files, name, ratio, refine, size"),
        ({"count": 2.5}, "count must be a whole number"),
        ({"count": True}, "count must be a whole number"),
        ({"ratio": "half"}, "ratio must be a number"),
        ({"files": "a.pth"}, "files must be a mapping"),
        ({"count": 0}, "count 0 must be at least 1"),
    ],
)
def test_unknown_names_and_bad_values_are_usage_errors(extra, message):
    with pytest.raises(UsageError, match=message):
        parse_settings(Example, extra, "example")


def test_every_backend_names_cache_and_batch_settings_alike():
    names = {backend: setting_names(backend) for backend in BACKENDS}
    for backend in ("raft", "roma", "dkm"):
        assert {"cache_size", "max_batch"} <= set(names[backend]), backend
    assert "cache_frames" not in names["roma"] and "pair_batch" not in names["roma"]
