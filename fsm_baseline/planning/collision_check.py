"""The low-level collision check of every trajectory the planner emits.

Objects are predicted at constant velocity, along their lane when one is given (a polyline),
else along their last heading. Ego and object footprints are compared at every time step of the
horizon (separating-axis test on rectangles, vectorised). When a collision is probable, the
check produces an alternative: a small lateral shift within the lane when one is free over the
whole horizon, else a stop profile on the same path that stops short of the conflict. It never
produces a trajectory that leaves the drivable area: a trajectory that would is cut by a stop.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely
from shapely.geometry import LineString
from shapely.geometry.base import BaseGeometry

from annieway_gym.types import FloatArray, TrackedObject, Trajectory
from fsm_baseline import safety_kernels
from fsm_baseline.planning.params import LowLevelCheckParams, VehicleParams


@dataclass(frozen=True)
class CheckResult:
    """``action`` is ``"keep"``, ``"shift"``, ``"stop"`` or ``"stop_drivable"``; ``safe`` says
    whether the returned trajectory is free of predicted conflicts over the horizon."""

    safe: bool
    action: str
    trajectory: Trajectory
    conflict_time_s: float | None = None
    conflict_object_id: int | None = None


_LENGTH_SIGNS = np.array([-1.0, 1.0, 1.0, -1.0])  # the corners, counter-clockwise from the rear right
_WIDTH_SIGNS = np.array([-1.0, -1.0, 1.0, 1.0])


def _boxes(cx: FloatArray, cy: FloatArray, yaw: FloatArray, half_l: FloatArray | float,
           half_w: FloatArray | float) -> FloatArray:
    """Corners (..., 4, 2) of oriented rectangles.

    All four corners in one pass (a loop over them cost four times the numpy calls, measured in
    bench_planner); per corner ``cx + c * lx - s * ly`` and ``cy + s * lx + c * ly``.
    """
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    lx = _LENGTH_SIGNS * np.asarray(half_l)[..., None]
    ly = _WIDTH_SIGNS * np.asarray(half_w)[..., None]
    out = np.empty((*np.shape(cx), 4, 2))
    out[..., 0] = np.asarray(cx)[..., None] + c * lx - s * ly
    out[..., 1] = np.asarray(cy)[..., None] + s * lx + c * ly
    return out


def boxes_overlap(a: FloatArray, b: FloatArray) -> FloatArray:
    """Separating-axis test of rectangles with corners ``a`` (..., 4, 2) and ``b`` (..., 4, 2).

    The candidate axes are the normals of each rectangle's first two edges, all four measured in
    one pass (a loop over the axes cost four times the numpy calls, measured in bench_planner).
    Each projection is ``x * nx + y * ny``, the products and the sum of the axis-by-axis test.
    """
    ea = a[..., 1:3, :] - a[..., 0:2, :]  # edges 0-1 and 1-2 of each rectangle
    eb = b[..., 1:3, :] - b[..., 0:2, :]
    edges = np.concatenate((ea, eb) if ea.shape == eb.shape else np.broadcast_arrays(ea, eb), axis=-2)  # (..., 4, 2)
    nx, ny = (-edges[..., 1])[..., :, None], edges[..., 0][..., :, None]  # (..., 4 axes, 1)
    pa = a[..., None, :, 0] * nx + a[..., None, :, 1] * ny  # (..., 4 axes, 4 corners)
    pb = b[..., None, :, 0] * nx + b[..., None, :, 1] * ny
    return np.all((pa.max(-1) >= pb.min(-1)) & (pb.max(-1) >= pa.min(-1)), axis=-1)


def predict_objects(objects: Sequence[TrackedObject], times_s: FloatArray,
                    lanes: Mapping[int, FloatArray] | None = None) -> FloatArray:
    """Predicted (x, y, yaw) of every object at every time: shape (T, M, 3)."""
    t = np.asarray(times_s, dtype=np.float64)
    out = np.zeros((t.size, len(objects), 3))
    for m, o in enumerate(objects):
        dist = np.maximum(0.0, o.speed_mps * t + 0.5 * o.accel_mps2 * t * t) if o.accel_mps2 < 0 else o.speed_mps * t
        lane = None if lanes is None else lanes.get(o.object_id)
        if lane is not None and len(lane) >= 2:
            line = LineString(np.asarray(lane, dtype=np.float64))
            s0 = line.project(shapely.Point(o.pose.x_m, o.pose.y_m))
            stations = np.clip(s0 + dist, 0.0, line.length)
            pts = shapely.line_interpolate_point(line, stations)
            ahead = shapely.line_interpolate_point(line, np.minimum(stations + 0.5, line.length))
            xy = shapely.get_coordinates(pts)
            xa = shapely.get_coordinates(ahead)
            yaw = np.arctan2(xa[:, 1] - xy[:, 1], xa[:, 0] - xy[:, 0])
            yaw = np.where(np.hypot(xa[:, 0] - xy[:, 0], xa[:, 1] - xy[:, 1]) > 1e-6, yaw, o.pose.yaw_rad)
            out[:, m] = np.column_stack([xy, yaw])
        else:
            c, s = math.cos(o.pose.yaw_rad), math.sin(o.pose.yaw_rad)
            out[:, m] = np.column_stack([o.pose.x_m + c * dist, o.pose.y_m + s * dist, np.full(t.size, o.pose.yaw_rad)])
    return out


class LowLevelCollisionCheck:
    """Checks trajectories against predicted objects and the drivable area; builds alternatives."""

    def __init__(self, vehicle: VehicleParams | None = None, params: LowLevelCheckParams | None = None,
                 drivable: BaseGeometry | None = None, lane_area: BaseGeometry | None = None) -> None:
        self.vehicle = vehicle or VehicleParams()
        self.params = params or LowLevelCheckParams()
        self.drivable = drivable
        self.lane_area = lane_area if lane_area is not None else drivable

    def _ego_boxes(self, traj: Trajectory, times: FloatArray, shift_m: float = 0.0) -> FloatArray:
        x = np.interp(times, traj.t_s, traj.x_m)
        y = np.interp(times, traj.t_s, traj.y_m)
        yaw = np.interp(times, traj.t_s, np.unwrap(traj.yaw_rad))
        x = x - np.sin(yaw) * shift_m
        y = y + np.cos(yaw) * shift_m
        v = self.vehicle
        off = v.rear_axle_to_centre_m
        m = self.params.object_margin_m
        return _boxes(x + np.cos(yaw) * off, y + np.sin(yaw) * off, yaw, 0.5 * v.length_m + m, 0.5 * v.width_m + m)

    def first_conflict(self, traj: Trajectory, objects: Sequence[TrackedObject],
                       lanes: Mapping[int, FloatArray] | None = None,
                       shift_m: float = 0.0) -> tuple[float, int] | None:
        """(time relative to the trajectory start, object id) of the first predicted overlap."""
        if not objects:
            return None
        return self._first_conflict(traj, objects, self._object_boxes(objects, lanes), shift_m)

    def _times(self) -> FloatArray:
        p = self.params
        return np.arange(0.0, p.horizon_s + 1e-9, p.time_step_s)

    def _object_boxes(self, objects: Sequence[TrackedObject], lanes: Mapping[int, FloatArray] | None) -> FloatArray:
        """Predicted object footprints (T, M, 4, 2): they do not depend on the ego's trajectory."""
        pred = predict_objects(objects, self._times(), lanes)
        hl = np.array([0.5 * o.length_m for o in objects])
        hw = np.array([0.5 * o.width_m for o in objects])
        return _boxes(pred[..., 0], pred[..., 1], pred[..., 2], hl[None, :], hw[None, :])

    def _first_conflict(self, traj: Trajectory, objects: Sequence[TrackedObject], obj: FloatArray,
                        shift_m: float = 0.0) -> tuple[float, int] | None:
        times = self._times()
        ego = self._ego_boxes(traj, times, shift_m)
        hit = boxes_overlap(ego[:, None], obj)
        if not hit.any():
            return None
        k, m = np.argwhere(hit)[0]
        return float(times[k]), objects[int(m)].object_id

    def _inside(self, traj: Trajectory, area: BaseGeometry | None, shift_m: float = 0.0) -> FloatArray:
        if area is None:
            return np.ones(len(traj), dtype=bool)
        times = np.asarray(traj.t_s)
        corners = self._ego_boxes_no_margin(traj, times, shift_m)
        inside = shapely.contains_xy(area, corners[..., 0], corners[..., 1])
        return np.asarray(np.all(inside, axis=-1))

    def _ego_boxes_no_margin(self, traj: Trajectory, times: FloatArray, shift_m: float) -> FloatArray:
        saved = self.params
        try:
            self.params = replace(saved, object_margin_m=0.0)
            return self._ego_boxes(traj, times, shift_m)
        finally:
            self.params = saved

    def check(self, traj: Trajectory, objects: Sequence[TrackedObject],
              lanes: Mapping[int, FloatArray] | None = None) -> CheckResult:
        """Keep a safe trajectory; else return a lateral shift or a stop profile short of the conflict.

        The objects' predicted footprints are computed once and shared by every candidate.
        """
        boxes = self._object_boxes(objects, lanes) if objects else None

        def conflict_of(candidate: Trajectory, shift_m: float = 0.0) -> tuple[float, int] | None:
            return None if boxes is None else self._first_conflict(candidate, objects, boxes, shift_m)

        inside = self._inside(traj, self.drivable)
        if not inside.all():
            leave = int(np.argmin(inside))
            stop = self.stop_profile(traj, float(traj.t_s[leave]) if leave > 0 else 0.0)
            return CheckResult(conflict_of(stop) is None, "stop_drivable", stop)
        conflict = conflict_of(traj)
        if conflict is None:
            return CheckResult(True, "keep", traj)
        for shift in self.params.lateral_shifts_m:
            in_lane = self._inside(traj, self.lane_area, shift).all()
            if in_lane and conflict_of(traj, shift) is None:
                return CheckResult(True, "shift", shifted(traj, shift), conflict[0], conflict[1])
        stop = self.stop_profile(traj, conflict[0])
        return CheckResult(conflict_of(stop) is None, "stop", stop, conflict[0], conflict[1])

    def stop_profile(self, traj: Trajectory, conflict_time_s: float) -> Trajectory:
        """The same path, braking to stand ``stop_distance_m`` before where the car would be at the
        conflict (harder, up to the emergency deceleration, when the comfortable one is too late).

        One compiled call (:func:`fsm_baseline.safety_kernels.stop_profile`, the arithmetic of the numpy
        and Python form kept in ``tests/fsm_baseline/safety_reference.py``): a stop is the check's
        answer in the slowest cycles, where that form cost a tenth of a millisecond.
        """
        p = self.params
        n, t, v, a = safety_kernels.stop_profile(_f64(traj.t_s), _f64(traj.x_m), _f64(traj.y_m), _f64(traj.v_mps),
                                                 float(conflict_time_s), p.stop_distance_m, p.max_decel_mps2,
                                                 p.emergency_decel_mps2)
        return Trajectory(t, traj.x_m[:n].copy(), traj.y_m[:n].copy(), traj.yaw_rad[:n].copy(), v, a,
                          traj.curvature_1pm[:n].copy(), gear=traj.gear, turn_signal=traj.turn_signal,
                          start_time_s=traj.start_time_s)


def _f64(a: FloatArray) -> FloatArray:
    return np.ascontiguousarray(a, dtype=np.float64)


def shifted(traj: Trajectory, shift_m: float) -> Trajectory:
    """The trajectory moved ``shift_m`` to its left (negative: right), same timing."""
    x = traj.x_m - np.sin(traj.yaw_rad) * shift_m
    y = traj.y_m + np.cos(traj.yaw_rad) * shift_m
    return Trajectory(traj.t_s.copy(), x, y, traj.yaw_rad.copy(), traj.v_mps.copy(), traj.a_mps2.copy(),
                      traj.curvature_1pm.copy(), gear=traj.gear, turn_signal=traj.turn_signal,
                      start_time_s=traj.start_time_s)
