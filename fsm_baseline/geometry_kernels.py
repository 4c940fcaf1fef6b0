"""Small compiled helpers the planner's kernel modules share."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# the first rows of every segment table the scans read: start x, start y, vector x, vector y,
# squared length (at least 1e-12)
SEG_AX, SEG_AY, SEG_SX, SEG_SY, SEG_LEN2 = range(5)


@njit(cache=True)
def surely_farther(sq_m2: float, best_sq_m2: float) -> bool:
    """Whether a point whose squared distance (``dx * dx + dy * dy``) is ``sq_m2`` is surely farther,
    by ``hypot`` too, than the one at ``best_sq_m2``: the squares carry at most a few units of
    rounding in the last place, so beyond a relative 1e-12 (and 1e-300 m^2, below which they may
    underflow) the hypots compare the same way. Spares the ``hypot`` of most segments of a scan."""
    return sq_m2 > best_sq_m2 * (1.0 + 1e-12) + 1e-300


@njit(cache=True)
def nearest_segment(seg: np.ndarray, lo: int, hi: int, x_m: float, y_m: float
                    ) -> tuple[float, int, float, float, float]:
    """(distance, segment, foot parameter, rx, ry) of the first nearest of segments ``lo:hi`` (rows
    ``SEG_*`` of ``seg``) to a point: numpy's nearest-segment projection, element for element.

    ``t = min(max((p - a) . s / |s|^2, 0), 1)``, the foot ``a + s t``, the distance ``hypot(p - foot)``
    (``(rx, ry)`` is ``p - foot``); the first of equally near segments (``argmin``); a segment whose
    squared distance is :func:`surely_farther` is not measured.
    """
    best = best_sq = np.inf
    bi = lo
    bt = brx = bry = 0.0
    for i in range(lo, hi):
        ax, ay, sx, sy = seg[SEG_AX, i], seg[SEG_AY, i], seg[SEG_SX, i], seg[SEG_SY, i]
        t = ((x_m - ax) * sx + (y_m - ay) * sy) / seg[SEG_LEN2, i]
        t = t if t >= 0.0 else 0.0  # np.maximum(t, 0.0)
        t = t if t <= 1.0 else 1.0  # np.minimum(t, 1.0)
        rx, ry = x_m - (ax + sx * t), y_m - (ay + sy * t)
        sq = rx * rx + ry * ry
        if surely_farther(sq, best_sq):
            continue
        d = math.hypot(rx, ry)
        if d < best:
            best, best_sq, bi, bt, brx, bry = d, sq, i, t, rx, ry
    return best, bi, bt, brx, bry
