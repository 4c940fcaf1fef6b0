"""Longitudinal speed profiles: cruise at the limit, slow for curves, follow a lead, stop at a point.

A profile is integrated forward over the trajectory horizon from the ego's speed. Stops use the
constant deceleration that ends exactly at the stop point (``v^2 / 2d``), started once that
deceleration reaches a comfortable share of ``comfort_decel_mps2``, so the car stops on the line
rather than creeping up to it; a moving lead uses the IDM interaction term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from annieway_gym.world.geometry import FloatArray
from fsm_baseline.motion.kernels import SIM_DT_S, SQUARE, brake_back, speed_profile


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
    v = np.ascontiguousarray(v, dtype=np.float64)  # the pass runs on doubles (a new array: changed in place)
    if len(v) < 2:
        return v
    s = np.ascontiguousarray(stations_m, dtype=np.float64)
    if len(s) < len(v):
        raise IndexError("curve_speed_limits: fewer stations than curvatures")
    brake_back(v, s, decel_mps2, SQUARE)  # the backward pass: reach each limit with decel_mps2 (compiled)
    return v


def integrate_profile(
        v0_mps: float, plan: SpeedPlan, limits: ProfileLimits, horizon_s: float, dt_s: float,
        curve_stations_m: FloatArray | None = None, curve_speeds_mps: FloatArray | None = None) -> Profile:
    """Integrate the speed along the path for ``horizon_s`` and sample every ``dt_s``.

    The integration steps ``SIM_DT_S`` from ``max(v0, 0)``: the acceleration is the cruise term
    ``gain * (min(target, curve limit at s + v / 2) - v)``, lowered by the IDM term of a moving
    lead and by the stop term, clamped to ``[-max_decel, max_accel]``; the speed never below
    zero, the car held on the stop point once it reaches it below 0.5 m/s. It is sequential (the
    stop and IDM terms depend on the state reached) and runs compiled
    (:func:`fsm_baseline.motion.kernels.speed_profile`, the same floats as the Python form in
    ``tests/fsm_baseline/motion/profile_reference.py``). It reads only the part of the curve
    limits the car can reach: its speed never exceeds ``V = max(v0, target)`` (every term but
    the cruise term only brakes, and the cruise term closes a fraction ``gain * step < 1`` of
    the gap to a target at most ``target``), so the look-ups stay below ``V * (horizon + 0.5 s)``.
    Once the car stands (no lead, a step changes nothing) the later steps repeat that one.
    """
    if curve_stations_m is None or curve_speeds_mps is None:
        cs = cv = _NO_CURVE
    else:
        cs = np.ascontiguousarray(curve_stations_m, dtype=np.float64)
        cv = np.ascontiguousarray(curve_speeds_mps, dtype=np.float64)
        if len(cs) != len(cv):
            raise ValueError("integrate_profile: curve stations and speeds of different lengths")
    out = speed_profile(*profile_kernel_args(v0_mps, plan, limits, horizon_s, dt_s), cs, cv, SQUARE)
    return Profile(out[0], out[1], out[2], out[3])


ProfileArgs = tuple[float, float, bool, float, bool, float, float, float, float, float, float, float, float, float,
                    int, int, float]


def profile_kernel_args(v0_mps: float, plan: SpeedPlan, limits: ProfileLimits, horizon_s: float, dt_s: float
                        ) -> ProfileArgs:
    """The plan, the limits and the sampling as the profile kernels take them (``kernels.speed_profile``'s
    arguments up to the curve): the stop point the nearer of the plan's and the path end."""
    stop_at = plan.stop_at_m
    if plan.path_end_m is not None:
        stop_at = plan.path_end_m if stop_at is None else min(stop_at, plan.path_end_m)
    lead_gap = plan.lead_gap_m
    return (v0_mps, plan.target_speed_mps, stop_at is not None, stop_at if stop_at is not None else 0.0,
            lead_gap is not None, lead_gap if lead_gap is not None else 0.0, plan.lead_speed_mps,
            limits.max_accel_mps2, limits.comfort_decel_mps2, limits.max_decel_mps2, limits.standstill_gap_m,
            limits.time_gap_s, limits.speed_gain_1ps, limits.brake_start_fraction,
            max(round(horizon_s / SIM_DT_S), 0),  # a negative horizon steps nothing, as zero does
            max(round(horizon_s / dt_s), 1) + 1, dt_s)


_NO_CURVE = np.empty(0)
_NO_CURVE.flags.writeable = False


def stopping_distance_m(v_mps: float, decel_mps2: float) -> float:
    return v_mps * v_mps / (2.0 * max(decel_mps2, 1e-6))
