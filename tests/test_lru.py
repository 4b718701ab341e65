from __future__ import annotations

import threading

import pytest

from mft_propagate.lru import LRUCache


def test_storing_beyond_capacity_forgets_the_least_recently_used() -> None:
    cache: LRUCache[int, str] = LRUCache(2)
    cache.put(0, "a")
    cache.put(1, "b")
    assert cache.get(0) == "a"  # 0 is now more recent than 1
    cache.put(2, "c")
    assert cache.keys() == [0, 2]
    assert cache.get(1) is None and 1 not in cache and len(cache) == 2


def test_get_or_make_makes_only_what_is_missing() -> None:
    cache: LRUCache[str, int] = LRUCache(3)
    made: list[str] = []

    def make(key: str) -> int:
        made.append(key)
        return len(key)

    assert [cache.get_or_make(k, lambda k=k: make(k)) for k in ("x", "yy", "x", "zzz", "wwww")] == [1, 2, 1, 3, 4]
    assert made == ["x", "yy", "zzz", "wwww"]
    assert cache.keys() == ["x", "zzz", "wwww"]  # "yy" was the least recently used
    cache.clear()
    assert len(cache) == 0


def test_threads_share_one_cache_without_losing_entries() -> None:
    cache: LRUCache[int, int] = LRUCache(1000)

    def work(offset: int) -> None:
        for i in range(500):
            cache.put(offset + i, i)
            assert cache.get_or_make(offset + i, lambda: -1) == i

    threads = [threading.Thread(target=work, args=(k * 500,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(cache.keys()) == list(range(1000))


def test_capacity_must_hold_an_entry() -> None:
    with pytest.raises(ValueError):
        LRUCache(0)
