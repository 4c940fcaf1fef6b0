"""Longitudinal speed profiles: cruise at the limit, slow for curves, follow a lead, stop at a point.

A profile is integrated forward over the trajectory horizon from the ego's speed. Stops use the
constant deceleration that ends exactly at the stop point (``v^2 / 2d``), started once that
deceleration reaches a comfortable share of ``comfort_decel_mps2``, so the car stops on the line
rather than creeping up to it; a moving lead uses the IDM interaction term.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from annieway_gym.world.geometry import FloatArray

SIM_DT_S = 0.05


@dataclass(frozen=True, slots=True)
class SpeedPlan:
    """What limits the speed along a path (stations relative to the ego, metres)."""

    target_speed_mps: float
    stop_at_m: float | None = None  # a point the front bumper must stop at (stop line, queue position)
    lead_gap_m: float | None = None  # bumper-to-bumper gap to a moving lead
    lead_speed_mps: float = 0.0
    path_end_m: float | None = None  # the path ends here: stop at it


@dataclass(frozen=True, slots=True)
class ProfileLimits:
    max_accel_mps2: float = 1.5
    comfort_decel_mps2: float = 2.0
    max_decel_mps2: float = 3.5
    standstill_gap_m: float = 7.5
    time_gap_s: float = 1.5
    curve_lateral_accel_mps2: float = 2.0
    speed_gain_1ps: float = 1.2  # speed tracking gain of the cruise term
    brake_start_fraction: float = 0.6  # start a stop when v^2/2d reaches this x comfort decel


@dataclass(frozen=True, slots=True)
class Profile:
    """Samples of time, station, speed and acceleration."""

    t_s: FloatArray
    s_m: FloatArray
    v_mps: FloatArray
    a_mps2: FloatArray


def curve_speed_limits(curvature_1pm: FloatArray, stations_m: FloatArray, lateral_accel_mps2: float,
                       decel_mps2: float, cap_mps: float | FloatArray) -> FloatArray:
    """Allowed speed at each station: the curve limit (and a per-station cap such as the speed
    limit of each lane ahead), braked back to earlier stations."""
    v = np.minimum(np.sqrt(lateral_accel_mps2 / np.maximum(np.abs(curvature_1pm), 1e-6)), cap_mps)
    vl: list[float] = v.tolist()  # the pass is sequential: Python floats, not numpy scalars
    sl: list[float] = np.asarray(stations_m, dtype=np.float64).tolist()
    two_d = 2.0 * decel_mps2
    sqrt = math.sqrt
    nxt = vl[-1] if vl else 0.0
    for i in range(len(vl) - 2, -1, -1):  # backward pass: reach each limit with decel_mps2
        nxt = min(vl[i], sqrt(nxt**2 + two_d * (sl[i + 1] - sl[i])))
        vl[i] = nxt
    return np.asarray(vl, dtype=np.float64)


def integrate_profile(v0_mps: float, plan: SpeedPlan, limits: ProfileLimits, horizon_s: float, dt_s: float,
                      curve_stations_m: FloatArray | None = None, curve_speeds_mps: FloatArray | None = None
                      ) -> Profile:
    """Integrate the speed along the path for ``horizon_s`` and sample every ``dt_s``.

    The integration is sequential (the stop and IDM terms depend on the state reached), so the
    loop runs on Python floats with the constant terms hoisted: numpy scalars and a call per
    step would cost more than the arithmetic itself.
    """
    n_out = max(round(horizon_s / dt_s), 1) + 1
    out_t = np.arange(n_out, dtype=np.float64) * dt_s
    t = s = 0.0
    v = max(v0_mps, 0.0)
    lead_gap = plan.lead_gap_m
    stop_at = plan.stop_at_m
    if plan.path_end_m is not None:
        stop_at = plan.path_end_m if stop_at is None else min(stop_at, plan.path_end_m)
    curve: tuple[list[float], list[float]] | None = None
    if curve_stations_m is not None and curve_speeds_mps is not None and len(curve_stations_m):
        curve = (np.asarray(curve_stations_m, dtype=np.float64).tolist(),
                 np.asarray(curve_speeds_mps, dtype=np.float64).tolist())
    ts, ss, vs, as_ = [0.0], [0.0], [v], [0.0]
    steps = round(horizon_s / SIM_DT_S)
    a = 0.0
    # the terms that do not change along the horizon
    target0, gain, lead_speed = plan.target_speed_mps, limits.speed_gain_1ps, plan.lead_speed_mps
    a_max, d_max = limits.max_accel_mps2, limits.max_decel_mps2
    s0_gap, time_gap = limits.standstill_gap_m, limits.time_gap_s
    idm_den = 2.0 * math.sqrt(limits.max_accel_mps2 * limits.comfort_decel_mps2)
    v_des = max(plan.target_speed_mps, 0.1)
    brake_at = limits.brake_start_fraction * limits.comfort_decel_mps2
    interp, xp, fp = _interp, curve[0] if curve else [], curve[1] if curve else []
    for _ in range(steps):
        # the acceleration: cruise (or curve) term, IDM lead term, stop term, limits
        target = min(target0, interp(s + v * 0.5, xp, fp)) if curve is not None else target0
        a = gain * (target - v)
        if lead_gap is not None:
            s_star = s0_gap + v * time_gap + v * (v - lead_speed) / idm_den
            a_idm = a_max * (1.0 - (v / v_des) ** 4 - (max(s_star, 0.0) / max(lead_gap, 0.1)) ** 2)
            a = min(a, a_idm)
        if stop_at is not None:
            d = stop_at - s
            if d <= 0.02:
                a = min(a, -d_max) if v > 0 else min(a, 0.0)
            else:
                needed = v * v / (2.0 * d)
                if needed >= brake_at:
                    a = min(a, -needed)
                elif v < 0.5 and d < 0.5:
                    a = min(a, 0.3 - v)
        a = min(max(a, -d_max), a_max)
        # -- step
        v_next = max(v + a * SIM_DT_S, 0.0)
        s_next = s + 0.5 * (v + v_next) * SIM_DT_S
        if stop_at is not None and s_next >= stop_at and v_next < 0.5:
            s_next, v_next = max(stop_at, s), 0.0
        if lead_gap is not None:
            lead_gap += (lead_speed - 0.5 * (v + v_next)) * SIM_DT_S
        t += SIM_DT_S
        s, v = s_next, v_next
        ts.append(t)
        ss.append(s)
        vs.append(v)
        as_.append(a)
    tt = np.asarray(ts)
    a_arr = np.asarray(as_)
    a_arr[0] = a_arr[1] if len(a_arr) > 1 else 0.0
    return Profile(out_t, np.interp(out_t, tt, ss), np.interp(out_t, tt, vs), np.interp(out_t, tt, a_arr))


def _interp(x: float, xp: list[float], fp: list[float]) -> float:
    """``np.interp`` for one point (same branches, same arithmetic, so the same float)."""
    if x < xp[0]:
        return fp[0]
    j = bisect.bisect_right(xp, x) - 1
    if j >= len(xp) - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


def stopping_distance_m(v_mps: float, decel_mps2: float) -> float:
    return v_mps * v_mps / (2.0 * max(decel_mps2, 1e-6))
