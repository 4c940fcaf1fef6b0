"""Trajectory tracking: turns the planner's ``Trajectory`` into a ``ControlCommand`` every control cycle.

The same controller drives the simulator ego and the vehicle runtime, so it assumes nothing about
either beyond the contracts and a kinematic bicycle (``annieway_gym.vehicle_model``).

Conventions (the contracts leave them open; the controller and the adapters agree on these):

* Poses (ego and trajectory) are of the vehicle's reference point, ``ref_from_rear_axle_m`` ahead
  of the rear axle (highway-env: the centre of the car, 2.5 m ahead of the rear axle of its 5 m
  wheelbase bicycle).
* ``EgoState.speed_mps`` is signed along the vehicle x-axis: negative while rolling backwards.
* A trajectory's ``yaw_rad`` is the direction of the path tangent at the reference point, turned
  by pi in REVERSE: it is where the nose points if slip is ignored. The body heading the bicycle
  needs on the path is ``yaw - beta(curvature)``, beta being the kinematic slip at the reference point.
* ``curvature_1pm`` is signed like the steering: positive when the wheels are turned left, in both
  gears (``d yaw / d s`` with ``s`` along the vehicle x-axis).
* ``ControlCommand.accel_mps2`` is along the direction of travel that the command's gear selects:
  positive speeds the car up forwards in DRIVE and backwards in REVERSE; the acceleration along the
  vehicle x-axis is ``accel`` in DRIVE and ``-accel`` in REVERSE. So the same limits hold in both
  gears (-3.5 .. +2.0 m/s², as the VW PQ panda safety allows), and the CAN adapter sends it as is.
  In PARK and NEUTRAL it is only ever <= 0 (brake).
* ``ControlCommand.curvature_1pm`` is ``tan(steering) / wheelbase``: the curvature of the rear
  axle's path, which the steering alone sets.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from annieway_gym.types import ControlCommand, EgoState, FloatArray, Gear, Trajectory, TurnSignal
from annieway_gym.vehicle_model import HIGHWAY_ENV_LENGTH_M, gear_direction

_STOP_SPEED_EPS_MPS = 1e-3  # a trajectory sample at or below this speed is a stop
_MAX_SLIP_SIN = 0.95  # |curvature * lr| is clipped here: tighter curves are beyond any steering
_GEARS = tuple(Gear)
_NUMBER = (int, float)
_TRAJECTORY_FIELDS = ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm")


@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Geometry, actuator limits and gains of the tracking controller (SI units in the names).

    The defaults fit highway-env's ego (a 5 m bicycle whose pose is its centre) and the actuator
    limits the vehicle's safety gate enforces. ``max_accel_mps2`` / ``max_decel_mps2`` are the
    panda limits for the VW PQ platform (+2.0 / -3.5 m/s²): a command beyond them would be dropped
    by the gate instead of executed. ``emergency_decel_mps2`` (the controlled stop on bad input)
    stays inside them so that the stop itself is never refused.
    """

    wheelbase_m: float = HIGHWAY_ENV_LENGTH_M
    ref_from_rear_axle_m: float = HIGHWAY_ENV_LENGTH_M / 2.0
    max_steering_rad: float = 0.6
    max_steering_rate_rps: float = 1.0
    max_accel_mps2: float = 2.0
    max_decel_mps2: float = 3.5
    emergency_decel_mps2: float = 3.0
    gear_change_decel_mps2: float = 2.0
    # Lateral, DRIVE: Stanley at the front axle, correction atan(gain * e / (soft_speed + |v|)).
    stanley_gain_1ps: float = 2.0
    stanley_soft_speed_mps: float = 1.0
    # Lateral, REVERSE: pure pursuit at the rear axle with lookahead min + time * |v|.
    lookahead_min_m: float = 2.0
    lookahead_time_s: float = 0.6
    # Longitudinal.
    speed_gain_1ps: float = 1.5
    speed_integral_gain_1ps2: float = 0.3
    speed_integral_limit_mps2: float = 0.5
    position_gain_1ps: float = 0.5
    position_error_limit_m: float = 2.0
    stop_decel_mps2: float = 2.5
    stop_tolerance_m: float = 0.3
    standstill_speed_mps: float = 0.05
    standstill_hold_accel_mps2: float = 0.0
    # Timing and plausibility.
    control_period_s: float = 0.1
    max_control_period_s: float = 0.5
    max_trajectory_age_s: float = 1.0
    max_abs_coordinate_m: float = 1e7
    max_abs_speed_mps: float = 100.0
    max_abs_accel_mps2: float = 50.0

    def __post_init__(self) -> None:
        for f in fields(self):
            name, value = f.name, getattr(self, f.name)
            if not (isinstance(value, int | float) and (math.isfinite(value) or (math.isinf(value) and value > 0))):
                raise ValueError(f"ControllerParams.{name} must be a number, got {value!r}")
        positive = ("wheelbase_m", "max_steering_rad", "max_steering_rate_rps", "max_accel_mps2", "max_decel_mps2",
                    "emergency_decel_mps2", "gear_change_decel_mps2", "stanley_soft_speed_mps", "lookahead_min_m",
                    "stop_decel_mps2", "standstill_speed_mps", "control_period_s", "max_control_period_s",
                    "max_trajectory_age_s")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"ControllerParams.{name} must be > 0")
        if not 0.0 <= self.ref_from_rear_axle_m <= self.wheelbase_m:
            raise ValueError("ref_from_rear_axle_m must lie between the axles")
        if self.max_steering_rad >= math.pi / 2:
            raise ValueError("max_steering_rad must be below pi/2")
        if max(self.emergency_decel_mps2, self.gear_change_decel_mps2, self.stop_decel_mps2) > self.max_decel_mps2:
            raise ValueError("emergency, gear-change and stop decelerations must be within max_decel_mps2")
        if self.standstill_hold_accel_mps2 > 0.0 or -self.standstill_hold_accel_mps2 > self.max_decel_mps2:
            raise ValueError("standstill_hold_accel_mps2 must be a braking value within max_decel_mps2")

    def lookahead_m(self, speed_mps: float) -> float:
        """Pure-pursuit lookahead: grows with speed so the correction takes about the same time at any speed."""
        return self.lookahead_min_m + self.lookahead_time_s * abs(speed_mps)

    def rear_curvature_1pm(self, ref_curvature_1pm: FloatArray) -> FloatArray:
        """Steering (rear-axle) curvature that makes the reference point follow ``ref_curvature_1pm``.

        Steady state of the bicycle: kappa_ref = u * cos(beta), tan(beta) = lr * u.
        """
        lr = self.ref_from_rear_axle_m
        limit = _MAX_SLIP_SIN / max(lr, 1e-9)
        kappa = np.minimum(np.maximum(ref_curvature_1pm, -limit), limit)  # np.clip, at a third of its cost
        lr_kappa = lr * kappa
        return np.asarray(kappa / np.sqrt(1.0 - lr_kappa * lr_kappa), dtype=np.float64)


