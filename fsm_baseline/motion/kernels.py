"""Compiled loops of the trajectory stage: the speed-profile integration and the sampling along a path.

Every ``PlannerContext.drive`` (one or more a planner cycle) integrates the speed over the horizon
(120 steps of a sequential float loop: the stop and IDM terms depend on the state reached) and
samples the result along the path (a handful of ``np.interp`` calls); a new route-ahead polyline
also brakes its curve limits back vertex by vertex. On Python floats and numpy calls that was
about 0.2 ms a cycle, a fifth of the cycle; compiled with numba, one call does the integration
and the sampling in a few tens of µs, most of it libm's ``pow`` of the IDM term (which the exact
result needs) and the call.

The kernels must give the same floats as the Python forms they replace (the planner's output is
compared bit for bit). numba compiles without fast-math, so every operation is the IEEE operation
of the Python form, in the same order; ``min``/``max`` are the same comparisons; the interpolation
is numpy's ``interp`` written out (its search result, exact-hit and NaN rules). One trap: LLVM
rewrites ``pow(x, 2.0)`` with a *constant* exponent into ``x * x``, which rounds differently from
libm's ``pow`` (what Python's ``x ** 2`` calls) for about one operand in a thousand, so the squares
are ``math.pow`` of an exponent passed in at run time (``pow(x, 4.0)`` is left as the ``pow``
call). Where a power overflows, Python raises OverflowError and the kernels give inf (speeds or
gap ratios beyond 1e70, no input the planner sees). The tests
(``tests/fsm_baseline/motion/test_motion_kernels.py``) check each kernel against the Python form
(``profile_reference.py`` next to them) on random plans and paths.

The entry kernels are compiled for their one signature when this module is imported (the helpers
with them); all are cached next to this file (``cache=True``), so only the first process
after an install pays the compile (seconds). A vehicle runtime calls :func:`warm_up` before it
engages, so that no cycle pays a compile or a cache load.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

SIM_DT_S = 0.05  # the integration step (``profile.SIM_DT_S``)
SQUARE = 2.0  # the exponent of the IDM's square, passed to the kernel at run time (see above)

# The entry kernels have one signature each, compiled at import (or loaded from the cache): float64
# C-contiguous arrays, read-only in the signature so that read-only and writeable arrays both pass
# without a compile of their own in a cycle (any other array is refused rather than compiled for).
_F8, _B1, _I8 = types.float64, types.boolean, types.int64
_ROW = types.Array(_F8, 1, "C", readonly=True)
_BLOCK = types.Array(_F8, 2, "C")
_MUT_ROW = types.Array(_F8, 1, "C")
_BRAKE_BACK = types.none(_MUT_ROW, _ROW, _F8, _F8)
_SPEED_PROFILE = _BLOCK(_F8, _F8, _B1, _F8, _B1, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _I8, _I8, _F8,
                        _ROW, _ROW, _F8)
_PATH_SAMPLES = _BLOCK(_ROW, _ROW, _ROW, _ROW, _F8, _ROW, _ROW, _ROW, _ROW, _ROW, _ROW, _B1, _B1)
_TRAJECTORY_SAMPLES = _BLOCK(_F8, _F8, _B1, _F8, _B1, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _F8, _I8, _I8, _F8,
                             _F8, _ROW, _ROW, _ROW, _ROW, _ROW, _ROW, _B1, _ROW, _B1, _F8)


@njit(cache=True)
def _bisect_right(a: np.ndarray, n: int, x: float) -> int:
    """``bisect.bisect_right(a[:n], x)`` (the same comparisons, so the same index for NaN too)."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _locate(x: float, xp: np.ndarray, j: int) -> int:
    """The last index of ``xp`` (non-decreasing) whose station is at or before ``x``, -1 before the first.

    ``j`` is that index for an earlier, not larger point (the look-ups of a profile come in order:
    walk on from it), or -2 for none (bisect). numpy's search gives the same index: for a
    non-decreasing ``xp`` it is the one ``j`` with ``xp[j] <= x < xp[j + 1]``.
    """
    n = len(xp)
    if j < -1 or x != x or (j >= 0 and x < xp[j]):
        return _bisect_right(xp, n, x) - 1
    while j + 1 < n and xp[j + 1] <= x:
        j += 1
    return j


