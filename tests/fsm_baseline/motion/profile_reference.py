"""The Python forms of the trajectory stage that ``fsm_baseline.motion.kernels`` replaces, unchanged.

``curve_speed_limits`` and ``integrate_profile`` (with ``_step``, ``_curve_cell``, ``_may_bind``,
``_reachable_curve``, ``_step_times``) are ``fsm_baseline/motion/profile.py``, ``trajectory_along``
is ``fsm_baseline/motion/paths.py`` as they were before the kernels (commit fcb4755): the
references the kernels must equal float for float (``test_motion_kernels.py``).
"""

from __future__ import annotations

import bisect
import functools
import math

import numpy as np

from annieway_gym.types import Gear, Trajectory, TurnSignal
from annieway_gym.world.geometry import FloatArray
from fsm_baseline.motion.paths import PathGeometry, path_geometry
from fsm_baseline.motion.profile import Profile, ProfileLimits, SpeedPlan

SIM_DT_S = 0.05


def curve_speed_limits(curvature_1pm: FloatArray, stations_m: FloatArray, lateral_accel_mps2: float,
                       decel_mps2: float, cap_mps: float | FloatArray) -> FloatArray:
    """Allowed speed at each station: the curve limit (and a per-station cap such as the speed
    limit of each lane ahead), braked back to earlier stations."""
    v = np.minimum(np.sqrt(lateral_accel_mps2 / np.maximum(np.abs(curvature_1pm), 1e-6)), cap_mps)
    vl: list[float] = v.tolist()  # the pass is sequential: Python floats, not numpy scalars
    if len(vl) < 2:
        return np.asarray(vl, dtype=np.float64)
    s = np.asarray(stations_m, dtype=np.float64)
    # 2 d (s[i+1] - s[i]) for every i at once: the same products as in the loop
    reach: list[float] = ((2.0 * decel_mps2) * (s[1:] - s[:-1])).tolist()
    sqrt = math.sqrt
    nxt = vl[-1]
    for i in range(len(vl) - 2, -1, -1):  # backward pass: reach each limit with decel_mps2
        braked = sqrt(nxt**2 + reach[i])
        nxt = braked if braked < vl[i] else vl[i]  # min(vl[i], braked)
        vl[i] = nxt
    return np.asarray(vl, dtype=np.float64)


def integrate_profile(
        v0_mps: float, plan: SpeedPlan, limits: ProfileLimits, horizon_s: float, dt_s: float,
        curve_stations_m: FloatArray | None = None, curve_speeds_mps: FloatArray | None = None) -> Profile:
    """Integrate the speed along the path for ``horizon_s`` and sample every ``dt_s``.

    The integration is sequential (the stop and IDM terms depend on the state reached), so it
    runs on Python floats (see :func:`_step`). Only the part of the curve limits the car can
    reach is read: its speed never exceeds ``V = max(v0, target)`` (every term but the cruise
    term only brakes, and the cruise term closes a fraction ``gain * step < 1`` of the gap to a
    target at most ``target``), so the stations looked up stay below ``V * (horizon + 0.5 s)``;
    the curve is cut just beyond that. Both give the same floats as stepping through the whole
    horizon with the whole curve.
    """
    v = max(v0_mps, 0.0)
    stop_at = plan.stop_at_m
    if plan.path_end_m is not None:
        stop_at = plan.path_end_m if stop_at is None else min(stop_at, plan.path_end_m)
    steps = round(horizon_s / SIM_DT_S)
    xp, fp = _reachable_curve(curve_stations_m, curve_speeds_mps, max(v, plan.target_speed_mps, 0.0), steps,
                              limits)
    ss, vs, as_ = _step(v, plan, limits, stop_at, steps, xp, fp)
    as_[0] = as_[1] if len(as_) > 1 else 0.0
    out_t = np.arange(max(round(horizon_s / dt_s), 1) + 1, dtype=np.float64) * dt_s
    tt = _step_times(steps)
    return Profile(out_t, np.interp(out_t, tt, ss), np.interp(out_t, tt, vs), np.interp(out_t, tt, as_))


