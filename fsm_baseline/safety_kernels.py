"""Compiled loops of the collision check stage (:mod:`fsm_baseline.safety`).

The stage runs every cycle with traffic: the objects' projections onto their cached lane paths,
their predicted centres and headings at every time of the horizon, and the box test of every
(time, object) pair the circle bound lets through, for the trajectory and each lateral shift. In
numpy these were some forty array calls a cycle on arrays of a few hundred elements, half the
planner's cycle, nearly all of it per-call overhead (measured in ``benchmarks/bench_planner.py``).
Compiled, each is one call of a few µs.

numba compiles without fast-math, so every operation is the IEEE operation of the array form it
replaces, in the same order (``np.interp``'s ``slope * (s - s_j) + x_j``, the corners
``c + cos * lx - sin * ly``, the projections ``x * nx + y * ny``, numpy's ``maximum``/``minimum``
on ties and signed zeros), and ``cos``, ``sin``, ``atan2`` and ``hypot`` are the C library's, as
numpy's are for float64 on this platform: ``tests/fsm_baseline/test_safety_kernels.py`` checks each
kernel against the form it replaced. The kernels are compiled on first use and cached next to this
file; :func:`warm_up` loads them (the planner calls it when it is built, so no cycle compiles).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from fsm_baseline.geometry_kernels import SEG_AX, SEG_AY, SEG_LEN2, SEG_SX, SEG_SY, nearest_segment

# rows of a lane segment table (``LanePath.seg_table``, lanes end to end)
SEG_STATION = 5  # rows 0-4: geometry_kernels.SEG_* (starts, vectors, squared lengths)
# rows of a lane interpolation table (``LanePath.table``): station, x, y, slope of x, slope of y
TAB_S, TAB_X, TAB_Y, TAB_SLOPE_X, TAB_SLOPE_Y = range(5)

# The entry kernels have one signature each, compiled at import (or loaded from the cache): float64
# (and int64) C-contiguous arrays, read-only in the signature, so read-only arrays (a trajectory's,
# a route's) and writeable ones both pass without a compile of their own in a cycle; any other
# array is refused rather than compiled for. The helpers they share are compiled within them.
_F8, _I8, _B1 = types.float64, types.int64, types.boolean
_R1, _R2, _R3 = (types.Array(_F8, n, "C", readonly=True) for n in (1, 2, 3))
_RI1 = types.Array(_I8, 1, "C", readonly=True)
_A1, _A2, _A3 = (types.Array(_F8, n, "C") for n in (1, 2, 3))


@njit(cache=True)
def _project_lane(seg: np.ndarray, lo: int, hi: int, x_m: float, y_m: float) -> tuple[float, float, float]:
    """(distance, station, heading) of the point's projection onto segments ``lo:hi`` of ``seg``, as
    :meth:`fsm_baseline.safety.LanePath.project` computed it in numpy.

    ``t = min(max((p - a) . s / |s|^2, 0), 1)``, the foot ``a + s t``, the distance ``hypot(p - foot)``;
    the first of equally near segments (``argmin``); the station ``station_i + t sqrt(|s|^2)``.
    """
    best, bi, bt, _, _ = nearest_segment(seg, lo, hi, x_m, y_m)
    return best, seg[SEG_STATION, bi] + bt * math.sqrt(seg[SEG_LEN2, bi]), math.atan2(seg[SEG_SY, bi],
                                                                                     seg[SEG_SX, bi])


@njit(types.UniTuple(_F8, 3)(_R2, _I8, _I8, _F8, _F8), cache=True)
def project_lane(seg: np.ndarray, lo: int, hi: int, x_m: float, y_m: float) -> tuple[float, float, float]:
    """:func:`_project_lane`, the entry point."""
    return _project_lane(seg, lo, hi, x_m, y_m)


@njit(_A2(_R2, _RI1, _RI1, _R1, _R1), cache=True)
def project_lanes(seg: np.ndarray, lo: np.ndarray, hi: np.ndarray, x_m: np.ndarray, y_m: np.ndarray
                  ) -> np.ndarray:
    """:func:`project_lane` of point ``n`` onto lane ``n`` (segments ``lo[n]:hi[n]``) for every ``n``:
    rows (distance, station, heading)."""
    out = np.empty((3, len(lo)))
    for n in range(len(lo)):
        out[0, n], out[1, n], out[2, n] = _project_lane(seg, lo[n], hi[n], x_m[n], y_m[n])
    return out


# rows of an objects' state table (``safety.object_states``); a lane of -1 is none
ST_SPEED, ST_X, ST_Y, ST_YAW, ST_ACCEL, ST_LANE, ST_START, ST_LENGTH, ST_WIDTH = range(9)
N_STATE = 9
# planes of a prediction block (``predict``): centres, and the vector to the lane point half a metre on
P_X, P_Y, P_DX, P_DY = range(4)


@njit(cache=True)
def _row_at(table: np.ndarray, lo: int, hi: int, j: int, station_m: float) -> int:
    """The last row of ``lo:hi`` whose station is at or before ``station_m`` (``lo`` before the first),
    walked to from row ``j``: ``np.interp``'s interval, as ``searchsorted(..., side="right") - 1`` finds
    it (the stations of successive times are close, so the walk is a step or two)."""
    while j + 1 < hi and table[TAB_S, j + 1] <= station_m:
        j += 1
    while j > lo and table[TAB_S, j] > station_m:
        j -= 1
    return j


@njit(_A3(_R1, _R2, _R2, _RI1, _RI1), cache=True)
def predict(times_s: np.ndarray, state: np.ndarray, table: np.ndarray, lo: np.ndarray, hi: np.ndarray
            ) -> np.ndarray:
    """The objects' predicted centres at every time, and on a lane the vector to the lane point half
    a metre further on (headings: :func:`heading`), planes ``P_*`` of a (4, T, M) block: the motion
    model of :class:`fsm_baseline.safety.ObjectPrediction`.

    ``state`` rows ``ST_*``; lane ``n`` is rows ``lo[n]:hi[n]`` of ``table``. The distance is ``v t``
    (``max(0, v t + a t^2 / 2)`` when braking); on a lane the station ``min(max(s0 + d, 0), length)``
    interpolated; off a lane straight along the heading (and a zero vector).
    """
    n_t, n_obj = len(times_s), state.shape[1]
    out = np.empty((4, n_t, n_obj))
    for m in range(n_obj):
        speed, x0, y0, yaw0, accel = state[ST_SPEED, m], state[ST_X, m], state[ST_Y, m], state[ST_YAW, m], \
            state[ST_ACCEL, m]
        c0, s0 = math.cos(yaw0), math.sin(yaw0)
        k_lane = int(state[ST_LANE, m])
        a = lo[k_lane] if k_lane >= 0 else 0
        b = hi[k_lane] if k_lane >= 0 else 0
        length = table[TAB_S, b - 1] if k_lane >= 0 else 0.0
        j = ja = a
        for k in range(n_t):
            t = times_s[k]
            dist = speed * t
            if accel < 0.0:
                braked = speed * t + 0.5 * accel * t * t
                dist = braked if braked > 0.0 else 0.0  # np.maximum(0.0, braked): +0.0 at a tie
            if k_lane < 0:
                out[P_X, k, m] = x0 + c0 * dist
                out[P_Y, k, m] = y0 + s0 * dist
                out[P_DX, k, m] = out[P_DY, k, m] = 0.0
                continue
            st = state[ST_START, m] + dist
            st = st if st >= 0.0 else 0.0  # np.maximum(st, 0.0)
            st = st if st <= length else length  # np.minimum(st, length)
            j = _row_at(table, a, b, j, st)
            xk = table[TAB_SLOPE_X, j] * (st - table[TAB_S, j]) + table[TAB_X, j]
            yk = table[TAB_SLOPE_Y, j] * (st - table[TAB_S, j]) + table[TAB_Y, j]
            out[P_X, k, m] = xk
            out[P_Y, k, m] = yk
            ahead = st + 0.5
            ahead = ahead if ahead <= length else length
            ja = _row_at(table, a, b, ja if ja > j else j, ahead)
            out[P_DX, k, m] = table[TAB_SLOPE_X, ja] * (ahead - table[TAB_S, ja]) + table[TAB_X, ja] - xk
            out[P_DY, k, m] = table[TAB_SLOPE_Y, ja] * (ahead - table[TAB_S, ja]) + table[TAB_Y, ja] - yk
    return out


@njit(cache=True)
def heading(block: np.ndarray, state: np.ndarray, k: int, m: int) -> float:
    """Object ``m``'s predicted heading at time ``k``: towards the lane point half a metre on, its own
    heading off a lane or where that point is within 1e-6 m."""
    dx, dy = block[P_DX, k, m], block[P_DY, k, m]
    return math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-6 else state[ST_YAW, m]


@njit(_A2(_R3, _R2), cache=True)
def headings(block: np.ndarray, state: np.ndarray) -> np.ndarray:
    """:func:`heading` at every time and of every object, (T, M)."""
    out = np.empty(block.shape[1:])
    for k in range(block.shape[1]):
        for m in range(block.shape[2]):
            out[k, m] = heading(block, state, k, m)
    return out


@njit(cache=True)
def _corners(cx: float, cy: float, c: float, s: float, hl: float, hw: float, out: np.ndarray) -> None:
    """The four corners (rows x, y), counter-clockwise from the rear right, as ``_boxes`` computes them."""
    out[0, 0] = cx + c * -hl - s * -hw
    out[1, 0] = cy + s * -hl + c * -hw
    out[0, 1] = cx + c * hl - s * -hw
    out[1, 1] = cy + s * hl + c * -hw
    out[0, 2] = cx + c * hl - s * hw
    out[1, 2] = cy + s * hl + c * hw
    out[0, 3] = cx + c * -hl - s * hw
    out[1, 3] = cy + s * -hl + c * hw


@njit(cache=True)
def _separated(a: np.ndarray, b: np.ndarray, nx: float, ny: float) -> bool:
    """Whether axis (nx, ny) separates corner sets ``a`` and ``b`` (the test of ``boxes_overlap``)."""
    a_lo = a_hi = a[0, 0] * nx + a[1, 0] * ny
    b_lo = b_hi = b[0, 0] * nx + b[1, 0] * ny
    for i in range(1, 4):
        pa = a[0, i] * nx + a[1, i] * ny
        pb = b[0, i] * nx + b[1, i] * ny
        a_lo = pa if pa < a_lo else a_lo
        a_hi = pa if pa > a_hi else a_hi
        b_lo = pb if pb < b_lo else b_lo
        b_hi = pb if pb > b_hi else b_hi
    return not (a_hi >= b_lo and b_hi >= a_lo)


@njit(cache=True)
def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """``boxes_overlap`` of one pair: no normal of either rectangle's first two edges separates them."""
    for corners in (a, b):
        for e in range(2):
            ex = corners[0, e + 1] - corners[0, e]
            ey = corners[1, e + 1] - corners[1, e]
            if _separated(a, b, -ey, ex):
                return False
    return True