@njit(cache=True)
def _interp_at(x: float, j: int, xp: np.ndarray, fp: np.ndarray) -> float:
    """``np.interp(x, xp, fp)`` at one point, with ``j = _locate(x, xp, ...)``, ``xp`` non-empty.

    numpy's rules: one station gives ``fp[0]`` everywhere; a NaN point gives NaN; before the first
    station its value, on a station or from the last one on the station's value; else
    ``slope * (x - xp[j]) + fp[j]``, and where that is NaN the same from the right end, then
    ``fp[j]`` for a flat stretch.
    """
    n = len(xp)
    if n == 1:
        return fp[0]
    if x != x:
        return x
    if j < 0:
        return fp[0]
    if j >= n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if out != out:
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if out != out and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


@njit(cache=True)
def _interp(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """``np.interp(x, xp, fp)`` at one point (``xp`` non-decreasing, non-empty)."""
    return _interp_at(x, _locate(x, xp, -2), xp, fp)


@njit(cache=True)
def _curve_cell(xp: np.ndarray, fp: np.ndarray, n: int, x: float) -> tuple[float, float, bool, float, float, int]:
    """``profile._curve_cell`` on the first ``n`` curve stations: ``(lo, hi, flat, f0, slope, j)``."""
    if n == 0:
        return -math.inf, math.inf, True, math.inf, 0.0, -1
    if x < xp[0]:
        return -math.inf, xp[0], True, fp[0], 0.0, -1
    j = _bisect_right(xp, n, x) - 1
    if j >= n - 1:
        return xp[n - 1], math.inf, True, fp[n - 1], 0.0, j
    return xp[j], xp[j + 1], False, fp[j], (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]), j


@njit(cache=True)
def _may_bind(fp: np.ndarray, n: int, target_mps: float) -> bool:
    """``profile._may_bind`` on the first ``n`` curve speeds (``min``/``max`` as the builtins compare)."""
    if n == 0:
        return False
    lo = hi = fp[0]
    for i in range(1, n):
        if fp[i] < lo:
            lo = fp[i]
    for i in range(1, n):
        if fp[i] > hi:
            hi = fp[i]
    return not ((lo >= target_mps and lo == hi) or lo - target_mps > 1e-9 * (1.0 + abs(hi)))


