"""Reference trajectories for the controller tests, and a planner stub that re-emits them every cycle.

A ``Reference`` is a dense, time-parameterised plan (the whole manoeuvre, start time 0). The stub
``Reference.slice(time_s)`` cuts the next few seconds out of it, stamped with ``start_time_s =
time_s``, as the planner does every 100 ms, so the controller sees trajectories the way it does in
the loop: each one used until the next arrives.

Conventions follow ``annieway_gym.control``: ``yaw`` is the path tangent (turned by pi in REVERSE),
``curvature`` is signed like the steering in both gears.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import FloatArray, Gear, Pose2D, Trajectory

CurvatureFn = Callable[[float], float]
ORIGIN = Pose2D(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Reference:
    """The whole plan: arrays over time, as one long ``Trajectory`` plus the stop points it contains."""

    trajectory: Trajectory
    stop_s_m: tuple[float, ...]  # arc length of each stop (where the speed reaches zero after moving)
    s_m: FloatArray  # arc length per sample

    @property
    def duration_s(self) -> float:
        return float(self.trajectory.t_s[-1])

    def state_at(self, time_s: float) -> tuple[float, float, float, float]:
        """(x, y, yaw, v) of the plan at ``time_s`` (clamped to the plan)."""
        tr = self.trajectory
        return tuple(float(np.interp(time_s, tr.t_s, arr))  # type: ignore[return-value]
                     for arr in (tr.x_m, tr.y_m, tr.yaw_rad, tr.v_mps))

    def start_pose(self) -> Pose2D:
        x, y, yaw, _ = self.state_at(0.0)
        return Pose2D(x, y, yaw)

    def slice(self, time_s: float, horizon_s: float = 5.0, step_s: float = 0.1) -> Trajectory:
        """The planner stub: the next ``horizon_s`` of the plan from ``time_s``, sampled every ``step_s``."""
        tr = self.trajectory
        end = min(time_s + horizon_s, self.duration_s)
        times = np.arange(time_s, end, step_s)
        if times.size == 0 or end - times[-1] > 1e-6:
            times = np.append(times, end) if end > time_s else np.array([time_s])
        x, y, yaw, v, a, k = (np.interp(times, tr.t_s, arr) for arr in (tr.x_m, tr.y_m, tr.yaw_rad, tr.v_mps,
                                                                        tr.a_mps2, tr.curvature_1pm))
        return Trajectory(times - time_s, x, y, yaw, v, a, k, gear=tr.gear, start_time_s=time_s)


def build(curvature: CurvatureFn, phases: Sequence[tuple[float, float]], v0_mps: float = 0.0,
          start: Pose2D = ORIGIN, gear: Gear = Gear.DRIVE, dt_s: float = 0.01,
          sample_every: int = 5) -> Reference:
    """Integrate a plan: path curvature as a function of arc length, speed as phases ``(duration_s, accel_mps2)``.

    The speed never goes below zero (a deceleration phase ends in a stop and a wait). In REVERSE
    the car travels against its heading, and a positive (steering-signed) curvature turns its
    course clockwise.
    """
    direction = 1.0 if gear != Gear.REVERSE else -1.0
    course = start.yaw_rad if direction > 0 else start.yaw_rad + math.pi
    x, y, v, s, t = start.x_m, start.y_m, v0_mps, 0.0, 0.0
    rows: list[tuple[float, float, float, float, float, float, float]] = []
    stops: list[float] = []
    moving = v0_mps > 0.0

    def record(a: float) -> None:
        yaw = course if direction > 0 else course - math.pi
        rows.append((t, x, y, yaw, v, a, curvature(s)))

    step = 0
    for duration, accel in phases:
        n = round(duration / dt_s)
        for _ in range(n):
            v_new = max(v + accel * dt_s, 0.0)
            a_eff = (v_new - v) / dt_s
            if step % sample_every == 0:
                record(a_eff)
            ds = 0.5 * (v + v_new) * dt_s
            k_mid = curvature(s + ds / 2.0)
            dcourse = direction * k_mid * ds
            x += ds * math.cos(course + dcourse / 2.0)
            y += ds * math.sin(course + dcourse / 2.0)
            course += dcourse
            s += ds
            t += dt_s
            v = v_new
            if moving and v == 0.0:
                stops.append(s)
            moving = v > 0.0
            step += 1
    record(0.0)
    tr = Trajectory.from_samples(rows, gear=gear)
    seg = np.hypot(np.diff(tr.x_m), np.diff(tr.y_m))
    return Reference(tr, tuple(stops), np.concatenate([[0.0], np.cumsum(seg)]))


def straight(speed_mps: float = 10.0, duration_s: float = 20.0, start: Pose2D = ORIGIN) -> Reference:
    """A straight line at constant speed."""
    return build(lambda s: 0.0, [(duration_s, 0.0)], v0_mps=speed_mps, start=start)


def arc(radius_m: float = 20.0, speed_mps: float = 8.0, duration_s: float = 12.0, left: bool = True,
        gear: Gear = Gear.DRIVE) -> Reference:
    """A circle arc of constant radius at constant speed (left or right, as the steering is turned)."""
    kappa = (1.0 if left else -1.0) / radius_m
    return build(lambda s: kappa, [(duration_s, 0.0)], v0_mps=speed_mps, gear=gear)


def s_curve(speed_mps: float = 8.0, max_curvature_1pm: float = 1.0 / 25.0, wavelength_m: float = 80.0,
            duration_s: float = 20.0) -> Reference:
    """Curvature varying as a sine of arc length: left, straight, right, straight, ..."""
    k = max_curvature_1pm
    return build(lambda s: k * math.sin(2.0 * math.pi * s / wavelength_m), [(duration_s, 0.0)], v0_mps=speed_mps)


def stop_and_go(cruise_mps: float = 8.0, accel_mps2: float = 1.0, decel_mps2: float = 1.6,
                cruise_s: float = 3.0, wait_s: float = 3.0, after_s: float = 6.0) -> Reference:
    """From rest: accelerate to ``cruise_mps``, cruise, brake to a stop, wait, go again."""
    return build(lambda s: 0.0, [
        (cruise_mps / accel_mps2, accel_mps2),
        (cruise_s, 0.0),
        (cruise_mps / decel_mps2, -decel_mps2),
        (wait_s, 0.0),
        (after_s, accel_mps2),
    ])


def reverse_straight(speed_mps: float = 2.0, duration_s: float = 10.0) -> Reference:
    """Backing up along a straight line at constant speed (the car faces +x and moves towards -x)."""
    return build(lambda s: 0.0, [(duration_s, 0.0)], v0_mps=speed_mps, gear=Gear.REVERSE)


def reverse_arc(radius_m: float = 12.0, speed_mps: float = 2.0, duration_s: float = 12.0) -> Reference:
    """Backing up along a circle arc with the steering turned left."""
    return arc(radius_m, speed_mps, duration_s, left=True, gear=Gear.REVERSE)
