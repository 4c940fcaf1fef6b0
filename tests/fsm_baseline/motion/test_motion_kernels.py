"""The compiled trajectory stage (``fsm_baseline.motion.kernels``) gives the floats of the Python forms.

Every case compares every float bit for bit (``tobytes``) with ``profile_reference``, the code the
kernels replaced, on random plans, limits and paths: lead or none, stop point or none, path end,
curve limits or none (equal, duplicated stations, one station), standing starts, the standing
early exit, the stop clamp, horizons of no step, reverse gear, paths of one and two points.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import Gear, Trajectory
from annieway_gym.world.geometry import FloatArray
from fsm_baseline.motion import kernels
from fsm_baseline.motion.paths import PathGeometry, profile_along, trajectory_along
from fsm_baseline.motion.profile import Profile, ProfileLimits, SpeedPlan, curve_speed_limits, integrate_profile
from tests.fsm_baseline.motion import profile_reference as ref

FIELDS = ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm")


def _same_profile(a: Profile, b: Profile) -> bool:
    return all(getattr(a, f).dtype == getattr(b, f).dtype and getattr(a, f).tobytes() == getattr(b, f).tobytes()
               for f in ("t_s", "s_m", "v_mps", "a_mps2"))


def _same_trajectory(a: Trajectory, b: Trajectory) -> bool:
    return all(getattr(a, f).tobytes() == getattr(b, f).tobytes() for f in FIELDS) \
        and (a.gear, a.turn_signal, a.start_time_s) == (b.gear, b.turn_signal, b.start_time_s)


def _hard_squares(n: int) -> list[float]:
    """Operands in [1, 1.4) where libm's ``pow(x, 2.0)`` (Python's ``x ** 2``) and ``x * x`` round
    differently (about one in a thousand)."""
    xs = np.random.default_rng(1).uniform(1.0, 1.4, 200_000).tolist()
    hard = [x for x in xs if x**2 != x * x]
    assert len(hard) >= n  # else these operands do not tell the two forms apart
    return hard[:n]


def _braked_back_by_products(limits: FloatArray, stations: FloatArray, decel: float) -> FloatArray:
    """The backward pass with ``next * next`` for ``next ** 2``: the form the kernel must not be."""
    vl = limits.tolist()
    for i in range(len(vl) - 2, -1, -1):
        braked = math.sqrt(vl[i + 1] * vl[i + 1] + (2.0 * decel) * (stations[i + 1] - stations[i]))
        vl[i] = braked if braked < vl[i] else vl[i]
    return np.asarray(vl, dtype=np.float64)


def _random_limits(rng: np.random.Generator) -> ProfileLimits:
    if rng.random() < 0.3:
        return ProfileLimits()
    return ProfileLimits(max_accel_mps2=float(rng.uniform(0.5, 3.0)), comfort_decel_mps2=float(rng.uniform(0.5, 4.0)),
                         max_decel_mps2=float(rng.uniform(1.0, 8.0)), standstill_gap_m=float(rng.uniform(0.0, 10.0)),
                         time_gap_s=float(rng.uniform(0.0, 3.0)), curve_lateral_accel_mps2=float(rng.uniform(1, 3)),
                         speed_gain_1ps=float(rng.choice([0.5, 1.2, 3.0, 25.0])),  # 25: gain * step > 1, no cut
                         brake_start_fraction=float(rng.uniform(0.2, 1.0)))


def _random_plan(rng: np.random.Generator) -> SpeedPlan:
    target = float(rng.choice([0.0, rng.uniform(0.0, 20.0), rng.uniform(5.0, 15.0), -1.0]))  # -1: brakes standing
    stop = None if rng.random() < 0.4 else float(rng.choice([rng.uniform(-2.0, 0.03), rng.uniform(0.0, 1.0),
                                                                rng.uniform(0.0, 80.0)]))
    lead = None if rng.random() < 0.4 else float(rng.uniform(-1.0, 80.0))
    end = None if rng.random() < 0.6 else float(rng.uniform(-1.0, 120.0))
    return SpeedPlan(target, stop, lead, float(rng.uniform(0.0, 20.0)) if lead is not None else 0.0, end)


def _random_curve(rng: np.random.Generator, n: int) -> tuple[FloatArray, FloatArray]:
    kind = rng.integers(5)
    stations = np.sort(rng.uniform(-10.0, 150.0, n))
    if kind == 1 and n > 3:  # duplicated stations
        stations[1::3] = stations[0:-1:3][: len(stations[1::3])]
        stations = np.sort(stations)
    if kind == 2:  # one value all along, sometimes at the target
        speeds = np.full(n, float(rng.choice([5.0, 30.0])))
    else:
        speeds = rng.uniform(0.5, 25.0, n)
    if kind == 3:  # an evenly spaced route ahead with its braked-back limits
        stations = np.arange(n, dtype=np.float64) * 1.7 - 3.0
        speeds = curve_speed_limits(rng.normal(0.0, 0.05, n), stations, 2.0, 2.0, 15.0)
    return stations, speeds


def test_warm_up_compiles_every_kernel() -> None:
    kernels.warm_up()
    for kernel in (kernels.speed_profile, kernels.path_samples, kernels.trajectory_samples, kernels.brake_back):
        assert len(kernel.signatures) == 1


def test_read_only_and_writeable_arrays_share_the_one_compiled_kernel() -> None:
    xp, fp = np.linspace(0.0, 50.0, 20), np.full(20, 8.0)
    given = integrate_profile(3.0, SpeedPlan(10.0, 30.0), ProfileLimits(), 6.0, 0.2, xp, fp)
    xp.flags.writeable = fp.flags.writeable = False
    assert _same_profile(given, integrate_profile(3.0, SpeedPlan(10.0, 30.0), ProfileLimits(), 6.0, 0.2, xp, fp))
    assert len(kernels.speed_profile.signatures) == 1  # no compile of its own for read-only arrays
    with pytest.raises(TypeError):  # any other array is refused, not compiled for in a cycle
        kernels.speed_profile(3.0, 10.0, False, 0.0, False, 0.0, 0.0, 1.5, 2.0, 3.5, 7.5, 1.5, 1.2, 0.6, 120, 31,
                              0.2, np.linspace(0.0, 50.0, 40)[::2], fp, kernels.SQUARE)


def test_interp_is_numpys() -> None:
    rng = np.random.default_rng(3)
    for _ in range(400):
        n = int(rng.integers(1, 12))
        xp = np.sort(rng.choice([rng.uniform(-5, 5, n), rng.integers(-3, 3, n).astype(np.float64)]))
        fp = rng.uniform(-10, 10, n)
        if rng.random() < 0.2:
            fp[rng.integers(n)] = rng.choice([np.inf, -np.inf, np.nan])
        xs = np.concatenate([rng.uniform(-7, 7, 10), xp, [np.nan, np.inf, -np.inf, -0.0]])
        expected = np.interp(xs, xp, fp)
        got = np.array([kernels._interp(float(x), xp, fp) for x in xs])
        assert got.tobytes() == expected.tobytes(), (xp, fp)
        j, walked = -2, []
        for x in np.sort(xs[np.isfinite(xs)]).tolist():  # in order, walking on from the last index
            j = kernels._locate(x, xp, j)
            walked.append(kernels._interp_at(x, j, xp, fp))
        assert np.array(walked).tobytes() == np.interp(np.sort(xs[np.isfinite(xs)]), xp, fp).tobytes()


def test_integrate_profile_equals_the_python_form_on_random_plans() -> None:
    rng = np.random.default_rng(11)
    seen = {"lead": 0, "stop": 0, "curve": 0, "standing tail": 0, "held on stop": 0}
    for case in range(1500):
        plan, limits = _random_plan(rng), _random_limits(rng)
        v0 = float(rng.choice([0.0, rng.uniform(0.0, 20.0), -1.0]))
        horizon = float(rng.choice([6.0, 6.0, 3.3, 0.04, 0.0]))
        dt = float(rng.choice([0.2, 0.1, 0.35]))
        curve: tuple[FloatArray | None, FloatArray | None] = (None, None)
        if rng.random() < 0.6:
            curve = _random_curve(rng, int(rng.integers(1, 60)))
        expected = ref.integrate_profile(v0, plan, limits, horizon, dt, *curve)
        got = integrate_profile(v0, plan, limits, horizon, dt, *curve)
        assert _same_profile(got, expected), (case, v0, plan, limits, horizon, dt)
        seen["lead"] += plan.lead_gap_m is not None
        seen["stop"] += plan.stop_at_m is not None
        seen["curve"] += curve[0] is not None
        steps = round(horizon / 0.05)
        tail = ref._step(max(v0, 0.0), plan, limits, plan.stop_at_m, steps, [], [])[1]
        seen["standing tail"] += plan.lead_gap_m is None and len(tail) > 2 and tail[-1] == tail[-2] == 0.0
        seen["held on stop"] += plan.stop_at_m is not None and bool(expected.v_mps[-1] == 0.0) \
            and bool(expected.s_m[-1] == max(plan.stop_at_m, 0.0))
    assert min(seen.values()) >= 30, seen  # every kind of case was drawn often


def test_idm_square_is_libms_pow() -> None:
    """A standing start behind a lead 1 m ahead: the first IDM term is ``a_max (1 - s0 ** 2)``, with
    ``s0`` the standstill gap; on these gaps ``pow`` and ``x * x`` round differently."""
    told_apart = 0
    for s0 in _hard_squares(50):
        limits = ProfileLimits(standstill_gap_m=s0)
        plan = SpeedPlan(10.0, None, 1.0, 5.0)
        got = integrate_profile(0.0, plan, limits, 1.0, 0.2)
        assert _same_profile(got, ref.integrate_profile(0.0, plan, limits, 1.0, 0.2))
        assert got.a_mps2[0] == limits.max_accel_mps2 * (1.0 - 0.0 - s0**2)
        told_apart += bool(got.a_mps2[0] != limits.max_accel_mps2 * (1.0 - 0.0 - s0 * s0))
    assert told_apart >= 40  # with products for the square most of these cases would fail


def test_curve_speed_limits_equal_the_python_form() -> None:
    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(0, 80))
        curvature = rng.normal(0.0, float(rng.choice([0.001, 0.05, 0.3])), n)
        stations = np.cumsum(rng.uniform(0.0, 3.0, n)) if n else np.zeros(0)
        cap: float | FloatArray = float(rng.uniform(1, 20)) if rng.random() < 0.5 else rng.uniform(1, 20, n)
        decel = float(rng.uniform(0.5, 4.0))
        got = curve_speed_limits(curvature, stations, 2.0, decel, cap)
        assert got.tobytes() == ref.curve_speed_limits(curvature, stations, 2.0, decel, cap).tobytes()
    told_apart = 0  # limits read straight from the caps, braked back over random stations
    for _ in range(300):
        n = 60
        stations = np.cumsum(rng.uniform(0.0, 3.0, n))
        cap = rng.uniform(0.5, 20.0, n)
        got = curve_speed_limits(np.full(n, 1e-9), stations, 2.0, 2.0, cap)
        assert got.tobytes() == ref.curve_speed_limits(np.full(n, 1e-9), stations, 2.0, 2.0, cap).tobytes()
        told_apart += got.tobytes() != _braked_back_by_products(np.minimum(1414.0, cap), stations, 2.0).tobytes()
    assert told_apart  # some cases round differently with products: the test tells the forms apart
    with pytest.raises(ValueError, match="math domain error"):  # stations going backwards: as math.sqrt
        curve_speed_limits(np.zeros(3), np.array([0.0, -50.0, -100.0]), 2.0, 2.0, 1.0)
    with pytest.raises(ValueError, match="math domain error"):
        ref.curve_speed_limits(np.zeros(3), np.array([0.0, -50.0, -100.0]), 2.0, 2.0, 1.0)


def _random_path(rng: np.random.Generator) -> np.ndarray:
    kind = rng.integers(6)
    if kind == 0:
        return rng.uniform(-50, 50, (1, 2))
    if kind == 1:
        return rng.uniform(-50, 50, (2, 2))
    if kind == 2:  # axis-aligned steps, headings of exactly 0, +-pi/2 and pi, repeated points
        steps = rng.choice([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [0.0, 0.0]], int(rng.integers(3, 30)))
        return np.cumsum(np.vstack([[0.0, 0.0], steps]), axis=0)
    n = int(rng.integers(3, 150))
    heading = np.cumsum(rng.normal(0.0, float(rng.choice([0.02, 0.3, 2.0])), n))
    step = rng.uniform(0.2, 2.0, (n, 1))
    return np.cumsum(np.hstack([np.cos(heading)[:, None], np.sin(heading)[:, None]]) * step, axis=0) \
        + rng.uniform(-100, 100, 2)


def test_trajectory_along_equals_the_python_form() -> None:
    rng = np.random.default_rng(7)
    for case in range(600):
        points = _random_path(rng)
        profile = ref.integrate_profile(float(rng.uniform(0, 15)), _random_plan(rng), _random_limits(rng), 6.0,
                                        float(rng.choice([0.2, 0.1])))
        start = float(rng.choice([0.0, rng.uniform(-5.0, 40.0), 500.0]))
        gear = Gear.REVERSE if rng.random() < 0.3 else Gear.DRIVE
        geometry = PathGeometry.of(points) if rng.random() < 0.5 else None
        expected = ref.trajectory_along(points, start, profile, 3.5, gear, geometry=geometry)
        assert _same_trajectory(trajectory_along(points, start, profile, 3.5, gear, geometry=geometry), expected), case


def test_profile_along_is_integrate_profile_then_trajectory_along() -> None:
    rng = np.random.default_rng(13)
    for case in range(600):
        points = _random_path(rng)
        g = PathGeometry.of(points)
        curve_v = curve_speed_limits(g.curvature, g.stations, 2.0, 2.0, float(rng.uniform(2, 20)))
        v0, plan, limits = float(rng.choice([0.0, rng.uniform(0, 15)])), _random_plan(rng), _random_limits(rng)
        start = float(rng.choice([0.0, rng.uniform(-5.0, 40.0)]))
        gear = Gear.REVERSE if rng.random() < 0.2 else Gear.DRIVE
        profile = ref.integrate_profile(v0, plan, limits, 6.0, 0.2, g.stations - start, curve_v)
        expected = ref.trajectory_along(points, start, profile, 1.0, gear, geometry=g)
        given = profile_along(points, start, v0, plan, limits, 6.0, 0.2, curve_v, 1.0, gear,
                              geometry=g if rng.random() < 0.5 else None)
        assert _same_trajectory(given, expected), case
    with pytest.raises(ValueError, match="one per vertex"):
        profile_along(points, 0.0, 1.0, SpeedPlan(5.0), ProfileLimits(), 6.0, 0.2, curve_v[:-1], 0.0)


def test_wrapped_yaw_is_numpys_remainder() -> None:
    """Headings at and around the wrap (pi, -pi, 0, multiples of pi/2), forward and reverse."""
    for angle in (math.pi, -math.pi, 0.0, math.pi / 2, -math.pi / 2, math.nextafter(math.pi, 0.0), 3.0):
        points = np.array([[0.0, 0.0], [math.cos(angle), math.sin(angle)], [2 * math.cos(angle), 2 * math.sin(angle)]])
        profile = ref.integrate_profile(1.0, SpeedPlan(3.0), ProfileLimits(), 2.0, 0.2)
        for gear in (Gear.DRIVE, Gear.REVERSE):
            assert _same_trajectory(trajectory_along(points, 0.0, profile, 0.0, gear),
                                    ref.trajectory_along(points, 0.0, profile, 0.0, gear))
