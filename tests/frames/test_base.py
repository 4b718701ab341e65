from __future__ import annotations

import pytest

from mft_propagate.errors import UsageError
from mft_propagate.frames.base import MIN_CACHED_FRAMES, cache_capacity, select_range


def test_capacity_follows_the_byte_budget() -> None:
    assert cache_capacity(720, 1280, 1 << 30) == (1 << 30) // (720 * 1280 * 3)
    assert cache_capacity(720, 1280, 0) == MIN_CACHED_FRAMES


def test_large_frames_keep_fewer_but_a_budget_still_counts() -> None:
    # A 4K RGB frame is 24,883,200 bytes: 21 fit in 512 MiB, 43 in a 1 GiB budget; an 8K frame
    # (99,532,800 bytes) gets the floor of 8.
    assert cache_capacity(2160, 3840, 0) == 21
    assert cache_capacity(2160, 3840, 1 << 30) == 43
    assert cache_capacity(4320, 7680, 0) == 8


def test_select_range() -> None:
    numbers = [1001, 1002, 1003, 1004]
    assert select_range(numbers, None, "shot") == (0, 3)
    assert select_range(numbers, (1002, 1003), "shot") == (1, 2)
    with pytest.raises(UsageError, match="frames 1000-1002 are outside shot, which has frames 1001-1004"):
        select_range(numbers, (1000, 1002), "shot")