@njit(cache=True)
def _survives(ex: float, ey: float, c: float, s: float, ox: float, oy: float, co: float, so: float,
              e_hl: float, e_hw: float, o_hl: float, o_hw: float, shift_m: float) -> bool:
    """``overlap_survives_shifts`` of one pair, its half extents already narrowed by the margins."""
    if not (e_hl > 0.0 and e_hw > 0.0):
        return False
    dx, dy = ox - ex, oy - ey
    lon = dx * c + dy * s
    lon = lon if lon >= -e_hl else -e_hl  # np.maximum(lon, -e_hl)
    lon = lon if lon <= e_hl else e_hl  # np.minimum(lon, e_hl)
    lat = -dx * s + dy * c
    lat = lat if lat >= -e_hw else -e_hw
    lat = lat if lat <= e_hw else e_hw
    qx, qy = ex + c * lon - s * lat, ey + s * lon + c * lat
    for side in (-shift_m, shift_m):
        px, py = qx - s * side - ox, qy + c * side - oy
        if not (abs(px * co + py * so) <= o_hl and abs(-px * so + py * co) <= o_hw):
            return False
    return True


@njit(cache=True)
def _first_hit(ex: np.ndarray, ey: np.ndarray, cos_e: np.ndarray, sin_e: np.ndarray, off_m: float,
               shift_m: float, e_hl: float, e_hw: float, block: np.ndarray, state: np.ndarray, cos_o: np.ndarray,
               sin_o: np.ndarray, hl: np.ndarray, hw: np.ndarray, reach_m: np.ndarray, start: int,
               ego: np.ndarray, obj: np.ndarray) -> int:
    """The first overlapping pair, row-major from flat index ``start`` (time * M + object), or -1.

    The ego's centre is ``TrajectoryOverlaps.centres``' (shifted left by ``shift_m``, then ``off_m``
    forward); only pairs whose centres are within ``reach_m`` (the circumcircles' bound) are box-tested.
    ``cos_o``/``sin_o`` cache the objects' heading cosines and sines (NaN: not yet computed).
    """
    n_obj = block.shape[2]
    for flat in range(start, block.shape[1] * n_obj):
        k, m = flat // n_obj, flat % n_obj
        c, s = cos_e[k], sin_e[k]
        cx = ex[k] - s * shift_m + c * off_m
        cy = ey[k] + c * shift_m + s * off_m
        px, py = block[P_X, k, m], block[P_Y, k, m]
        if math.hypot(px - cx, py - cy) > reach_m[m]:
            continue
        if math.isnan(cos_o[k, m]):  # the object's heading, for the pairs within the bound only
            h = heading(block, state, k, m)
            cos_o[k, m] = math.cos(h)
            sin_o[k, m] = math.sin(h)
        _corners(cx, cy, c, s, e_hl, e_hw, ego)
        _corners(px, py, cos_o[k, m], sin_o[k, m], hl[m], hw[m], obj)
        if _overlap(ego, obj):
            return flat
    return -1


