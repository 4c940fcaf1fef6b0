"""ReadOnlyArrayCache: a value is kept only for a read-only array, and only for that very array."""

from __future__ import annotations

import numpy as np

from fsm_baseline.array_cache import ReadOnlyArrayCache


def _counting() -> tuple[ReadOnlyArrayCache[float], list[int]]:
    calls: list[int] = []

    def make(a: np.ndarray) -> float:
        calls.append(1)
        return float(a.sum())

    return ReadOnlyArrayCache(make, size=2), calls


def test_a_writeable_array_is_computed_afresh_every_time() -> None:
    cache, calls = _counting()
    a = np.arange(3.0)
    assert cache(a) == 3.0
    a[0] = 10.0  # it may change in place
    assert cache(a) == 13.0
    assert len(calls) == 2 and len(cache) == 0


def test_a_read_only_array_is_kept_until_the_cache_is_full() -> None:
    cache, calls = _counting()
    a, b, c = (np.full(2, v) for v in (1.0, 2.0, 3.0))
    for arr in (a, b, c):
        arr.setflags(write=False)
    assert cache(a) == cache(a) == 2.0 and len(calls) == 1
    assert cache(b) == 4.0 and len(calls) == 2
    assert cache(c) == 6.0 and len(cache) == 1  # full at 2: cleared, then c kept
    assert cache(a) == 2.0 and len(calls) == 4
    cache.clear()
    assert len(cache) == 0 and cache(a) == 2.0 and len(calls) == 5


def test_an_equal_read_only_copy_is_not_the_same_entry() -> None:
    cache, calls = _counting()
    a = np.ones(3)
    a.setflags(write=False)
    b = a.copy()
    b.setflags(write=False)
    cache(a)
    cache(b)
    assert len(calls) == 2