@functools.lru_cache(maxsize=8)
def _step_times(steps: int) -> FloatArray:
    """The time of each of ``steps`` integration steps, summed step by step (read-only, kept)."""
    ts = [0.0]
    t = 0.0
    for _ in range(steps):
        t += SIM_DT_S
        ts.append(t)
    out = np.asarray(ts, dtype=np.float64)
    out.flags.writeable = False
    return out


def _curve_cell(xp: list[float], fp: list[float], x: float) -> tuple[float, float, bool, float, float, int]:
    """The stretch of the curve limits that holds ``x``, as ``np.interp`` at one point reads it.

    Returns ``(lo, hi, flat, f0, slope, j)``: for ``lo <= x < hi`` the limit is ``f0`` where
    ``flat`` or ``x == lo``, else ``slope * (x - lo) + f0`` (np.interp's arithmetic), with ``j``
    the index of the last station <= x (-1 before the first). Before the first station and from
    the last one on it is flat; without a curve it is ``inf`` everywhere.
    """
    if not xp:
        return -math.inf, math.inf, True, math.inf, 0.0, -1
    if x < xp[0]:
        return -math.inf, xp[0], True, fp[0], 0.0, -1
    j = bisect.bisect_right(xp, x) - 1  # the last station <= x
    if j >= len(xp) - 1:
        return xp[-1], math.inf, True, fp[-1], 0.0, j
    return xp[j], xp[j + 1], False, fp[j], (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]), j


def _may_bind(fp: list[float], target_mps: float) -> bool:
    """Whether a curve limit read from ``fp`` can be below ``target_mps``.

    Not where every limit is one value at or above the target (an interpolation between equal
    values is that value), nor where the lowest is above the target by more than the rounding of
    an interpolation; then the cruise term is the target's all along the horizon.
    """
    if not fp:
        return False
    lo, hi = min(fp), max(fp)
    return not ((lo >= target_mps and lo == hi) or lo - target_mps > 1e-9 * (1.0 + abs(hi)))


def _step(  # noqa: C901  (one sequential loop: a call per step would cost more than its arithmetic)
        v: float, plan: SpeedPlan, limits: ProfileLimits, stop_at: float | None, steps: int, xp: list[float],
        fp: list[float]) -> tuple[list[float], list[float], list[float]]:
    """Station, speed and acceleration at every integration step (index 0: the start).

    The loop runs on Python floats with the constant terms hoisted and ``min``/``max`` written as
    comparisons: numpy scalars and a call per step would cost more than the arithmetic itself
    (it is the planner's largest single cost, measured in bench_planner). The curve limit is
    read from the stretch of the curve that holds the look-up point, found again only when the
    point leaves it (every few steps). Once the car stands (no lead, position and speed
    unchanged by a step) every later step repeats that one, and is filled in without the
    arithmetic.
    """
    s = 0.0
    ss, vs, as_ = [0.0], [v], [0.0]
    append_s, append_v, append_a = ss.append, vs.append, as_.append
    a = 0.0
    # the terms that do not change along the horizon
    target0 = plan.target_speed_mps
    gain, lead_speed = limits.speed_gain_1ps, plan.lead_speed_mps
    a_max, d_max = limits.max_accel_mps2, limits.max_decel_mps2
    neg_d_max = -d_max
    s0_gap, time_gap = limits.standstill_gap_m, limits.time_gap_s
    idm_den = 2.0 * math.sqrt(limits.max_accel_mps2 * limits.comfort_decel_mps2)
    v_des = max(plan.target_speed_mps, 0.1)
    brake_at = limits.brake_start_fraction * limits.comfort_decel_mps2
    dt = SIM_DT_S
    has_lead, has_stop = plan.lead_gap_m is not None, stop_at is not None
    gap = plan.lead_gap_m if plan.lead_gap_m is not None else 0.0
    stop = stop_at if stop_at is not None else 0.0
    curve = _may_bind(fp, target0)
    lo, hi, flat, f0, slope, j = _curve_cell(xp, fp, v * 0.5)
    n_xp = len(xp)
    for k in range(steps):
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
                    lo, hi, flat, f0, slope, j = _curve_cell(xp, fp, x)
            c = f0 if flat or x == lo else slope * (x - lo) + f0
            a = gain * ((c if c < target0 else target0) - v)
        else:
            a = gain * (target0 - v)
        if has_lead:
            s_star = s0_gap + v * time_gap + v * (v - lead_speed) / idm_den
            a_idm = a_max * (1.0 - (v / v_des) ** 4 - ((0.0 if 0.0 > s_star else s_star)
                                                      / (0.1 if 0.1 > gap else gap)) ** 2)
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
        append_s(s_next)
        append_v(v_next)
        append_a(a)
        if has_lead:
            gap += (lead_speed - 0.5 * (v + v_next)) * dt
        elif s_next == s and v_next == v:  # standing: every later step is this one
            rest = steps - k - 1
            ss.extend([s] * rest)
            vs.extend([v] * rest)
            as_.extend([a] * rest)
            break
        s, v = s_next, v_next
    return ss, vs, as_