class _Polyline:
    """One of a path's vertex-aligned polylines (centre, front or rear axle), prepared for projection.

    Built once per trajectory, so that a projection costs a bisection and one pass over the
    segments near the previous one instead of re-deriving the whole path every cycle. Only the
    segments of non-zero length take part (a wait in a trajectory repeats a point); they are stored
    compressed, so the segments that overlap an arc-length window are one contiguous slice.
    """

    __slots__ = ("_columns", "_rows", "ax", "ay", "count", "dx", "dy", "index", "length_sq", "s_hi", "s_lo", "t_hi",
                 "t_lo", "x", "y")

    def __init__(self, x: FloatArray, y: FloatArray, s_m: FloatArray,
                 delta: tuple[FloatArray, FloatArray] | None = None) -> None:
        self.x, self.y = x, y
        dx, dy = delta if delta is not None else (x[1:] - x[:-1], y[1:] - y[:-1])
        length_sq = dx * dx + dy * dy
        valid = length_sq > 1e-12
        self.count = int(np.count_nonzero(valid))
        if self.count == dx.size:  # the usual case: no waits, so views instead of copies
            index = np.arange(self.count)
            self.ax, self.ay, self.dx, self.dy, self.length_sq = x[:-1], y[:-1], dx, dy, length_sq
            self.s_lo: list[float] = s_m[:-1].tolist()
            self.s_hi: list[float] = s_m[1:].tolist()
        else:
            index = np.flatnonzero(valid)
            self.ax, self.ay, self.dx, self.dy = x[index], y[index], dx[index], dy[index]
            self.length_sq = length_sq[index]
            self.s_lo, self.s_hi = s_m[index].tolist(), s_m[index + 1].tolist()
        self.index: list[int] = index.tolist()
        # the first and last segments extend to lines: their foot parameter is unbounded outwards
        self.t_lo, self.t_hi = np.zeros(self.count), np.ones(self.count)
        if self.count:
            self.t_lo[0], self.t_hi[-1] = -math.inf, math.inf
        self._columns: tuple[list[float], ...] | None = None
        self._rows: list[tuple[float, float, float, float, float, float, float]] | None = None

    def columns(self) -> tuple[list[float], ...]:
        """(ax, ay, dx, dy, length_sq, t_lo, t_hi) as Python lists, built on the first projection."""
        if self._columns is None:
            self._columns = (self.ax.tolist(), self.ay.tolist(), self.dx.tolist(), self.dy.tolist(),
                             self.length_sq.tolist(), self.t_lo.tolist(), self.t_hi.tolist())
        return self._columns

    def rows(self) -> list[tuple[float, float, float, float, float, float, float]]:
        """:meth:`columns` per segment: (ax, ay, dx, dy, length_sq, t_lo, t_hi), built on the first projection."""
        if self._rows is None:
            self._rows = list(zip(*self.columns(), strict=True))
        return self._rows


