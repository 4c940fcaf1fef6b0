"""Motion helpers: the speed profile, path geometry and the drive() caches keep their results.

``integrate_profile`` skips what cannot change its result (curve limits beyond the reach, the
steps after the car stands); ``_stepped`` below steps the whole horizon with the builtins and is
the reference it must equal float for float.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
import pytest

from annieway_gym.types import Gear
from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline.motion.paths import (
    PathGeometry,
    path_curvature,
    path_geometry,
    sample_path,
    trajectory_along,
    unwrap_rad,
)
from fsm_baseline.motion.profile import Profile, ProfileLimits, SpeedPlan, curve_speed_limits, integrate_profile

SIM_DT_S = 0.05


def _interp_one(x: float, xp: list[float], fp: list[float]) -> float:
    if x < xp[0]:
        return fp[0]
    j = bisect.bisect_right(xp, x) - 1
    if j >= len(xp) - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


def _stepped(v0_mps: float, plan: SpeedPlan, limits: ProfileLimits, horizon_s: float, dt_s: float,
                      curve_stations_m: FloatArray | None = None, curve_speeds_mps: FloatArray | None = None
                      ) -> Profile:
    """Every step of the horizon, with ``min``/``max`` and one interpolation call per step."""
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
    interp, xp, fp = _interp_one, curve[0] if curve else [], curve[1] if curve else []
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



def _random_case(rng: np.random.Generator) -> tuple[float, SpeedPlan, ProfileLimits, FloatArray | None,
                                                    FloatArray | None]:
    v0 = float(rng.choice([0.0, rng.uniform(0, 15), rng.uniform(0, 0.6)]))
    stop = None if rng.random() < 0.3 else float(rng.choice([rng.uniform(-1, 80), rng.uniform(0, 1), 0.0]))
    lead = None if rng.random() < 0.5 else float(rng.uniform(-1, 60))
    end = None if rng.random() < 0.7 else float(rng.uniform(0, 100))
    plan = SpeedPlan(float(rng.uniform(0, 15)), stop, lead, float(rng.uniform(0, 10)), end)
    limits = ProfileLimits()
    if rng.random() < 0.2:  # also gains that overshoot within one step
        limits = ProfileLimits(speed_gain_1ps=float(rng.uniform(0.1, 30)), max_accel_mps2=float(rng.uniform(0.5, 4)))
    if rng.random() < 0.2:
        return v0, plan, limits, None, None
    n = int(rng.integers(1, 300))
    stations = np.concatenate([[0.0], np.cumsum(rng.uniform(0, 3, n - 1))]) - float(rng.uniform(0, 20))
    if n > 8 and rng.random() < 0.2:
        stations[5:8] = stations[5]  # repeated stations
    return v0, plan, limits, stations, np.minimum(rng.uniform(0, 20, n), 15.0)


@pytest.mark.parametrize("seed", range(4))
def test_profile_equals_stepping_the_whole_horizon(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(1500):
        v0, plan, limits, stations, speeds = _random_case(rng)
        ours = integrate_profile(v0, plan, limits, 6.0, 0.2, stations, speeds)
        ref = _stepped(v0, plan, limits, 6.0, 0.2, stations, speeds)
        for field in ("t_s", "s_m", "v_mps", "a_mps2"):
            assert np.array_equal(getattr(ours, field), getattr(ref, field)), field


def test_standing_at_the_stop_point_fills_the_horizon() -> None:
    plan = SpeedPlan(10.0, stop_at_m=0.0)
    ours = integrate_profile(0.0, plan, ProfileLimits(), 6.0, 0.2)
    ref = _stepped(0.0, plan, ProfileLimits(), 6.0, 0.2)
    assert np.array_equal(ours.v_mps, ref.v_mps) and np.array_equal(ours.s_m, ref.s_m)
    assert float(np.max(ours.v_mps)) == 0.0 and len(ours.t_s) == 31


def _curved(n: int = 80) -> FloatArray:
    s = np.linspace(0.0, 120.0, n)
    return np.column_stack([s, 8.0 * np.sin(s / 15.0)])


def test_path_geometry_is_kept_for_read_only_paths_only() -> None:
    line = _curved()
    fresh = path_geometry(line)
    assert path_geometry(line) is not fresh  # a writeable array may change: computed afresh
    line.flags.writeable = False
    kept = path_geometry(line)
    assert path_geometry(line) is kept
    assert np.array_equal(kept.stations, cumulative_length(line))
    assert np.array_equal(kept.curvature, path_curvature(line))
    assert path_geometry(line.copy()) is not kept


def test_trajectory_along_with_geometry_is_the_same() -> None:
    line = _curved()
    profile = integrate_profile(6.0, SpeedPlan(8.0), ProfileLimits(), 6.0, 0.2)
    plain = trajectory_along(line, 3.0, profile, 1.0, Gear.REVERSE)
    given = trajectory_along(line, 3.0, profile, 1.0, Gear.REVERSE, geometry=PathGeometry.of(line))
    for field in ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm"):
        assert np.array_equal(getattr(plain, field), getattr(given, field))
    x, _y, yaw = sample_path(line, cumulative_length(line), np.array([-1.0, 0.0, 10.0, 500.0]))
    assert x[0] == line[0, 0] and x[-1] == line[-1, 0] and np.isfinite(yaw).all()
    point = np.array([[2.0, 3.0]])
    x, _y, yaw = sample_path(point, np.zeros(1), np.array([0.0, 1.0]))
    assert list(x) == [2.0, 2.0] and list(yaw) == [0.0, 0.0]


def test_profile_record_is_a_profile() -> None:
    assert isinstance(integrate_profile(1.0, SpeedPlan(2.0), ProfileLimits(), 1.0, 0.2), Profile)
    assert math.isclose(float(integrate_profile(1.0, SpeedPlan(2.0), ProfileLimits(), 1.0, 0.2).t_s[-1]), 1.0)


@pytest.mark.parametrize(("horizon_s", "dt_s"), [(6.0, 0.2), (1.0, 0.2), (0.01, 0.2), (3.3, 0.07), (8.0, 0.05),
                                                (2.0, 0.5), (0.3, 1.0)])
def test_profile_sampling_equals_np_interp(horizon_s: float, dt_s: float) -> None:
    """The profile's samples are np.interp's at every output time (steps hit, missed, past the end)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        v0, plan, limits, stations, speeds = _random_case(rng)
        ours = integrate_profile(v0, plan, limits, horizon_s, dt_s, stations, speeds)
        ref = _stepped(v0, plan, limits, horizon_s, dt_s, stations, speeds)
        for field in ("t_s", "s_m", "v_mps", "a_mps2"):
            assert getattr(ours, field).tobytes() == getattr(ref, field).tobytes(), field