def _reachable_curve(stations_m: FloatArray | None, speeds_mps: FloatArray | None, v_max_mps: float, steps: int,
                     limits: ProfileLimits) -> tuple[list[float], list[float]]:
    """The curve limits as lists, cut just beyond the farthest station the integration looks up.

    With speeds at most ``v_max_mps`` (see :func:`integrate_profile`) the look-ups stay below
    ``v_max * (steps * SIM_DT_S + 0.5)``; the first station beyond that is kept, so every look-up
    interpolates between the same two stations as on the whole curve.
    """
    if stations_m is None or speeds_mps is None or not len(stations_m):
        return [], []
    cs = np.asarray(stations_m, dtype=np.float64)
    cv = np.asarray(speeds_mps, dtype=np.float64)
    if limits.speed_gain_1ps * SIM_DT_S <= 1.0:  # else the cruise term may overshoot: read it all
        reach = v_max_mps * (steps * SIM_DT_S + 0.5) * (1.0 + 1e-9) + 1e-6
        cut = int(cs.searchsorted(reach, side="right")) + 1  # the method: less overhead than np.searchsorted
        return cs[:cut].tolist(), cv[:cut].tolist()
    return cs.tolist(), cv.tolist()


def trajectory_along(points: FloatArray, start_station_m: float, profile: Profile, start_time_s: float,
                     gear: Gear = Gear.DRIVE, turn_signal: TurnSignal = TurnSignal.NONE,
                     geometry: PathGeometry | None = None) -> Trajectory:
    """Sample ``profile`` (stations relative to ``start_station_m``) along a path.

    ``geometry`` is ``points``' :class:`PathGeometry` when the caller has it already.
    """
    g = geometry if geometry is not None and geometry.points is points else path_geometry(points)
    stations = g.stations
    s = start_station_m + profile.s_m
    s_q = np.minimum(np.maximum(s, 0.0), stations[-1])  # np.clip, less overhead
    x, y = np.interp(s_q, stations, g.x_m), np.interp(s_q, stations, g.y_m)
    if g.seg_heading is None or g.mids is None:
        yaw = np.zeros_like(x)
    else:
        yaw = np.interp(s_q, g.mids, g.seg_heading) if len(g.mids) > 1 else np.full_like(s_q, g.seg_heading[0])
    k = np.interp(s_q, stations, g.curvature)
    if gear is Gear.REVERSE:
        yaw = yaw + math.pi  # the car faces against its direction of travel
        k = -k
    return Trajectory(t_s=profile.t_s.copy(), x_m=x, y_m=y, yaw_rad=np.remainder(yaw + math.pi, math.tau) - math.pi,
                      v_mps=np.maximum(profile.v_mps, 0.0), a_mps2=profile.a_mps2.copy(), curvature_1pm=k,
                      gear=gear, turn_signal=turn_signal, start_time_s=start_time_s)