@njit(cache=True)
def _profile(  # noqa: C901  (one sequential loop, the plan and limits unpacked)
        v0_mps: float, target_mps: float, has_stop: bool, stop_m: float, has_lead: bool, lead_gap_m: float,
        lead_speed_mps: float, max_accel_mps2: float, comfort_decel_mps2: float, max_decel_mps2: float,
        standstill_gap_m: float, time_gap_s: float, speed_gain_1ps: float, brake_start_fraction: float,
        steps: int, n_out: int, dt_out_s: float, curve_stations_m: np.ndarray, curve_speeds_mps: np.ndarray,
        square: float) -> np.ndarray:
    """See :func:`speed_profile`."""
    v = 0.0 if 0.0 > v0_mps else v0_mps  # max(v0, 0.0)
    # the curve limits the integration can read (profile's former _reachable_curve)
    n_xp = len(curve_stations_m)
    if n_xp and speed_gain_1ps * SIM_DT_S <= 1.0:
        v_max = v
        if target_mps > v_max:
            v_max = target_mps
        if 0.0 > v_max:
            v_max = 0.0
        reach = v_max * (steps * SIM_DT_S + 0.5) * (1.0 + 1e-9) + 1e-6
        cut = _bisect_right(curve_stations_m, n_xp, reach) + 1
        if cut < n_xp:
            n_xp = cut
    xp, fp = curve_stations_m, curve_speeds_mps
    # the steps: station, speed and acceleration at each (rows of one block)
    steps_sva = np.empty((3, steps + 1))
    ss, vs, as_ = steps_sva[0], steps_sva[1], steps_sva[2]
    s = 0.0
    ss[0], vs[0], as_[0] = 0.0, v, 0.0
    a = 0.0
    target0, gain, lead_speed = target_mps, speed_gain_1ps, lead_speed_mps
    a_max, d_max = max_accel_mps2, max_decel_mps2
    neg_d_max = -d_max
    idm_den = 2.0 * math.sqrt(max_accel_mps2 * comfort_decel_mps2)
    v_des = 0.1 if 0.1 > target_mps else target_mps  # max(target, 0.1)
    brake_at = brake_start_fraction * comfort_decel_mps2
    dt = SIM_DT_S
    gap, stop = lead_gap_m, stop_m
    curve = _may_bind(fp, n_xp, target0)
    lo, hi, flat, f0, slope, j = _curve_cell(xp, fp, n_xp, v * 0.5)
    k = 0
    while k < steps:
        # the acceleration: cruise (or curve) term, IDM lead term, stop term, limits
        if curve:
            x = s + v * 0.5
            if x >= hi or x < lo:
                if x >= hi and j + 2 < n_xp and x < xp[j + 2]:  # on to the next stretch: the usual move
                    j += 1
                    lo, hi, f0 = hi, xp[j + 1], fp[j]
                    slope = (fp[j + 1] - f0) / (hi - lo)
                    flat = False
                else:
                    lo, hi, flat, f0, slope, j = _curve_cell(xp, fp, n_xp, x)
            c = f0 if flat or x == lo else slope * (x - lo) + f0
            a = gain * ((c if c < target0 else target0) - v)
        else:
            a = gain * (target0 - v)
        if has_lead:
            s_star = standstill_gap_m + v * time_gap_s + v * (v - lead_speed) / idm_den
            a_idm = a_max * (1.0 - math.pow(v / v_des, 4.0) - math.pow((0.0 if 0.0 > s_star else s_star)
                                                                       / (0.1 if 0.1 > gap else gap), square))
            if a_idm < a:
                a = a_idm
        if has_stop:
            d = stop - s
            if d <= 0.02:
                if v > 0:
                    if neg_d_max < a:
                        a = neg_d_max
                elif 0.0 < a:
                    a = 0.0
            else:
                needed = v * v / (2.0 * d)
                if needed >= brake_at:
                    if -needed < a:
                        a = -needed
                elif v < 0.5 and d < 0.5 and 0.3 - v < a:
                    a = 0.3 - v
        if neg_d_max > a:
            a = neg_d_max
        if a_max < a:
            a = a_max
        # -- step
        v_next = v + a * dt
        if 0.0 > v_next:
            v_next = 0.0
        s_next = s + 0.5 * (v + v_next) * dt
        if has_stop and s_next >= stop and v_next < 0.5:
            s_next, v_next = (s if s > stop else stop), 0.0
        ss[k + 1], vs[k + 1], as_[k + 1] = s_next, v_next, a
        if has_lead:
            gap += (lead_speed - 0.5 * (v + v_next)) * dt
        elif s_next == s and v_next == v:  # standing: every later step is this one
            for i in range(k + 2, steps + 1):
                ss[i], vs[i], as_[i] = s, v, a
            break
        s, v = s_next, v_next
        k += 1
    as_[0] = as_[1] if steps > 0 else 0.0
    # the step times, summed step by step, and the samples at the output times
    ts = np.empty(steps + 1)
    t = 0.0
    ts[0] = 0.0
    for i in range(steps):
        t += SIM_DT_S
        ts[i + 1] = t
    out = np.empty((4, n_out))
    j = -2
    for i in range(n_out):
        ti = i * dt_out_s
        j = _locate(ti, ts, j)
        out[0, i] = ti
        out[1, i] = _interp_at(ti, j, ts, ss)
        out[2, i] = _interp_at(ti, j, ts, vs)
        out[3, i] = _interp_at(ti, j, ts, as_)
    return out