def _curvature_with_pad(points: FloatArray) -> FloatArray:
    """``path_curvature`` with np.pad: the form it replaces."""
    if len(points) < 3:
        return np.zeros(len(points))
    d = np.diff(points, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    ds = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)
    k_seg = np.diff(heading) / (0.5 * (ds[1:] + ds[:-1]))
    k = np.concatenate([[k_seg[0]], k_seg, [k_seg[-1]]])
    if len(k) >= 5:
        k = np.convolve(np.pad(k, 2, mode="edge"), np.ones(5) / 5.0, mode="valid")
    return k


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 30, 200])
def test_path_geometry_equals_its_parts(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(20):
        line = np.cumsum(rng.normal(0, 3, (n, 2)), axis=0)
        if n > 3 and rng.random() < 0.5:
            line[1] = line[2]  # a zero-length segment
        g = PathGeometry.of(line)
        stations = cumulative_length(line)
        assert g.curvature.tobytes() == _curvature_with_pad(line).tobytes() == path_curvature(line).tobytes()
        assert g.stations.tobytes() == stations.tobytes()
        if n >= 2:
            d = np.diff(line, axis=0)
            assert g.seg_heading is not None and g.mids is not None
            assert g.seg_heading.tobytes() == np.unwrap(np.arctan2(d[:, 1], d[:, 0])).tobytes()
            assert g.mids.tobytes() == (0.5 * (stations[1:] + stations[:-1])).tobytes()
        else:
            assert g.seg_heading is None and g.mids is None


def _trajectory_along_sampled(points: FloatArray, start_m: float, profile: Profile, gear: Gear) -> dict[str, bytes]:
    """``trajectory_along`` with sample_path and path_curvature: the form it replaces."""
    stations = cumulative_length(points)
    s = start_m + profile.s_m
    x, y, yaw = sample_path(points, stations, s)
    k = np.interp(np.clip(s, 0.0, stations[-1]), stations, path_curvature(points))
    if gear is Gear.REVERSE:
        yaw, k = yaw + math.pi, -k
    yaw = np.remainder(yaw + math.pi, math.tau) - math.pi
    return {"x_m": x.tobytes(), "y_m": y.tobytes(), "yaw_rad": yaw.tobytes(), "curvature_1pm": k.tobytes(),
            "v_mps": np.maximum(profile.v_mps, 0.0).tobytes(), "t_s": profile.t_s.tobytes()}


@pytest.mark.parametrize("n", [1, 2, 3, 7, 80])
def test_trajectory_along_equals_sampling_the_path(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(10):
        line = np.cumsum(rng.normal(0, 3, (n, 2)), axis=0)
        if rng.random() < 0.5:
            line.flags.writeable = False  # its geometry is kept
        profile = integrate_profile(float(rng.uniform(0, 10)), SpeedPlan(float(rng.uniform(0, 12))), ProfileLimits(),
                                    6.0, 0.2)
        for gear in (Gear.DRIVE, Gear.REVERSE):
            start = float(rng.uniform(-5, 30))
            got = trajectory_along(line, start, profile, 0.0, gear)
            ref = _trajectory_along_sampled(line, start, profile, gear)
            assert {f: getattr(got, f).tobytes() for f in ref} == ref


@pytest.mark.parametrize("level", [0.0, 0.5, 1.0, 1.0 + 1e-12, 2.0])
def test_profile_with_a_curve_limit_that_cannot_bind(level: float) -> None:
    """A curve limit at one value at or above the target (or well above it) is skipped: the same floats."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        v0, plan, limits, stations, speeds = _random_case(rng)
        if stations is None or speeds is None:
            continue
        speeds = np.full(len(stations), plan.target_speed_mps * level)
        if rng.random() < 0.3:
            speeds[-1] += 1e-9  # almost one value
        ours = integrate_profile(v0, plan, limits, 6.0, 0.2, stations, speeds)
        ref = _stepped(v0, plan, limits, 6.0, 0.2, stations, speeds)
        for field in ("t_s", "s_m", "v_mps", "a_mps2"):
            assert getattr(ours, field).tobytes() == getattr(ref, field).tobytes(), field


def _curve_speed_limits_min(curvature: FloatArray, stations: FloatArray, lateral: float, decel: float,
                            cap: float | FloatArray) -> FloatArray:
    """``curve_speed_limits`` with ``min`` and the station differences in the loop: the form it replaces."""
    v = np.minimum(np.sqrt(lateral / np.maximum(np.abs(curvature), 1e-6)), cap)
    vl, sl = v.tolist(), np.asarray(stations, dtype=np.float64).tolist()
    two_d = 2.0 * decel
    nxt = vl[-1] if vl else 0.0
    for i in range(len(vl) - 2, -1, -1):
        nxt = min(vl[i], math.sqrt(nxt**2 + two_d * (sl[i + 1] - sl[i])))
        vl[i] = nxt
    return np.asarray(vl, dtype=np.float64)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 50, 300])
def test_curve_speed_limits_equal_the_loop_with_min(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(20):
        curvature = rng.normal(0, 0.1, n) * (rng.random(n) < 0.5)
        stations = np.concatenate([[0.0], np.cumsum(rng.uniform(0, 2, max(n - 1, 0)))])[:n]
        if n > 4:
            stations[3] = stations[2]  # a repeated station
        cap: float | FloatArray = float(rng.uniform(0.1, 15)) if rng.random() < 0.5 else rng.uniform(0.5, 15, n)
        got = curve_speed_limits(curvature, stations, 2.0, 2.0, cap)
        assert got.tobytes() == _curve_speed_limits_min(curvature, stations, 2.0, 2.0, cap).tobytes()


@pytest.mark.parametrize("n", [1, 2, 3, 10, 500])
def test_unwrap_rad_equals_np_unwrap(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(50):
        kind = rng.random()
        if kind < 0.4:
            angles = rng.uniform(-math.pi, math.pi, n)
        elif kind < 0.7:  # steps of exactly +-pi and multiples of it: the boundary cases
            angles = np.cumsum(rng.choice([-math.pi, math.pi, 0.0, 2 * math.pi, 0.1], n))
        else:
            angles = np.cumsum(rng.normal(0, 2, n)) * 10.0
        assert unwrap_rad(angles).tobytes() == np.unwrap(angles).tobytes()