class _Path:
    """A trajectory prepared for tracking: body headings, feed-forward, axle paths, arc length.

    Built once per trajectory (trajectories are immutable) and kept while the same object comes
    back. The arrays the scalar control law reads sample by sample are held as Python lists:
    indexing a list and doing float arithmetic on its items is several times cheaper than numpy
    scalar access, with the same IEEE results.
    """

    def __init__(self, trajectory: Trajectory, params: ControllerParams) -> None:
        self.trajectory = trajectory
        lr = params.ref_from_rear_axle_m
        self._lf, self._lr = params.wheelbase_m - lr, lr
        x, y = trajectory.x_m, trajectory.y_m
        u_1pm = params.rear_curvature_1pm(trajectory.curvature_1pm)
        heading_rad = trajectory.yaw_rad - np.arctan(lr * u_1pm)
        self._x, self._y, self._heading = x, y, heading_rad
        self._cos_h: FloatArray | None = None
        self._sin_h: FloatArray | None = None
        self.u_1pm: list[float] = u_1pm.tolist()
        self.heading_rad: list[float] = heading_rad.tolist()
        self.steer_ff_rad: list[float] = np.arctan(params.wheelbase_m * u_1pm).tolist()
        dx, dy = x[1:] - x[:-1], y[1:] - y[:-1]  # what np.diff computes, without its Python-level overhead
        s_m = np.zeros(len(x))
        np.cumsum(np.hypot(dx, dy), out=s_m[1:])
        self.s_m: list[float] = s_m.tolist()
        self.t_s: list[float] = trajectory.t_s.tolist()
        self.v_mps: list[float] = trajectory.v_mps.tolist()
        self.a_mps2: list[float] = trajectory.a_mps2.tolist()
        self.stops: list[int] = np.flatnonzero(trajectory.v_mps <= _STOP_SPEED_EPS_MPS).tolist()
        self._s_array = s_m
        self.centre = _Polyline(x, y, s_m, (dx, dy))
        self._front: _Polyline | None = None
        self._rear: _Polyline | None = None

    def _axes(self) -> tuple[FloatArray, FloatArray]:
        if self._cos_h is None or self._sin_h is None:
            self._cos_h, self._sin_h = np.cos(self._heading), np.sin(self._heading)
        return self._cos_h, self._sin_h

    @property
    def front(self) -> _Polyline:
        """The front axle's path (DRIVE only, so built on first use)."""
        if self._front is None:
            cos_h, sin_h = self._axes()
            self._front = _Polyline(self._x + self._lf * cos_h, self._y + self._lf * sin_h, self._s_array)
        return self._front

    @property
    def rear(self) -> _Polyline:
        """The rear axle's path (REVERSE only, so built on first use)."""
        if self._rear is None:
            cos_h, sin_h = self._axes()
            self._rear = _Polyline(self._x - self._lr * cos_h, self._y - self._lr * sin_h, self._s_array)
        return self._rear


class _Projection(NamedTuple):
    """Where a point lies relative to a path: segment, interpolation fraction, arc length, lateral offset."""

    segment: int
    fraction: float
    s_m: float
    lateral_m: float