@njit(cache=True)
def _samples(
        t_s: np.ndarray, s_m: np.ndarray, v_mps: np.ndarray, a_mps2: np.ndarray, start_station_m: float,
        stations_m: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, curvature_1pm: np.ndarray, mids_m: np.ndarray,
        heading_rad: np.ndarray, has_heading: bool, reverse: bool) -> np.ndarray:
    """See :func:`path_samples`."""
    n = len(s_m)
    out = np.empty((7, n))
    end = stations_m[len(stations_m) - 1]
    n_mids = len(mids_m)
    tau = 2.0 * math.pi
    j = j_mid = -2
    for i in range(n):
        s = start_station_m + s_m[i]
        s = s if s > 0.0 or s != s else 0.0  # np.maximum(s, 0.0)
        s = s if s < end or s != s else end  # np.minimum(s, end)
        j = _locate(s, stations_m, j)
        out[0, i] = t_s[i]
        out[1, i] = _interp_at(s, j, stations_m, x_m)
        out[2, i] = _interp_at(s, j, stations_m, y_m)
        if not has_heading:
            yaw = 0.0
        elif n_mids > 1:
            j_mid = _locate(s, mids_m, j_mid)
            yaw = _interp_at(s, j_mid, mids_m, heading_rad)
        else:
            yaw = heading_rad[0]
        k = _interp_at(s, j, stations_m, curvature_1pm)
        if reverse:
            yaw = yaw + math.pi
            k = -k
        w = yaw + math.pi  # np.remainder(w, tau): fmod, moved to the sign of tau, signed zero of tau
        mod = np.fmod(w, tau)
        if mod != 0.0:
            if (tau < 0) != (mod < 0):
                mod += tau
        else:
            mod = math.copysign(0.0, tau)
        out[3, i] = mod - math.pi
        vi = v_mps[i]
        out[4, i] = vi if vi > 0.0 or vi != vi else 0.0  # np.maximum(v, 0.0)
        out[5, i] = a_mps2[i]
        out[6, i] = k
    return out


@njit(_SPEED_PROFILE, cache=True)
def speed_profile(
        v0_mps: float, target_mps: float, has_stop: bool, stop_m: float, has_lead: bool, lead_gap_m: float,
        lead_speed_mps: float, max_accel_mps2: float, comfort_decel_mps2: float, max_decel_mps2: float,
        standstill_gap_m: float, time_gap_s: float, speed_gain_1ps: float, brake_start_fraction: float,
        steps: int, n_out: int, dt_out_s: float, curve_stations_m: np.ndarray, curve_speeds_mps: np.ndarray,
        square: float) -> np.ndarray:
    """``integrate_profile``'s samples as rows (time, station, speed, acceleration) of one (4, n_out) array.

    ``stop_m`` is the stop point (the nearer of the plan's stop point and path end) where
    ``has_stop``; ``steps`` integration steps of ``SIM_DT_S`` are sampled every ``dt_out_s``;
    the curve limits are (stations, speeds) of one length, possibly none; ``square`` is
    ``SQUARE``. The steps are those of the Python form: the curve cut just beyond the reach, the
    stretch of the curve that holds the look-up point kept while it does, the standing tail
    filled in.
    """
    return _profile(v0_mps, target_mps, has_stop, stop_m, has_lead, lead_gap_m, lead_speed_mps, max_accel_mps2,
                    comfort_decel_mps2, max_decel_mps2, standstill_gap_m, time_gap_s, speed_gain_1ps,
                    brake_start_fraction, steps, n_out, dt_out_s, curve_stations_m, curve_speeds_mps, square)


