"""Compiled projection of the cycle's objects onto the route-ahead polyline (:mod:`.objects`).

Every cycle with traffic projects about ten objects onto the route ahead's hundred-odd segments.
As (objects x segments) numpy arrays that was a dozen array calls, about a fifth of the scene
building (measured in ``benchmarks/bench_planner.py``); compiled it is one call of a few µs.
numba compiles without fast-math, so the scan does the element-wise operations of the array form
as the same IEEE operations in the same order (``hypot`` and ``atan2`` are the C library's, as
numpy's are) and picks the first nearest segment as ``argmin`` does: the same floats
(``tests/fsm_baseline/scene/test_projection_kernels.py``). :func:`warm_up` loads the kernel before
the planner's first cycle.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from fsm_baseline.geometry_kernels import SEG_AX, SEG_AY, SEG_LEN2, SEG_SX, SEG_SY, nearest_segment

# One signature per kernel, compiled at import (or loaded from the cache): read-only C-contiguous
# arrays in the signature, so read-only and writeable arrays both pass without a compile in a cycle.
_F8, _I8 = types.float64, types.int64
_R1, _R2 = (types.Array(_F8, n, "C", readonly=True) for n in (1, 2))
_RI1 = types.Array(_I8, 1, "C", readonly=True)
_A2 = types.Array(_F8, 2, "C")

# rows of a segment table (``objects._Segments.table``)
AX, AY, SX, SY, LEN2 = SEG_AX, SEG_AY, SEG_SX, SEG_SY, SEG_LEN2
LENGTH, HEADING = 5, 6


@njit(_A2(_R2, _R1, _R1, _R1), cache=True)
def project_points(seg: np.ndarray, stations_m: np.ndarray, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Rows (station, signed offset, segment heading) of each point's projection on the polyline
    (segments ``seg``, vertex stations ``stations_m``).

    Per segment ``t = min(max((p - a) . s / |s|^2, 0), 1)``, the foot ``a + t s`` and the distance
    ``hypot(p - foot)``; on the first nearest segment the station ``station_i + t |s|``, the distance
    signed by the side (``s x (p - foot)``, left positive) and the segment's heading.
    """
    n_seg = seg.shape[1]
    out = np.empty((3, len(x_m)))
    for n in range(len(x_m)):
        best, bi, bt, bex, bey = nearest_segment(seg, 0, n_seg, x_m[n], y_m[n])
        out[0, n] = stations_m[bi] + bt * seg[LENGTH, bi]
        out[1, n] = math.copysign(best, seg[SX, bi] * bey - seg[SY, bi] * bex)
        out[2, n] = seg[HEADING, bi]
    return out


# rows of a route segment table (``route_tracker._RouteSegments.table``): AX..LEN2 as above, then
ROUTE_STATION = 5  # the segment's start station on its edge


@njit(_A2(_R2, _RI1, _I8, _I8, _F8, _F8), cache=True)
def project_on_edges(seg: np.ndarray, offsets: np.ndarray, lo: int, hi: int, x_m: float, y_m: float
                     ) -> np.ndarray:
    """Rows (distance, station, heading) of the point's projection on each route edge ``lo..hi-1``
    (edge ``i``'s segments are columns ``offsets[i]:offsets[i + 1]`` of ``seg``): per edge its first
    nearest segment, the arithmetic of ``project_on_polyline``."""
    out = np.empty((3, hi - lo))
    for e in range(lo, hi):
        best, bi, bt, _, _ = nearest_segment(seg, offsets[e], offsets[e + 1], x_m, y_m)
        out[0, e - lo] = best
        out[1, e - lo] = seg[ROUTE_STATION, bi] + bt * math.sqrt(seg[LEN2, bi])
        out[2, e - lo] = math.atan2(seg[SY, bi], seg[SX, bi])
    return out


def warm_up() -> None:
    """Compile (or load from the cache) the kernels on tiny cases."""
    seg = np.array([[0.0], [0.0], [1.0], [0.0], [1.0], [1.0], [0.0]])
    project_points(seg, np.array([0.0, 1.0]), np.zeros(1), np.ones(1))
    project_on_edges(seg[:6].copy(), np.array([0, 1], dtype=np.int64), 0, 1, 0.0, 1.0)
