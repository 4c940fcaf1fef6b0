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
from dataclasses import dataclass, fields

import numpy as np

from annieway_gym.types import ControlCommand, EgoState, FloatArray, Gear, Trajectory, TurnSignal
from annieway_gym.vehicle_model import HIGHWAY_ENV_LENGTH_M, gear_direction

_STOP_SPEED_EPS_MPS = 1e-3  # a trajectory sample at or below this speed is a stop
_MAX_SLIP_SIN = 0.95  # |curvature * lr| is clipped here: tighter curves are beyond any steering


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
        kappa = np.clip(ref_curvature_1pm, -_MAX_SLIP_SIN / max(lr, 1e-9), _MAX_SLIP_SIN / max(lr, 1e-9))
        return np.asarray(kappa / np.sqrt(1.0 - (lr * kappa) ** 2), dtype=np.float64)


class _Path:
    """A trajectory prepared for tracking: body headings, feed-forward, axle paths, arc length."""

    def __init__(self, trajectory: Trajectory, params: ControllerParams) -> None:
        self.trajectory = trajectory
        lr = params.ref_from_rear_axle_m
        lf = params.wheelbase_m - lr
        x, y = trajectory.x_m, trajectory.y_m
        self.u_1pm = params.rear_curvature_1pm(trajectory.curvature_1pm)
        self.heading_rad = trajectory.yaw_rad - np.arctan(lr * self.u_1pm)
        self.steer_ff_rad = np.arctan(params.wheelbase_m * self.u_1pm)
        cos_h, sin_h = np.cos(self.heading_rad), np.sin(self.heading_rad)
        self.centre = np.column_stack([x, y])
        self.front = np.column_stack([x + lf * cos_h, y + lf * sin_h])
        self.rear = np.column_stack([x - lr * cos_h, y - lr * sin_h])
        seg = np.hypot(np.diff(x), np.diff(y))
        self.s_m = np.concatenate([[0.0], np.cumsum(seg)])
        self.t_s = trajectory.t_s
        self.stop = trajectory.v_mps <= _STOP_SPEED_EPS_MPS


@dataclass(frozen=True, slots=True)
class _Projection:
    """Where a point lies relative to a path: segment, interpolation fraction, arc length, lateral offset."""

    index: int
    fraction: float
    s_m: float
    lateral_m: float


def _project(points: FloatArray, heading_rad: FloatArray, s_m: FloatArray, qx: float, qy: float,
             window: tuple[float, float], direction: int) -> _Projection:
    """Project (qx, qy) on a polyline whose first and last segments extend to lines.

    ``s_m`` is the path's arc length per vertex (shared by the centre and axle paths, which are
    vertex-aligned); only segments overlapping ``window`` (in ``s_m``) are searched. The lateral
    offset is positive to the left of the body heading. Zero-length segments (a wait in the
    trajectory) are skipped; a path without any (one sample, or standing still) is the line through
    its point along its heading, with arc length growing in the travel ``direction`` (+1 or -1).
    """
    n = len(points)
    if n >= 2:
        d = np.diff(points, axis=0)
        length_sq = np.einsum("ij,ij->i", d, d)
        valid = length_sq > 1e-12
    else:
        valid = np.zeros(0, dtype=bool)
    if np.any(valid):
        first, last = int(np.argmax(valid)), int(len(valid) - 1 - np.argmax(valid[::-1]))
        in_window = valid & (s_m[1:] >= window[0]) & (s_m[:-1] <= window[1])
        if not np.any(in_window):
            in_window = valid
        idx = np.flatnonzero(in_window)
        a = points[idx]
        dd = d[idx]
        rel = np.array([qx, qy]) - a
        t_raw = np.einsum("ij,ij->i", rel, dd) / length_sq[idx]
        lo = np.where(idx == first, -np.inf, 0.0)
        hi = np.where(idx == last, np.inf, 1.0)
        t = np.clip(t_raw, lo, hi)
        foot = a + dd * t[:, None]
        dist_sq = np.sum((np.array([qx, qy]) - foot) ** 2, axis=1)
        k = int(np.argmin(dist_sq))
        i = int(idx[k])
        seg_len = math.sqrt(float(length_sq[i]))
        ux, uy = float(dd[k, 0]) / seg_len, float(dd[k, 1]) / seg_len
        h = float(heading_rad[i])
        if ux * math.cos(h) + uy * math.sin(h) < 0.0:  # reverse: the path runs against the body heading
            ux, uy = -ux, -uy
        ex, ey = qx - float(foot[k, 0]), qy - float(foot[k, 1])
        s_along = float(s_m[i]) + float(t[k]) * float(s_m[i + 1] - s_m[i])
        return _Projection(i, float(np.clip(t[k], 0.0, 1.0)), s_along, ux * ey - uy * ex)
    i = 0 if n == 1 else int(np.argmin(np.sum((points - np.array([qx, qy])) ** 2, axis=1)))
    h = float(heading_rad[i])
    ex, ey = qx - float(points[i, 0]), qy - float(points[i, 1])
    along_m = direction * (ex * math.cos(h) + ey * math.sin(h))
    return _Projection(i, 0.0, float(s_m[i]) + along_m, math.cos(h) * ey - math.sin(h) * ex)


def _lerp(values: FloatArray, p: _Projection) -> float:
    j = min(p.index + 1, len(values) - 1)
    return float(values[p.index] + p.fraction * (values[j] - values[p.index]))