def _nearest(rows: list[tuple[float, float, float, float, float, float, float]], lo: int, hi: int, qx: float,
             qy: float) -> tuple[int, float, float, float]:
    """(segment, foot parameter, offset x, offset y) of the first nearest of segments ``lo:hi``: one pass
    on Python floats, the element-wise operations of the array form in the same order (the same IEEE
    results), the first nearest segment as ``argmin`` picks it."""
    best = math.inf
    k = lo
    tk = ex = ey = 0.0
    j = lo
    for axj, ayj, dxj, dyj, l2, t_lo, t_hi in rows[lo:hi]:
        t = ((qx - axj) * dxj + (qy - ayj) * dyj) / l2
        t = t if t >= t_lo else t_lo  # np.maximum
        t = t if t <= t_hi else t_hi  # np.minimum
        ox_j = qx - (axj + dxj * t)
        oy_j = qy - (ayj + dyj * t)
        d2 = ox_j * ox_j + oy_j * oy_j
        if d2 < best:
            best, k, tk, ex, ey = d2, j, t, ox_j, oy_j
        j += 1
    return k, tk, ex, ey


def _project(line: _Polyline, heading_rad: list[float], s_m: list[float], qx: float, qy: float,
             window: tuple[float, float], direction: int) -> _Projection:
    """Project (qx, qy) on a polyline whose first and last segments extend to lines.

    ``s_m`` is the path's arc length per vertex (shared by the centre and axle paths, which are
    vertex-aligned); only segments overlapping ``window`` (in ``s_m``) are searched, all of them if
    none does. The lateral offset is positive to the left of the body heading. A path without a
    segment of non-zero length (one sample, or standing still) is the line through its nearest
    point along its heading, with arc length growing in the travel ``direction`` (+1 or -1).
    """
    if line.count:
        # arc length never decreases, so the segments that end at or after the window's start and
        # begin at or before its end are one slice of the compressed segments
        lo, hi = bisect_left(line.s_hi, window[0]), bisect_right(line.s_lo, window[1])
        if lo >= hi:
            lo, hi = 0, line.count
        # one pass over the window's segments on Python floats: the element-wise operations of the
        # array form in the same order (the same IEEE results), the first nearest segment as argmin's
        _, _, dx, dy, length_sq, _, _ = line.columns()
        k, tk, ex, ey = _nearest(line.rows(), lo, hi, qx, qy)
        dx_k, dy_k = dx[k], dy[k]
        i = line.index[k]
        seg_len = math.sqrt(length_sq[k])
        ux, uy = dx_k / seg_len, dy_k / seg_len
        h = heading_rad[i]
        if ux * math.cos(h) + uy * math.sin(h) < 0.0:  # reverse: the path runs against the body heading
            ux, uy = -ux, -uy
        s_along = s_m[i] + tk * (s_m[i + 1] - s_m[i])
        return _Projection(i, min(max(tk, 0.0), 1.0), s_along, ux * ey - uy * ex)
    if len(heading_rad) == 1:
        i = 0
    else:
        off_x, off_y = line.x - qx, line.y - qy
        i = int((off_x * off_x + off_y * off_y).argmin())
    h = heading_rad[i]
    ex, ey = qx - float(line.x[i]), qy - float(line.y[i])
    along_m = direction * (ex * math.cos(h) + ey * math.sin(h))
    return _Projection(i, 0.0, s_m[i] + along_m, math.cos(h) * ey - math.sin(h) * ex)


def _lerp(values: list[float], p: _Projection) -> float:
    i = p.segment
    j = min(i + 1, len(values) - 1)
    return values[i] + p.fraction * (values[j] - values[i])


def _lerp_angle(values: list[float], p: _Projection) -> float:
    i = p.segment
    j = min(i + 1, len(values) - 1)
    a = values[i]
    return a + p.fraction * _wrap(values[j] - a)


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _clip(value: float, low: float, high: float) -> float:
    """``np.clip`` for one Python float (NaN passes through, as there), without numpy's per-call cost."""
    return min(max(value, low), high)


def _interp(x: float, xp: list[float], fp: list[float]) -> float:
    """``np.interp(x, xp, fp)`` for one x on Python lists (the same formula, so the same result)."""
    j = bisect_right(xp, x) - 1
    if j < 0:
        return fp[0]
    if j >= len(xp) - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


