"""Compiled nearest-segment scan of a polyline: the ego's lane tracking and the route-path projections.

The ego locates itself on its lane every frame, and NPC paths and the ego's reference path are
projected on several times a policy step. A Python scan over the segments costs about 1 µs a
segment (a lane or a path window holds tens of them); compiled, the whole scan costs less than the
call. numba compiles without fast-math, so the scan does the element-wise operations of the array
form (``t = min(max((r . s) / |s|^2, 0), 1)``, ``|r - s t|^2``) as the same IEEE operations, and picks
the first nearest segment as ``argmin`` does: the results are the same floats
(``tests/envs/test_scalar_kernels.py`` checks them against the array form).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def nearest_segment(seg: np.ndarray, x_m: float, y_m: float, lo: int, hi: int
                    ) -> tuple[int, float, float, float, float]:
    """(segment, foot parameter, foot parameter clamped to [0, 1], rx, ry) of the first nearest of segments
    ``lo:hi``; ``seg`` rows are (start x, start y, vector x, vector y, squared length), ``(rx, ry)`` the
    point less the segment's start."""
    best = np.inf
    k = lo
    bt = btc = brx = bry = 0.0
    for j in range(lo, hi):
        rx = x_m - seg[0, j]
        ry = y_m - seg[1, j]
        sx = seg[2, j]
        sy = seg[3, j]
        t = (rx * sx + ry * sy) / seg[4, j]
        tc = t if t >= 0.0 else 0.0  # np.maximum(t, 0.0)
        tc = tc if tc <= 1.0 else 1.0  # np.minimum(tc, 1.0)
        ex = rx - sx * tc
        ey = ry - sy * tc
        d2 = ex * ex + ey * ey
        if d2 < best:
            best, k, bt, btc, brx, bry = d2, j, t, tc, rx, ry
    return k, bt, btc, brx, bry
