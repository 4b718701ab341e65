from __future__ import annotations

import pytest

from mft_propagate.errors import UsageError
from mft_propagate.frames.base import MIN_CACHED_FRAMES, cache_capacity, select_range


def test_capacity_follows_the_byte_budget() -> None:
    assert cache_capacity(720, 1280, 1 << 30) == (1 << 30) // (720 * 1280 * 3)
    assert cache_capacity(2160, 3840, 1 << 30) == MIN_CACHED_FRAMES


def test_select_range() -> None:
    numbers = [1001, 1002, 1003, 1004]
    assert select_range(numbers, None, "shot") == (0, 3)
    assert select_range(numbers, (1002, 1003), "shot") == (1, 2)
    with pytest.raises(UsageError, match="frames 1000-1002 are outside shot, which has frames 1001-1004"):
        select_range(numbers, (1000, 1002), "shot")