@njit(_PATH_SAMPLES, cache=True)
def path_samples(
        t_s: np.ndarray, s_m: np.ndarray, v_mps: np.ndarray, a_mps2: np.ndarray, start_station_m: float,
        stations_m: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, curvature_1pm: np.ndarray, mids_m: np.ndarray,
        heading_rad: np.ndarray, has_heading: bool, reverse: bool) -> np.ndarray:
    """``trajectory_along``'s arrays as rows (t, x, y, yaw, v, a, curvature) of one (7, n) array.

    The profile's stations (relative to ``start_station_m``) clamped to the path (``stations_m``,
    non-decreasing, non-empty); the path's coordinates, segment heading (at the segment middles
    ``mids_m``; zero without ``has_heading``) and curvature interpolated there; ``reverse``: the
    car faces against its travel (yaw + pi, curvature negated). The yaw wrapped to [-pi, pi) as
    ``np.remainder`` wraps it, the speed clamped at zero as ``np.maximum`` clamps it.
    """
    return _samples(t_s, s_m, v_mps, a_mps2, start_station_m, stations_m, x_m, y_m, curvature_1pm, mids_m,
                    heading_rad, has_heading, reverse)


@njit(_TRAJECTORY_SAMPLES, cache=True)
def trajectory_samples(
        v0_mps: float, target_mps: float, has_stop: bool, stop_m: float, has_lead: bool, lead_gap_m: float,
        lead_speed_mps: float, max_accel_mps2: float, comfort_decel_mps2: float, max_decel_mps2: float,
        standstill_gap_m: float, time_gap_s: float, speed_gain_1ps: float, brake_start_fraction: float,
        steps: int, n_out: int, dt_out_s: float, start_station_m: float, stations_m: np.ndarray, x_m: np.ndarray,
        y_m: np.ndarray, curvature_1pm: np.ndarray, mids_m: np.ndarray, heading_rad: np.ndarray,
        has_heading: bool, curve_speeds_mps: np.ndarray, reverse: bool, square: float) -> np.ndarray:
    """:func:`path_samples` of :func:`speed_profile` in one call, the curve limits given at the path's
    vertices (their stations ``stations_m - start_station_m``, as the caller would subtract them)."""
    rel = np.empty(len(stations_m))
    for i in range(len(stations_m)):
        rel[i] = stations_m[i] - start_station_m
    prof = _profile(v0_mps, target_mps, has_stop, stop_m, has_lead, lead_gap_m, lead_speed_mps, max_accel_mps2,
                    comfort_decel_mps2, max_decel_mps2, standstill_gap_m, time_gap_s, speed_gain_1ps,
                    brake_start_fraction, steps, n_out, dt_out_s, rel, curve_speeds_mps, square)
    return _samples(prof[0], prof[1], prof[2], prof[3], start_station_m, stations_m, x_m, y_m, curvature_1pm,
                    mids_m, heading_rad, has_heading, reverse)


@njit(_BRAKE_BACK, cache=True)
def brake_back(limit_mps: np.ndarray, stations_m: np.ndarray, decel_mps2: float, square: float) -> None:
    """``curve_speed_limits``' backward pass, in place: each limit lowered to what braking at
    ``decel_mps2`` from the (already lowered) next one allows, ``sqrt(next^2 + 2 d (s[i+1] - s[i]))``.

    ``stations_m`` has at least ``len(limit_mps)`` entries; a negative root raises ValueError, as
    ``math.sqrt`` does.
    """
    nxt = limit_mps[len(limit_mps) - 1]
    for i in range(len(limit_mps) - 2, -1, -1):
        arg = math.pow(nxt, square) + (2.0 * decel_mps2) * (stations_m[i + 1] - stations_m[i])
        if arg < 0.0:
            raise ValueError("math domain error")
        braked = math.sqrt(arg)
        nxt = braked if braked < limit_mps[i] else limit_mps[i]  # min(limit, braked)
        limit_mps[i] = nxt


_POINTS = types.Array(_F8, 2, "C", readonly=True)
# rows of :func:`path_geometry`'s vertex block, and of its segment block
GEO_STATION, GEO_CURVATURE, GEO_X, GEO_Y = range(4)
GEO_HEADING, GEO_MID = range(2)