@njit(types.UniTuple(_I8, 3)(_R1, _R1, _R1, _F8, _F8, _F8, _R3, _R2, _R1, _F8), cache=True)
def decide(ex: np.ndarray, ey: np.ndarray, eyaw: np.ndarray, off_m: float, e_hl: float, e_hw: float,
           block: np.ndarray, state: np.ndarray, shifts_m: np.ndarray, eps_m: float) -> tuple[int, int, int]:
    """The collision check's decision for one trajectory against a prediction (:func:`predict`):
    ``(time index, object index, shift)`` of ``CollisionCheckStage._decide``.

    ``(-1, -1, -1)``: no overlap (keep). Else the first overlap in row-major order and the index of
    the first lateral shift of ``shifts_m`` with no overlap at all, -1 when none is tried or free (a
    stop): shifts are not tried when one overlapping pair survives every shift up to the largest
    (``overlap_survives_shifts`` with ``eps_m``). The objects' half extents are half their length and
    width, the circle bound ``hypot(e_hl, e_hw) + hypot(hl, hw) + eps_m`` (``TrajectoryOverlaps``').
    """
    n_obj = block.shape[2]
    hl = 0.5 * state[ST_LENGTH]
    hw = 0.5 * state[ST_WIDTH]
    ego_radius = math.hypot(e_hl, e_hw)
    reach = np.empty(n_obj)
    for m in range(n_obj):
        reach[m] = ego_radius + math.hypot(hl[m], hw[m]) + eps_m
    cos_e, sin_e = np.cos(eyaw), np.sin(eyaw)
    cos_o = np.full(block.shape[1:], np.nan)
    sin_o = np.full(block.shape[1:], np.nan)
    ego = np.empty((2, 4))
    obj = np.empty((2, 4))
    first = _first_hit(ex, ey, cos_e, sin_e, off_m, 0.0, e_hl, e_hw, block, state, cos_o, sin_o, hl, hw, reach,
                       0, ego, obj)
    if first < 0:
        return -1, -1, -1
    k0, m0 = first // n_obj, first % n_obj
    if not len(shifts_m):
        return k0, m0, -1
    widest = 0.0
    for d in shifts_m:
        widest = abs(d) if abs(d) > widest else widest
    hit = first
    while hit >= 0:  # every overlap of the trajectory: one that no shift can clear decides the stop
        k, m = hit // n_obj, hit % n_obj
        c, s = cos_e[k], sin_e[k]
        if _survives(ex[k] - s * 0.0 + c * off_m, ey[k] + c * 0.0 + s * off_m, c, s, block[P_X, k, m],
                     block[P_Y, k, m], cos_o[k, m], sin_o[k, m], e_hl - 2.0 * eps_m, e_hw - 2.0 * eps_m,
                     hl[m] - eps_m, hw[m] - eps_m, widest):
            return k0, m0, -1
        hit = _first_hit(ex, ey, cos_e, sin_e, off_m, 0.0, e_hl, e_hw, block, state, cos_o, sin_o, hl, hw, reach,
                         hit + 1, ego, obj)
    for i in range(len(shifts_m)):
        if _first_hit(ex, ey, cos_e, sin_e, off_m, shifts_m[i], e_hl, e_hw, block, state, cos_o, sin_o, hl, hw,
                      reach, 0, ego, obj) < 0:
            return k0, m0, i
    return k0, m0, -1


