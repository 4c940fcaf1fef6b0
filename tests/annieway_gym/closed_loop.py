"""Closed-loop runner for the controller tests: planner stub + controller + a plant, with error logs."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from annieway_gym.control import ControllerParams, TrajectoryController
from annieway_gym.types import ControlCommand, EgoState, FloatArray, Gear, Pose2D
from annieway_gym.vehicle_model import KinematicBicycle
from tests.annieway_gym.trajectories import Reference


class Plant(Protocol):
    def ego_state(self) -> EgoState: ...

    def step(self, command: ControlCommand, dt_s: float) -> None: ...


@dataclass
class Log:
    """What happened at each control step (before the step is applied)."""

    t_s: list[float] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    yaw_rad: list[float] = field(default_factory=list)
    speed_mps: list[float] = field(default_factory=list)
    lateral_m: list[float] = field(default_factory=list)
    speed_error_mps: list[float] = field(default_factory=list)
    along_m: list[float] = field(default_factory=list)
    commands: list[ControlCommand] = field(default_factory=list)
    faults: list[str | None] = field(default_factory=list)

    def after(self, t0_s: float, name: str) -> FloatArray:
        t = np.asarray(self.t_s)
        return np.asarray(getattr(self, name))[t >= t0_s]


def path_error(ref: Reference, x: float, y: float, t_s: float, window_s: float = 6.0) -> tuple[float, float]:
    """(unsigned distance to the planned path, arc length of the foot) near the plan's time ``t_s``."""
    tr = ref.trajectory
    sel = np.flatnonzero(np.abs(tr.t_s - t_s) <= window_s)
    lo, hi = max(int(sel[0]) - 1, 0), min(int(sel[-1]) + 1, len(tr) - 1)
    px, py = tr.x_m[lo:hi + 1], tr.y_m[lo:hi + 1]
    ax, ay, dx, dy = px[:-1], py[:-1], np.diff(px), np.diff(py)
    len_sq = dx * dx + dy * dy
    ok = len_sq > 1e-12
    if not np.any(ok):
        return math.hypot(x - px[0], y - py[0]), float(ref.s_m[lo])
    ax, ay, dx, dy, len_sq = ax[ok], ay[ok], dx[ok], dy[ok], len_sq[ok]
    t = np.clip(((x - ax) * dx + (y - ay) * dy) / len_sq, 0.0, 1.0)
    dist = np.hypot(x - ax - t * dx, y - ay - t * dy)
    k = int(np.argmin(dist))
    s0 = ref.s_m[lo:hi][ok]
    return float(dist[k]), float(s0[k] + t[k] * math.sqrt(len_sq[k]))


def run(ref: Reference, controller: TrajectoryController, plant: Plant, duration_s: float,
        dt_s: float = 0.05, replan_s: float = 0.1, publish_until_s: float = math.inf) -> Log:
    """Drive ``plant`` along ``ref`` for ``duration_s``: a new trajectory every ``replan_s`` (until
    ``publish_until_s``), one command per ``dt_s``."""
    log = Log()
    trajectory = ref.slice(0.0)
    next_plan = replan_s
    steps = round(duration_s / dt_s)
    for k in range(steps):
        t = k * dt_s
        if t + 1e-9 >= next_plan and t < publish_until_s:
            trajectory = ref.slice(t)
            next_plan += replan_s
        ego = plant.ego_state()
        cmd = controller.command(ego, trajectory, t)
        lat, along = path_error(ref, ego.pose.x_m, ego.pose.y_m, t)
        _, _, _, v_ref = ref.state_at(t)
        log.t_s.append(t)
        log.x_m.append(ego.pose.x_m)
        log.y_m.append(ego.pose.y_m)
        log.yaw_rad.append(ego.pose.yaw_rad)
        log.speed_mps.append(ego.speed_mps)
        log.lateral_m.append(lat)
        log.along_m.append(along)
        log.speed_error_mps.append(abs(abs(ego.speed_mps) - v_ref))
        log.commands.append(cmd)
        log.faults.append(controller.last_fault)
        plant.step(cmd, dt_s)
    return log


def start_state(ref: Reference, dx_m: float = 0.0, dy_m: float = 0.0, dyaw_rad: float = 0.0
                ) -> tuple[Pose2D, float]:
    """Pose and signed speed on the plan's start (optionally offset).

    The body heading is the tangent minus the kinematic slip of the start curvature (the state the
    bicycle has on that path), so a start on a curve is not a heading offset in disguise.
    """
    p = ref.start_pose()
    params = ControllerParams()
    u = float(params.rear_curvature_1pm(ref.trajectory.curvature_1pm[:1])[0])
    slip = math.atan(params.ref_from_rear_axle_m * u)
    v0 = float(ref.trajectory.v_mps[0])
    sign = -1.0 if ref.trajectory.gear == Gear.REVERSE else 1.0
    return Pose2D(p.x_m + dx_m, p.y_m + dy_m, p.yaw_rad - slip + dyaw_rad), sign * v0


def bicycle_at(ref: Reference, dx_m: float = 0.0, dy_m: float = 0.0, dyaw_rad: float = 0.0) -> KinematicBicycle:
    """The bicycle on the plan's start (optionally offset), at the plan's initial speed and gear."""
    pose, speed = start_state(ref, dx_m, dy_m, dyaw_rad)
    return KinematicBicycle(pose, speed_mps=speed, gear=ref.trajectory.gear)
