"""The one keyed least-recently-used store of the package (decoded frames, estimators' per-frame
encodings and preparations)."""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Generic, Hashable, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class LRUCache(Generic[K, V]):
    """At most `capacity` values by key; storing one more forgets the least recently used.

    Reading (`get`, `get_or_make`) and storing (`put`) count as use. Safe to share between
    threads (the pipeline's prefetcher reads frames and runs estimators beside the main
    thread): every operation holds a lock, except `make` in `get_or_make`, which runs outside
    it so that a slow encoding does not block the other readers (two threads missing the same
    key at once both make it, and the first one stored wins).
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"an LRU cache holds at least 1 entry, not {capacity}")
        self.capacity = capacity
        self._items: OrderedDict[K, V] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: K) -> V | None:
        """The value stored under key (now the most recently used), or None."""
        with self._lock:
            value = self._items.get(key)
            if value is not None:
                self._items.move_to_end(key)
            return value

    def put(self, key: K, value: V) -> None:
        """Store value under key as the most recently used, forgetting the oldest beyond capacity."""
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            self._evict()

    def get_or_make(self, key: K, make: Callable[[], V]) -> V:
        """The value under key, made by make() and stored when it is not there."""
        value = self.get(key)
        if value is not None:
            return value
        made = make()
        with self._lock:
            value = self._items.setdefault(key, made)
            self._items.move_to_end(key)
            self._evict()
        return value

    def _evict(self) -> None:
        """Forget the least recently used entries beyond capacity (the lock is held)."""
        while len(self._items) > self.capacity:
            self._items.popitem(last=False)

    def keys(self) -> list[K]:
        """The keys stored, least recently used first."""
        with self._lock:
            return list(self._items)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def __contains__(self, key: object) -> bool:
        with self._lock:
            return key in self._items

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)