@njit(types.Tuple((_BLOCK, _BLOCK))(_POINTS), cache=True)
def path_geometry(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``paths.PathGeometry.of`` of a polyline of three or more vertices, the same floats: per vertex
    (rows ``GEO_*``) its station (``cumulative_length``), curvature (``paths._curvature``) and x, y;
    per segment its unwrapped heading (``paths.unwrap_rad`` of the segments' ``atan2``) and the
    station of its middle.

    Written out with numpy's operations in their order: ``np.mod``'s float modulo (Python's, as
    numba's ``%``), the unwrap corrections' running sum, and the smoothing's ``np.convolve`` with five
    fifths as the running sum of the five products (as numpy's dot of five terms sums them).
    """
    n = len(points)
    vert = np.empty((4, n))
    seg = np.empty((2, n - 1))
    vert[GEO_STATION, 0] = 0.0
    ds = np.empty(n - 1)
    raw = np.empty(n - 1)
    for i in range(n - 1):
        dx, dy = points[i + 1, 0] - points[i, 0], points[i + 1, 1] - points[i, 1]
        h = math.hypot(dx, dy)
        vert[GEO_STATION, i + 1] = vert[GEO_STATION, i] + h
        ds[i] = h if h >= 1e-6 else 1e-6  # np.maximum(hypot, 1e-6)
        raw[i] = math.atan2(dy, dx)
    for i in range(n):
        vert[GEO_X, i], vert[GEO_Y, i] = points[i, 0], points[i, 1]
    # unwrap_rad: the corrections' running sum added after the first heading
    seg[GEO_HEADING, 0] = raw[0]
    run = 0.0
    for i in range(n - 2):
        dd = raw[i + 1] - raw[i]
        ddmod = (dd + math.pi) % math.tau - math.pi
        if ddmod == -math.pi and dd > 0:
            ddmod = math.pi
        correct = ddmod - dd
        if abs(dd) < math.pi:
            correct = 0.0
        run = correct if i == 0 else run + correct
        seg[GEO_HEADING, i + 1] = raw[i + 1] + run
    for i in range(n - 1):
        seg[GEO_MID, i] = 0.5 * (vert[GEO_STATION, i + 1] + vert[GEO_STATION, i])
    # _curvature: the heading change per metre at the inner vertices, the ends repeated, then smoothed
    k = np.empty(n)
    for i in range(n - 2):
        k[i + 1] = (seg[GEO_HEADING, i + 1] - seg[GEO_HEADING, i]) / (0.5 * (ds[i + 1] + ds[i]))
    k[0], k[n - 1] = k[1], k[n - 2]
    if n >= 5:
        padded = np.empty(n + 4)
        padded[0] = padded[1] = k[0]
        padded[2:n + 2] = k
        padded[n + 2] = padded[n + 3] = k[n - 1]
        fifth = 1.0 / 5.0
        for i in range(n):
            total = 0.0
            for j in range(5):
                total += padded[i + j] * fifth
            vert[GEO_CURVATURE, i] = total
    else:
        vert[GEO_CURVATURE] = k
    return vert, seg


def warm_up() -> None:
    """Compile (or load from the cache) every kernel of this module: call once before the first cycle."""
    xp = np.array([0.0, 1.0, 2.0])
    fp = np.array([3.0, 2.0, 2.5])
    plan = (1.0, 2.0, True, 5.0, True, 10.0, 1.0, 1.5, 2.0, 3.5, 7.5, 1.5, 1.2, 0.6, 4, 2, 0.2)
    prof = speed_profile(*plan, xp, fp, SQUARE)
    path_samples(prof[0], prof[1], prof[2], prof[3], 0.5, xp, fp, fp, fp, xp[1:], fp[1:], True, True)
    trajectory_samples(*plan, 0.5, xp, fp, fp, fp, xp[1:], fp[1:], True, fp, True, SQUARE)
    brake_back(fp.copy(), xp, 2.0, SQUARE)
    path_geometry(np.array([[0.0, 0.0], [1.0, 0.1], [2.0, 0.3], [3.0, 0.6], [4.0, 1.0]]))
    _interp(0.5, xp, fp)
    _curve_cell(xp, fp, 3, 0.5)
    _may_bind(fp, 3, 2.0)