class TrajectoryController:
    """Tracks the latest trajectory: Stanley forward, pure pursuit backward, speed/position PI along the path.

    Reference. Lateral control uses the nearest point of the path (a spatial projection): steering
    must correct where the car is, not where the schedule says it should be, or a car that lags
    would cut corners. Longitudinal control uses the sample at ``time_s - start_time_s`` (the
    schedule): speed, acceleration feed-forward and the arc length the car should have reached, so
    that a trajectory received at time t is followed on time until the next one replaces it, and a
    car that lags is caught up by the small position term. The first search on a new trajectory is
    global (one planner cycle's trajectory does not cross itself; cusps come as separate
    trajectories), later ones stay in a window around the previous projection.

    Stops. A sample with zero speed, at or after the scheduled time, is a stop point; so is the end
    of a trajectory once its time has run out (then the car holds at its last point). Approaching a
    stop, the target speed is capped by sqrt(2 * stop_decel * distance), the commanded deceleration
    never takes the speed through zero within one period (no rolling back), and once stopped within
    ``stop_tolerance_m`` the car holds without the position term (no creeping).

    Gears. The commanded gear changes only at standstill: on a trajectory in the other gear the
    car is braked to zero first, then the gear is commanded, and motion resumes once the ego
    reports the new gear.

    Faults. ``command`` never raises and never returns NaN: on a non-finite or implausible ego
    state or time, a missing, malformed or stale trajectory, or any internal error, it returns a
    controlled stop (deceleration ``emergency_decel_mps2``, steering held, hazard lamps) and sets
    ``last_fault`` to the reason (``None`` after a nominal command). Every command is clamped to
    the steering angle, steering rate (over the ``time_s`` difference to the previous call) and
    acceleration limits.
    """

    def __init__(self, params: ControllerParams | None = None) -> None:
        self.params = params if params is not None else ControllerParams()
        self.last_fault: str | None = None
        self.reset()

    def reset(self, steering_rad: float = 0.0) -> None:
        """Forget the previous trajectory, time, gear and integrator (a new episode or a re-engagement)."""
        limit = self.params.max_steering_rad
        self._steering_rad = float(_clip(steering_rad, -limit, limit)) if math.isfinite(steering_rad) else 0.0
        self._last_time_s: float | None = None
        self._gear: Gear | None = None
        self._path: _Path | None = None
        self._s_prev_m = 0.0
        self._integral_mps2 = 0.0
        self._last_speed_mps = 0.0
        self.last_dt_s = self.params.control_period_s
        self.last_fault = None

    @property
    def gear(self) -> Gear | None:
        """The gear last commanded (``None`` before the first command)."""
        return self._gear

    # ------------------------------------------------------------------ public entry point
    def command(self, ego: EgoState, trajectory: Trajectory | None, time_s: float) -> ControlCommand:
        """The command for this cycle; see the class docstring for the reference and the faults."""
        try:
            dt_s = self._advance_time(time_s)
            fault = self._check_ego(ego) or self._check_trajectory(trajectory, time_s)
            if fault is not None:
                return self._controlled_stop(fault, ego, dt_s)
            assert trajectory is not None
            self._last_speed_mps = float(ego.speed_mps)
            if self._gear is None:
                self._gear = Gear(ego.gear)
            steering_rad, accel_mps2, signal = self._nominal(ego, trajectory, float(time_s), dt_s)
            command = self._finish(steering_rad, accel_mps2, signal, dt_s)
            self.last_fault = None
            return command
        except Exception as exc:  # never raise into the vehicle loop: stop instead
            return self._controlled_stop(f"internal error: {type(exc).__name__}: {exc}", ego, self.last_dt_s)

    # ------------------------------------------------------------------ validation
    def _advance_time(self, time_s: float) -> float:
        p = self.params
        if not isinstance(time_s, int | float) or not math.isfinite(time_s):
            self.last_dt_s = p.control_period_s
            return 0.0  # steering may not move on an unknown clock
        if self._last_time_s is None:
            dt_s = p.control_period_s
        else:
            dt_s = min(max(float(time_s) - self._last_time_s, 0.0), p.max_control_period_s)
        self._last_time_s = float(time_s)
        self.last_dt_s = dt_s
        return dt_s

    def _check_ego(self, ego: EgoState) -> str | None:
        p = self.params
        if not isinstance(ego, EgoState):
            return "ego state missing"
        pose = ego.pose
        x, y, yaw, v = pose.x_m, pose.y_m, pose.yaw_rad, ego.speed_mps
        if not (isinstance(x, _NUMBER) and isinstance(y, _NUMBER) and isinstance(yaw, _NUMBER)
                and isinstance(v, _NUMBER) and math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)
                and math.isfinite(v)):
            return "ego state not finite"
        if max(abs(x), abs(y)) > p.max_abs_coordinate_m or abs(v) > p.max_abs_speed_mps or abs(yaw) > 1e6:
            return "ego state implausible"
        if ego.gear not in _GEARS:
            return f"ego gear invalid: {ego.gear!r}"
        return None

    def _check_trajectory(self, trajectory: Trajectory | None, time_s: float) -> str | None:
        p = self.params
        if trajectory is None:
            return "no trajectory"
        if not isinstance(trajectory, Trajectory):
            return f"not a trajectory: {type(trajectory).__name__}"
        if not isinstance(time_s, int | float) or not math.isfinite(time_s):
            return "time not finite"
        if trajectory is not (self._path.trajectory if self._path is not None else None):
            fault = self._validate_arrays(trajectory)
            if fault is not None:
                return fault
        age_s = float(time_s) - trajectory.start_time_s
        if age_s > p.max_trajectory_age_s:
            return f"stale trajectory: {age_s:.3f} s old"
        if age_s < -p.max_trajectory_age_s:
            return f"trajectory from the future: starts in {-age_s:.3f} s"
        return None

    def _validate_arrays(self, trajectory: Trajectory) -> str | None:
        """Re-check a new trajectory (it may have been built around the constructor or altered since).

        Once per trajectory, on the seven arrays laid end to end: one pass each for finiteness and
        for the per-field magnitudes instead of a few numpy calls per field.
        """
        p = self.params
        try:
            arrays = [np.asarray(getattr(trajectory, n), dtype=np.float64) for n in _TRAJECTORY_FIELDS]
        except (AttributeError, TypeError, ValueError):
            return "trajectory malformed"
        n = arrays[0].shape
        if any(a.ndim != 1 or a.shape != n for a in arrays) or arrays[0].size == 0:
            return "trajectory empty or ragged"
        flat = np.concatenate(arrays)
        if not np.isfinite(flat).all() or not math.isfinite(trajectory.start_time_s):
            return "trajectory not finite"
        t, v = arrays[0], arrays[4]
        if t.size > 1 and not (t[1:] > t[:-1]).all():  # for finite values the same as diff > 0
            return "trajectory time not increasing"
        t_max, x_max, y_max, yaw_max, v_max, a_max, k_max = np.abs(flat.reshape(7, -1)).max(axis=1).tolist()
        if (max(x_max, y_max) > p.max_abs_coordinate_m or t_max > 1e7 or yaw_max > 1e6 or float(v.min()) < 0.0
                or v_max > p.max_abs_speed_mps or a_max > p.max_abs_accel_mps2 or k_max > 1e3):
            return "trajectory implausible"
        if trajectory.gear not in _GEARS:
            return f"trajectory gear invalid: {trajectory.gear!r}"
        return None

    # ------------------------------------------------------------------ nominal control
    def _nominal(self, ego: EgoState, trajectory: Trajectory, time_s: float, dt_s: float
                 ) -> tuple[float, float, TurnSignal]:
        p = self.params
        assert self._gear is not None
        v = float(ego.speed_mps)
        standstill = abs(v) < p.standstill_speed_mps
        signal = trajectory.turn_signal
        if trajectory.gear != self._gear:
            if not standstill:  # brake to zero in the current gear, then shift
                return self._steering_rad, self._brake_accel(v, p.gear_change_decel_mps2, dt_s), signal
            self._gear = trajectory.gear
            self._integral_mps2 = 0.0
        direction = gear_direction(self._gear)
        if direction == 0 or ego.gear != self._gear:  # parked, neutral, or the shift is not engaged yet
            self._integral_mps2 = 0.0
            return self._steering_rad, self._hold_accel(v, dt_s) if standstill else \
                self._brake_accel(v, p.gear_change_decel_mps2, dt_s), signal

        path = self._prepare(trajectory)
        centre = _project(path.centre, path.heading_rad, path.s_m, float(ego.pose.x_m), float(ego.pose.y_m),
                          self._window(v), direction)
        self._s_prev_m = centre.s_m
        steering_rad = self._lateral(ego, path, centre, direction)
        accel_mps2 = self._longitudinal(path, centre.s_m, direction * v, time_s - trajectory.start_time_s, dt_s)
        return steering_rad, accel_mps2, signal

    def _prepare(self, trajectory: Trajectory) -> _Path:
        if self._path is None or self._path.trajectory is not trajectory:
            self._path = _Path(trajectory, self.params)
            self._s_prev_m = math.nan  # global search on a new trajectory
        return self._path

    def _window(self, speed_mps: float) -> tuple[float, float]:
        if not math.isfinite(self._s_prev_m):
            return (-math.inf, math.inf)
        reach_m = 2.0 * self.params.wheelbase_m + 5.0 + 2.0 * abs(speed_mps) * self.params.max_control_period_s
        return (self._s_prev_m - reach_m, self._s_prev_m + reach_m)

    def _lateral(self, ego: EgoState, path: _Path, centre: _Projection, direction: int) -> float:
        """Steering angle: Stanley at the front axle (DRIVE) or pure pursuit at the rear axle (REVERSE).

        DRIVE: the front axle moves in the direction of the front wheels, so the steering sets its
        course directly: delta = delta_ff(kappa) + (heading_ref - heading) - atan(k e / (v0 + |v|)),
        where delta_ff is the steady-state steering of the path's curvature and e the front axle's
        offset from the path the front axle must follow. Error decays as exp(-k t) for |v| >> v0.

        REVERSE: the rear axle leads and always moves along the body, so its course can only be
        turned through the yaw rate; pure pursuit (the arc to a point a lookahead back along the
        path, in path coordinates) plus the curvature feed-forward: u = u_ff + (2/Ld) (psi_d - psi)
        with psi_d = atan(e / Ld) mirrored for backward travel (damping 1/sqrt 2 at any speed).
        """
        p = self.params
        lr = p.ref_from_rear_axle_m
        x, y, yaw = float(ego.pose.x_m), float(ego.pose.y_m), float(ego.pose.yaw_rad)
        cos_y, sin_y = math.cos(yaw), math.sin(yaw)
        window = (centre.s_m - 2.0 * p.wheelbase_m - 2.0, centre.s_m + 2.0 * p.wheelbase_m + 2.0)
        v = abs(float(ego.speed_mps))
        if direction > 0:
            fx, fy = x + (p.wheelbase_m - lr) * cos_y, y + (p.wheelbase_m - lr) * sin_y
            front = _project(path.front, path.heading_rad, path.s_m, fx, fy, window, direction)
            psi = _wrap(_lerp_angle(path.heading_rad, front) - yaw)
            correction = math.atan(p.stanley_gain_1ps * front.lateral_m / (p.stanley_soft_speed_mps + v))
            return _lerp(path.steer_ff_rad, front) + psi - correction
        rx, ry = x - lr * cos_y, y - lr * sin_y
        rear = _project(path.rear, path.heading_rad, path.s_m, rx, ry, window, direction)
        psi = _wrap(yaw - _lerp_angle(path.heading_rad, rear))
        lookahead_m = p.lookahead_m(v)
        psi_target = math.atan(rear.lateral_m / lookahead_m)
        u_1pm = _lerp(path.u_1pm, rear) + (2.0 / lookahead_m) * (psi - psi_target)
        return math.atan(p.wheelbase_m * u_1pm)

    def _longitudinal(self, path: _Path, s_ego_m: float, v_travel_mps: float, age_s: float, dt_s: float) -> float:
        """Acceleration along the travel direction: feed-forward + PI on speed + P on the scheduled position."""
        p = self.params
        t = path.t_s
        if age_s > t[-1]:  # exhausted: hold at the last point
            v_ref, a_ref, s_ref, stop_index = 0.0, 0.0, path.s_m[-1], len(t) - 1
        else:
            tau = max(age_s, t[0])
            v_ref = _interp(tau, t, path.v_mps)
            a_ref = _interp(tau, t, path.a_mps2)
            s_ref = _interp(tau, t, path.s_m)
            k = bisect_left(path.stops, bisect_left(t, tau))  # the first stop at or after the scheduled sample
            stop_index = path.stops[k] if k < len(path.stops) else -1
        d_stop_m = path.s_m[stop_index] - s_ego_m if stop_index >= 0 else math.inf
        standstill = abs(v_travel_mps) < p.standstill_speed_mps
        at_stop = d_stop_m < p.stop_tolerance_m and v_ref <= _STOP_SPEED_EPS_MPS and a_ref <= 0.0
        if standstill and at_stop:
            self._integral_mps2 = 0.0
            return self._hold_accel(v_travel_mps, dt_s)

        position_error_m = _clip(s_ref - s_ego_m, -p.position_error_limit_m, p.position_error_limit_m)
        v_target = max(v_ref + p.position_gain_1ps * position_error_m, 0.0)
        a_ff = a_ref
        v_cap = math.sqrt(2.0 * p.stop_decel_mps2 * max(d_stop_m, 0.0))
        if v_target > v_cap:
            v_target, a_ff = v_cap, min(a_ref, -p.stop_decel_mps2 if v_cap > 0.0 else 0.0)
        if standstill and v_target < p.standstill_speed_mps and a_ff <= 0.0:
            self._integral_mps2 = 0.0
            return self._hold_accel(v_travel_mps, dt_s)
        error = v_target - v_travel_mps
        self._integral_mps2 = _clip(self._integral_mps2 + p.speed_integral_gain_1ps2 * error * dt_s,
                                    -p.speed_integral_limit_mps2, p.speed_integral_limit_mps2)
        accel = a_ff + p.speed_gain_1ps * error + self._integral_mps2
        accel = _clip(accel, -p.max_decel_mps2, p.max_accel_mps2)
        if v_travel_mps >= 0.0 and dt_s > 0.0:
            accel = max(accel, -v_travel_mps / dt_s)  # brake to zero, never through it
        return accel

    # ------------------------------------------------------------------ stopping and output
    def _brake_accel(self, speed_mps: float, decel_mps2: float, dt_s: float) -> float:
        """Command (in the current gear's convention) that brakes ``speed_mps`` towards zero, not through it."""
        period_s = dt_s if dt_s > 0.0 else self.params.control_period_s
        magnitude = min(decel_mps2, abs(speed_mps) / period_s)
        direction = gear_direction(self._gear) if self._gear is not None else 0
        if direction == 0:
            return -magnitude
        travel = direction * speed_mps
        return -magnitude if travel >= 0.0 else magnitude

    def _hold_accel(self, speed_travel_mps: float, dt_s: float) -> float:
        """At standstill: cancel the residual speed exactly and add the configured brake hold."""
        period_s = dt_s if dt_s > 0.0 else self.params.control_period_s
        return -speed_travel_mps / period_s + self.params.standstill_hold_accel_mps2

    def _finish(self, steering_rad: float, accel_mps2: float, signal: TurnSignal, dt_s: float) -> ControlCommand:
        p = self.params
        if not (math.isfinite(steering_rad) and math.isfinite(accel_mps2)):
            raise FloatingPointError("non-finite command")
        step_rad = p.max_steering_rate_rps * dt_s
        steering_rad = float(_clip(steering_rad, self._steering_rad - step_rad, self._steering_rad + step_rad))
        steering_rad = _clip(steering_rad, -p.max_steering_rad, p.max_steering_rad)
        accel_mps2 = float(_clip(accel_mps2, -p.max_decel_mps2, p.max_accel_mps2))
        gear = self._gear if self._gear is not None else Gear.DRIVE
        if gear_direction(gear) == 0:
            accel_mps2 = min(accel_mps2, 0.0)
        self._steering_rad = steering_rad
        return ControlCommand(steering_rad, math.tan(steering_rad) / p.wheelbase_m, accel_mps2, gear=gear,
                              turn_signal=signal)

    def _controlled_stop(self, reason: str, ego: object, dt_s: float) -> ControlCommand:
        """Brake at ``emergency_decel_mps2`` (towards zero, not through it), steering held, hazard lamps."""
        p = self.params
        self.last_fault = reason
        self._integral_mps2 = 0.0
        speed = getattr(ego, "speed_mps", math.nan)
        if isinstance(speed, int | float) and math.isfinite(speed) and abs(speed) <= p.max_abs_speed_mps:
            self._last_speed_mps = float(speed)
        if self._gear is None:
            gear = getattr(ego, "gear", Gear.DRIVE)
            self._gear = gear if gear in _GEARS else Gear.DRIVE
        try:
            accel = self._brake_accel(self._last_speed_mps, p.emergency_decel_mps2, dt_s)
            accel = float(_clip(accel, -p.max_decel_mps2, p.max_accel_mps2))
            if gear_direction(self._gear) == 0:
                accel = min(accel, 0.0)
            return ControlCommand(self._steering_rad, math.tan(self._steering_rad) / p.wheelbase_m, accel,
                                  gear=self._gear, turn_signal=TurnSignal.HAZARD)
        except Exception:  # pragma: no cover - last resort, the values above are finite by construction
            return ControlCommand(0.0, 0.0, -p.emergency_decel_mps2, gear=Gear.DRIVE, turn_signal=TurnSignal.HAZARD)
