"""Values derived from a numpy array, kept while the array cannot change.

The route-ahead polylines are read-only arrays that stay the same object for many cycles, so
what the planner derives from them (segment tables, path geometry) is worth keeping between
cycles. A writeable array may change in place, so its value is always computed afresh. Entries
are keyed by ``id`` and hold their array, so an id reused by a new array after the old one was
freed never hits a stale entry.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


class ReadOnlyArrayCache(Generic[T]):
    """``make(array)``, kept for read-only arrays; at most ``size`` entries (cleared when full)."""

    def __init__(self, make: Callable[[np.ndarray], T], size: int = 32) -> None:
        self._make = make
        self.size = size
        self._entries: dict[int, tuple[np.ndarray, T]] = {}

    def __call__(self, array: np.ndarray) -> T:
        if array.flags.writeable:
            return self._make(array)
        hit = self._entries.get(id(array))
        if hit is not None and hit[0] is array:
            return hit[1]
        value = self._make(array)
        if len(self._entries) >= self.size:
            self._entries.clear()
        self._entries[id(array)] = (array, value)
        return value

    def clear(self) -> None:
        """Forget every kept value (the next call of each array computes it afresh)."""
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)