def _lerp_angle(values: FloatArray, p: _Projection) -> float:
    j = min(p.index + 1, len(values) - 1)
    a = float(values[p.index])
    return a + p.fraction * _wrap(float(values[j]) - a)


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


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
        self._steering_rad = float(np.clip(steering_rad, -self.params.max_steering_rad, self.params.max_steering_rad)) \
            if math.isfinite(steering_rad) else 0.0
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
        values = (pose.x_m, pose.y_m, pose.yaw_rad, ego.speed_mps)
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
            return "ego state not finite"
        if max(abs(pose.x_m), abs(pose.y_m)) > p.max_abs_coordinate_m or abs(ego.speed_mps) > p.max_abs_speed_mps \
                or abs(pose.yaw_rad) > 1e6:
            return "ego state implausible"
        if ego.gear not in tuple(Gear):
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
        p = self.params
        try:
            arrays = [np.asarray(getattr(trajectory, n), dtype=np.float64)
                      for n in ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm")]
        except (AttributeError, TypeError, ValueError):
            return "trajectory malformed"
        n = arrays[0].shape
        if any(a.ndim != 1 or a.shape != n for a in arrays) or arrays[0].size == 0:
            return "trajectory empty or ragged"
        if not all(bool(np.all(np.isfinite(a))) for a in arrays) or not math.isfinite(trajectory.start_time_s):
            return "trajectory not finite"
        t, x, y, yaw, v, a, k = arrays
        if t.size > 1 and not bool(np.all(np.diff(t) > 0)):
            return "trajectory time not increasing"
        if (np.max(np.abs(np.concatenate([x, y]))) > p.max_abs_coordinate_m or np.max(np.abs(t)) > 1e7
                or np.max(np.abs(yaw)) > 1e6 or np.any(v < 0) or np.max(v) > p.max_abs_speed_mps
                or np.max(np.abs(a)) > p.max_abs_accel_mps2 or np.max(np.abs(k)) > 1e3):
            return "trajectory implausible"
        if trajectory.gear not in tuple(Gear):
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
        centre = _project(path.centre, path.heading_rad, path.s_m, ego.pose.x_m, ego.pose.y_m,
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
        x, y, yaw = ego.pose.x_m, ego.pose.y_m, ego.pose.yaw_rad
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
        traj = path.trajectory
        exhausted = age_s > float(t[-1])
        if exhausted:
            v_ref, a_ref, s_ref, stop_index = 0.0, 0.0, float(path.s_m[-1]), len(t) - 1
        else:
            tau = max(age_s, float(t[0]))
            v_ref = float(np.interp(tau, t, traj.v_mps))
            a_ref = float(np.interp(tau, t, traj.a_mps2))
            s_ref = float(np.interp(tau, t, path.s_m))
            ahead = np.flatnonzero(path.stop[int(np.searchsorted(t, tau, side="left")):])
            stop_index = int(np.searchsorted(t, tau, side="left") + ahead[0]) if ahead.size else -1
        d_stop_m = float(path.s_m[stop_index]) - s_ego_m if stop_index >= 0 else math.inf
        standstill = abs(v_travel_mps) < p.standstill_speed_mps
        at_stop = d_stop_m < p.stop_tolerance_m and v_ref <= _STOP_SPEED_EPS_MPS and a_ref <= 0.0
        if standstill and at_stop:
            self._integral_mps2 = 0.0
            return self._hold_accel(v_travel_mps, dt_s)

        position_error_m = float(np.clip(s_ref - s_ego_m, -p.position_error_limit_m, p.position_error_limit_m))
        v_target = max(v_ref + p.position_gain_1ps * position_error_m, 0.0)
        a_ff = a_ref
        v_cap = math.sqrt(2.0 * p.stop_decel_mps2 * max(d_stop_m, 0.0))
        if v_target > v_cap:
            v_target, a_ff = v_cap, min(a_ref, -p.stop_decel_mps2 if v_cap > 0.0 else 0.0)
        if standstill and v_target < p.standstill_speed_mps and a_ff <= 0.0:
            self._integral_mps2 = 0.0
            return self._hold_accel(v_travel_mps, dt_s)
        error = v_target - v_travel_mps
        self._integral_mps2 = float(np.clip(self._integral_mps2 + p.speed_integral_gain_1ps2 * error * dt_s,
                                            -p.speed_integral_limit_mps2, p.speed_integral_limit_mps2))
        accel = a_ff + p.speed_gain_1ps * error + self._integral_mps2
        accel = float(np.clip(accel, -p.max_decel_mps2, p.max_accel_mps2))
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
        steering_rad = float(np.clip(steering_rad, self._steering_rad - step_rad, self._steering_rad + step_rad))
        steering_rad = float(np.clip(steering_rad, -p.max_steering_rad, p.max_steering_rad))
        accel_mps2 = float(np.clip(accel_mps2, -p.max_decel_mps2, p.max_accel_mps2))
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
            self._gear = gear if gear in tuple(Gear) else Gear.DRIVE
        try:
            accel = self._brake_accel(self._last_speed_mps, p.emergency_decel_mps2, dt_s)
            accel = float(np.clip(accel, -p.max_decel_mps2, p.max_accel_mps2))
            if gear_direction(self._gear) == 0:
                accel = min(accel, 0.0)
            return ControlCommand(self._steering_rad, math.tan(self._steering_rad) / p.wheelbase_m, accel,
                                  gear=self._gear, turn_signal=TurnSignal.HAZARD)
        except Exception:  # pragma: no cover - last resort, the values above are finite by construction
            return ControlCommand(0.0, 0.0, -p.emergency_decel_mps2, gear=Gear.DRIVE, turn_signal=TurnSignal.HAZARD)