@njit(cache=True)
def _interp(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """``np.interp(x, xp, fp)`` at one point, numpy's arithmetic and special cases (``xp`` ascending,
    two or more): ``fp[0]`` before the first, ``fp[-1]`` from the last on, ``fp[j]`` on a vertex, else
    ``slope * (x - xp[j]) + fp[j]`` (from the right end of the interval if that is NaN)."""
    n = len(xp)
    if math.isnan(x):
        return x
    if x < xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    a, b = 0, n
    while a < b:  # the last j with xp[j] <= x
        mid = (a + b) // 2
        if x < xp[mid]:
            b = mid
        else:
            a = mid + 1
    j = a - 1
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if math.isnan(out):
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(out) and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@njit(types.Tuple((_A1, _A1, _A1, _B1))(_R1, _R1, _R1, _R1, _R1), cache=True)
def ego_samples(times_s: np.ndarray, t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """The trajectory's x, y and unwrapped heading at ``times_s`` (``np.interp`` of each, the heading
    ``safety.unwrapped``'s: ``yaw + 0.0`` after the first sample), and whether that unwrapping holds
    (no heading step of pi or more; else the headings returned are not the unwrapped ones)."""
    n = len(t_s)
    uw = np.empty(n)
    plain = True
    for i in range(n):
        uw[i] = yaw_rad[i] if i == 0 else yaw_rad[i] + 0.0
        if i and not abs(yaw_rad[i] - yaw_rad[i - 1]) < math.pi:
            plain = False
    x = np.empty(len(times_s))
    y = np.empty(len(times_s))
    yaw = np.empty(len(times_s))
    for k in range(len(times_s)):
        t = times_s[k]
        x[k] = _interp(t, t_s, x_m)
        y[k] = _interp(t, t_s, y_m)
        yaw[k] = _interp(t, t_s, uw)
    return x, y, yaw, plain


@njit(types.Array(_B1, 1, "C")(_R1, _R1, _F8, _R2), cache=True)
def beyond_reach(x_m: np.ndarray, y_m: np.ndarray, ego_base_m: float, obj: np.ndarray) -> np.ndarray:
    """Per object (columns of ``obj``: x, y, circumradius, distance it can travel), whether it is farther
    from every trajectory vertex than it can reach: ``ego_base_m`` plus half the longest trajectory
    segment plus 1e-6 m is the ego's reach, to which the object's radius, travel and a metre add."""
    longest = 0.0
    for i in range(len(x_m) - 1):
        h = math.hypot(x_m[i + 1] - x_m[i], y_m[i + 1] - y_m[i])
        longest = h if h > longest else longest
    ego_radius = ego_base_m + 0.5 * longest + 1e-6
    far = np.empty(obj.shape[1], dtype=np.bool_)
    for m in range(obj.shape[1]):
        reach = ego_radius + obj[2, m] + obj[3, m] + 1.0
        gap = np.inf
        for i in range(len(x_m)):
            d = math.hypot(x_m[i] - obj[0, m], y_m[i] - obj[1, m])
            gap = d if d < gap else gap
        far[m] = gap > reach
    return far


@njit(cache=True)
def _lane_tables(path: np.ndarray, stations_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """A lane path's interpolation table (rows ``TAB_*``), segment table (rows ``SEG_*``) and whether
    one of its coordinates is -0.0 (see ``LaneTables``).

    The slopes are ``np.interp``'s, ``(x[j + 1] - x[j]) / (s[j + 1] - s[j])``; a repeated vertex spans
    no station and its slope (divided by 1) is never looked up. At the last vertex the slope -1 times
    a distance of +0.0 adds -0.0, which leaves every value as it is (+0.0 would turn -0.0 into +0.0).
    """
    n = len(path)
    table = np.empty((5, n))
    seg = np.empty((6, n - 1))
    signed_zero = False
    for i in range(n):
        x, y = path[i, 0], path[i, 1]
        table[TAB_S, i], table[TAB_X, i], table[TAB_Y, i] = stations_m[i], x, y
        signed_zero = signed_zero or (x == 0.0 and math.copysign(1.0, x) < 0.0) or \
            (y == 0.0 and math.copysign(1.0, y) < 0.0)
    for i in range(n - 1):
        sx, sy = path[i + 1, 0] - path[i, 0], path[i + 1, 1] - path[i, 1]
        len2 = sx * sx + sy * sy
        step = stations_m[i + 1] - stations_m[i]
        den = step if step > 0.0 else 1.0
        table[TAB_SLOPE_X, i], table[TAB_SLOPE_Y, i] = sx / den, sy / den
        seg[SEG_AX, i], seg[SEG_AY, i], seg[SEG_SX, i], seg[SEG_SY, i] = path[i, 0], path[i, 1], sx, sy
        seg[SEG_LEN2, i] = len2 if len2 >= 1e-12 else 1e-12  # np.maximum(len2, 1e-12)
        seg[SEG_STATION, i] = stations_m[i]
    table[TAB_SLOPE_X, n - 1] = table[TAB_SLOPE_Y, n - 1] = -1.0
    return table, seg, signed_zero


@njit(cache=True)
def _stop_line_cut(path: np.ndarray, stations_m: np.ndarray, stops: np.ndarray, radius_m: float) -> int:
    """How many vertices of a predicted path to keep: up to the first one more than a metre along it
    within ``radius_m`` (``hypot``) of a stop point, that one included; all when there is none."""
    for i in range(len(path)):
        if not stations_m[i] > 1.0:
            continue
        x, y = path[i, 0], path[i, 1]
        for k in range(len(stops)):
            dx, dy = x - stops[k, 0], y - stops[k, 1]
            # hypot is at least either leg, so a leg of the radius or more rules the point out
            if abs(dx) < radius_m and abs(dy) < radius_m and math.hypot(dx, dy) < radius_m:
                return i + 1
    return len(path)


@njit(types.Tuple((_I8, _A1, _A1, _A1))(_R1, _R1, _R1, _R1, _F8, _F8, _F8, _F8), cache=True)
def stop_profile(t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, v_mps: np.ndarray, conflict_time_s: float,
                 stop_distance_m: float, max_decel_mps2: float, emergency_decel_mps2: float
                 ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """``LowLevelCollisionCheck.stop_profile``'s arithmetic: how many samples the stop keeps, and their
    times, speeds and accelerations.

    The stop ``stop_distance_m`` before where the car would be at the conflict (arc length by
    ``hypot`` sums, ``np.interp`` at the conflict time), braking at ``max_decel_mps2`` or harder, up to
    ``emergency_decel_mps2``, when that is too late; the speeds capped by ``sqrt(2 d (s_stop - s))``;
    samples up to the first standing one, the last set to stand; the time run from the mean speeds
    (a standing step takes its length over 0.05 m/s, at least 1 ms).
    """
    n = len(t_s)
    ds = np.empty(max(n - 1, 0))
    s = np.empty(n)
    s[0] = 0.0
    for i in range(n - 1):
        ds[i] = math.hypot(x_m[i + 1] - x_m[i], y_m[i + 1] - y_m[i])
        s[i + 1] = s[i] + ds[i]
    s_conflict = _interp(conflict_time_s, t_s, s) if n > 1 else s[0]
    s_stop = s_conflict - stop_distance_m
    s_stop = s_stop if s_stop > 0.0 else 0.0  # Python's max(0.0, ...)
    v0 = v_mps[0]
    if s_stop <= 0 or v0 * v0 / (2 * s_stop) <= max_decel_mps2:
        decel = max_decel_mps2
    else:
        q = v0 * v0 / (2 * (1e-3 if 1e-3 > s_stop else s_stop))
        decel = q if q < emergency_decel_mps2 else emergency_decel_mps2  # Python's min(emergency, q)
    v = np.empty(n)
    last = 0
    for i in range(n):
        r = s_stop - s[i]
        cap = math.sqrt(2 * decel * (0.0 if 0.0 >= r else r))  # np.maximum(0.0, r)
        vi = v_mps[i] if v_mps[i] <= cap else cap  # np.minimum
        vi = vi if vi >= 0.0 else 0.0  # np.maximum(v, 0.0)
        v[i] = vi
        if vi > 1e-3:
            last = i + 1
    last = last if last < n - 1 else n - 1
    m = last + 1
    vv = v[:m].copy()
    vv[m - 1] = 0.0
    t = np.empty(m)
    t[0] = 0.0
    for i in range(1, m):
        avg = 0.5 * (vv[i - 1] + vv[i])
        if avg > 1e-3:
            t[i] = t[i - 1] + ds[i - 1] / avg
        else:
            q = ds[i - 1] / 0.05
            t[i] = t[i - 1] + (1e-3 if 1e-3 > q else q)  # Python's max(q, 1e-3)
    a = np.zeros(m)
    for i in range(m - 1):
        dt = t[i + 1] - t[i]
        a[i] = (vv[i + 1] - vv[i]) / (dt if dt >= 1e-6 else 1e-6)  # np.maximum(dt, 1e-6)
    return m, t, vv, a


@njit(types.Tuple((_I8, _A1, _A2, _A2, _B1))(_R2, _R2, _F8), cache=True)
def fresh_lane(path: np.ndarray, stops: np.ndarray, radius_m: float
               ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, bool]:
    """A freshly searched lane path made ready for the check: how many vertices it keeps
    (:func:`stop_line_cut` on its ``cumulative_length`` stations), those stations, and its
    :func:`lane_tables` (empty for fewer than two vertices kept)."""
    n = len(path)
    stations = np.zeros(n)
    for i in range(n - 1):  # cumulative_length: the hypot sums, in order
        stations[i + 1] = stations[i] + math.hypot(path[i + 1, 0] - path[i, 0], path[i + 1, 1] - path[i, 1])
    keep = _stop_line_cut(path, stations, stops, radius_m) if len(stops) and n >= 2 else n
    if keep < 2:
        return keep, stations[:keep].copy(), np.empty((5, 0)), np.empty((6, 0)), False
    table, seg, signed_zero = _lane_tables(path[:keep], stations[:keep])
    return keep, stations[:keep].copy(), table, seg, signed_zero


@njit(types.Tuple((_A2, _A2, _B1))(_R2, _R1), cache=True)
def lane_tables(path: np.ndarray, stations_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """:func:`_lane_tables`, the entry point."""
    return _lane_tables(path, stations_m)


@njit(_I8(_R2, _R1, _R2, _F8), cache=True)
def stop_line_cut(path: np.ndarray, stations_m: np.ndarray, stops: np.ndarray, radius_m: float) -> int:
    """:func:`_stop_line_cut`, the entry point."""
    return _stop_line_cut(path, stations_m, stops, radius_m)


def warm_up() -> None:
    """Compile (or load from the cache) every kernel of this module on a tiny case."""
    seg = np.array([[0.0], [0.0], [1.0], [0.0], [1.0], [0.0]])
    one = np.zeros(1, dtype=np.int64)
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    lane_tables(path, np.array([0.0, 3.0]))
    stop_line_cut(path, np.array([0.0, 3.0]), np.array([[3.0, 0.5]]), 2.5)
    fresh_lane(path, np.array([[3.0, 0.5]]), 2.5)
    fresh_lane(path, np.zeros((0, 2)), 2.5)
    project_lane(seg, 0, 1, 0.0, 0.0)
    project_lanes(seg, one, one + 1, np.zeros(1), np.zeros(1))
    table = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 0.0], [1.0, -1.0], [0.0, -1.0]])
    state = np.zeros((N_STATE, 2))
    state[ST_SPEED], state[ST_Y], state[ST_ACCEL], state[ST_LANE] = 1.0, (0.0, 3.0), (0.0, -1.0), (0.0, -1.0)
    state[ST_LENGTH], state[ST_WIDTH] = 2.0, 2.0
    times = np.array([0.0, 0.5])
    block = predict(times, state, table, one, one + 2)
    headings(block, state)
    ego_samples(times, times, times, times, times)
    stop_profile(times, times, times, times, 0.2, 2.0, 3.0, 6.0)
    beyond_reach(times, times, 1.0, np.ones((4, 2)))
    decide(block[P_X, :, 0].copy(), block[P_Y, :, 0].copy(), np.zeros(2), 0.0, 1.0, 1.0, block, state,
           np.array([0.5, -0.5]), 1e-6)
