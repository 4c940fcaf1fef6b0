"""Paths for lane driving and their conversion to the ``Trajectory`` the controller tracks.

A path is an (N, 2) polyline in map metres; a trajectory samples a speed profile along it.
Lane changes and overtakes are ramps between two lane polylines: the lateral blend weight
follows a smoothstep over the change length, so heading and curvature stay continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import Gear, Trajectory, TurnSignal
from annieway_gym.world.geometry import FloatArray, cumulative_length, resample_polyline
from fsm_baseline.array_cache import ReadOnlyArrayCache
from fsm_baseline.motion import kernels
from fsm_baseline.motion.kernels import SQUARE, path_samples, trajectory_samples
from fsm_baseline.motion.profile import Profile, ProfileLimits, SpeedPlan, profile_kernel_args
from fsm_baseline.scene.objects import project_points
from fsm_baseline.scene.route_tracker import RouteAhead


def path_curvature(points: FloatArray) -> FloatArray:
    """Signed curvature at each vertex of a polyline (1/m), from the heading change per metre."""
    if len(points) < 3:
        return np.zeros(len(points))
    d = np.diff(points, axis=0)
    return _curvature(d, np.unwrap(np.arctan2(d[:, 1], d[:, 0])))


def unwrap_rad(angles: FloatArray) -> FloatArray:
    """``np.unwrap`` of a 1-D float64 array with its defaults (period 2 pi), written out.

    The same operations in the same order as numpy's (so the same values) without its generic
    set-up for any axis, dtype and period, which costs more than the arithmetic on a route-ahead
    polyline (measured in bench_planner).
    """
    dd = angles[1:] - angles[:-1]  # np.diff
    ddmod = np.mod(dd + math.pi, math.tau) - math.pi  # numpy: mod(dd - (-pi), 2 pi) + (-pi)
    ddmod[(ddmod == -math.pi) & (dd > 0)] = math.pi  # the boundary: +pi for a step of +pi
    correct = ddmod - dd
    correct[np.abs(dd) < math.pi] = 0.0
    out = angles.copy()
    out[1:] = angles[1:] + correct.cumsum()
    return out


def _curvature(d: FloatArray, heading: FloatArray) -> FloatArray:
    """:func:`path_curvature` from a polyline's (three or more vertices) segment vectors and unwrapped
    segment headings (which :class:`PathGeometry` computes once for the curvature and the sampling)."""
    ds = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)
    k_seg = np.diff(heading) / (0.5 * (ds[1:] + ds[:-1]))
    k = np.concatenate([k_seg[:1], k_seg, k_seg[-1:]])
    if len(k) >= 5:  # light smoothing: waypoint splines have small kinks at their knots
        # the edge padding by hand: np.pad(k, 2, mode="edge") costs more than the smoothing
        k = np.convolve(np.concatenate([k[:1], k[:1], k, k[-1:], k[-1:]]), np.ones(5) / 5.0, mode="valid")
    return k


def sample_path(points: FloatArray, stations: FloatArray, s_query: FloatArray
                ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x, y, yaw at arc lengths ``s_query`` (clamped to the path)."""
    return _sample(points, stations, *_headings(points, stations), s_query)


def _headings(points: FloatArray, stations: FloatArray) -> tuple[FloatArray | None, FloatArray | None]:
    """The unwrapped heading of each segment and the station of its middle (None for a point)."""
    if len(points) < 2:
        return None, None
    d = np.diff(points, axis=0)
    return np.unwrap(np.arctan2(d[:, 1], d[:, 0])), 0.5 * (stations[1:] + stations[:-1])


def _sample(points: FloatArray, stations: FloatArray, seg_heading: FloatArray | None, mids: FloatArray | None,
            s_query: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    s_q = np.minimum(np.maximum(s_query, 0.0), stations[-1] if len(stations) else 0.0)  # np.clip, less overhead
    x = np.interp(s_q, stations, points[:, 0])
    y = np.interp(s_q, stations, points[:, 1])
    if seg_heading is None or mids is None:
        return x, y, np.zeros_like(x)
    yaw = np.interp(s_q, mids, seg_heading) if len(mids) > 1 else np.full_like(s_q, seg_heading[0])
    return x, y, yaw


@dataclass(frozen=True, slots=True)
class PathGeometry:
    """What sampling a trajectory along a path needs of the path, computed once per path."""

    points: FloatArray
    stations: FloatArray  # arc length at each vertex
    curvature: FloatArray  # :func:`path_curvature` at each vertex
    seg_heading: FloatArray | None  # unwrapped heading of each segment
    mids: FloatArray | None  # station of each segment's middle
    x_m: FloatArray  # the points' coordinates as contiguous arrays: np.interp copies a strided column
    y_m: FloatArray

    @classmethod
    def of(cls, points: FloatArray) -> PathGeometry:
        if len(points) < 3:
            stations = cumulative_length(points)
            x, y = points[:, 0].copy(), points[:, 1].copy()
            return cls(points, stations, path_curvature(points), *_headings(points, stations), x, y)
        # one compiled call: the arithmetic of path_curvature's and _headings' numpy forms, the same floats
        vert, seg = kernels.path_geometry(np.ascontiguousarray(points, dtype=np.float64))
        return cls(points, vert[kernels.GEO_STATION], vert[kernels.GEO_CURVATURE], seg[kernels.GEO_HEADING],
                   seg[kernels.GEO_MID], vert[kernels.GEO_X], vert[kernels.GEO_Y])


_GEOMETRY: ReadOnlyArrayCache[PathGeometry] = ReadOnlyArrayCache(PathGeometry.of, size=32)


def path_geometry(points: FloatArray) -> PathGeometry:
    """:class:`PathGeometry` of ``points``; kept for read-only arrays (the route-ahead polylines,
    which stay the same array for many cycles), computed afresh for any other."""
    return _GEOMETRY(points)


def trajectory_along(points: FloatArray, start_station_m: float, profile: Profile, start_time_s: float,
                     gear: Gear = Gear.DRIVE, turn_signal: TurnSignal = TurnSignal.NONE,
                     geometry: PathGeometry | None = None) -> Trajectory:
    """Sample ``profile`` (stations relative to ``start_station_m``) along a path.

    ``geometry`` is ``points``' :class:`PathGeometry` when the caller has it already. The
    stations are clamped to the path; position, segment heading and curvature are interpolated
    there, the yaw wrapped to [-pi, pi), the speed clamped at zero. One compiled call
    (:func:`fsm_baseline.motion.kernels.path_samples`, the same floats as the numpy form in
    ``tests/fsm_baseline/motion/profile_reference.py``); the trajectory's arrays are rows of
    one block.
    """
    g = geometry if geometry is not None and geometry.points is points else path_geometry(points)
    if not len(g.stations):
        raise IndexError("trajectory_along: a path of no points")
    mids, heading, has_heading = _segments(g)
    t, s, v, a = (np.ascontiguousarray(r, dtype=np.float64)  # as the kernel takes them (integrate_profile's are)
                  for r in (profile.t_s, profile.s_m, profile.v_mps, profile.a_mps2))
    out = path_samples(t, s, v, a, start_station_m, g.stations, g.x_m, g.y_m, g.curvature, mids, heading,
                       has_heading, gear is Gear.REVERSE)
    return Trajectory(t_s=out[0], x_m=out[1], y_m=out[2], yaw_rad=out[3], v_mps=out[4], a_mps2=out[5],
                      curvature_1pm=out[6], gear=gear, turn_signal=turn_signal, start_time_s=start_time_s)


_NO_SEGMENTS = np.empty(0)
_NO_SEGMENTS.flags.writeable = False


def _segments(g: PathGeometry) -> tuple[FloatArray, FloatArray, bool]:
    """The segment middles and headings as the kernels take them: empty, and False, for a point."""
    if g.mids is None or g.seg_heading is None:
        return _NO_SEGMENTS, _NO_SEGMENTS, False
    return g.mids, g.seg_heading, True


def profile_along(points: FloatArray, start_station_m: float, v0_mps: float, plan: SpeedPlan, limits: ProfileLimits,
                  horizon_s: float, dt_s: float, curve_speeds_mps: FloatArray, start_time_s: float,
                  gear: Gear = Gear.DRIVE, turn_signal: TurnSignal = TurnSignal.NONE,
                  geometry: PathGeometry | None = None) -> Trajectory:
    """``trajectory_along(points, start, integrate_profile(v0, plan, limits, horizon, dt, stations - start,
    curve_speeds), ...)`` in one compiled call (:func:`fsm_baseline.motion.kernels.trajectory_samples`):
    the same floats, without the calls' overhead twice (``drive`` once a cycle and more).

    ``curve_speeds_mps`` are the curve limits at ``points``' vertices; ``geometry`` is ``points``'
    :class:`PathGeometry` when the caller has it already.
    """
    g = geometry if geometry is not None and geometry.points is points else path_geometry(points)
    if not len(g.stations):
        raise IndexError("profile_along: a path of no points")
    cv = np.ascontiguousarray(curve_speeds_mps, dtype=np.float64)
    if len(cv) != len(g.stations):
        raise ValueError("profile_along: curve speeds not one per vertex")
    mids, heading, has_heading = _segments(g)
    out = trajectory_samples(*profile_kernel_args(v0_mps, plan, limits, horizon_s, dt_s), start_station_m, g.stations,
                             g.x_m, g.y_m, g.curvature, mids, heading, has_heading, cv, gear is Gear.REVERSE, SQUARE)
    return Trajectory(t_s=out[0], x_m=out[1], y_m=out[2], yaw_rad=out[3], v_mps=out[4], a_mps2=out[5],
                      curvature_1pm=out[6], gear=gear, turn_signal=turn_signal, start_time_s=start_time_s)


def smoothstep(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def lane_change_path(ahead: RouteAhead, target_line: FloatArray, start_m: float, length_m: float,
                     step_m: float = 1.0, back_line: FloatArray | None = None, back_start_m: float | None = None,
                     back_length_m: float | None = None) -> FloatArray:
    """A ramp from the route ahead onto ``target_line`` (and optionally back again).

    ``start_m`` is the change point, measured along the route ahead from its first vertex;
    ``length_m`` is the ramp length. With ``back_line``/``back_start_m`` the path changes back
    to ``back_line`` (the original lane) after driving on the target lane: an overtake.
    """
    base = resample_polyline(ahead.polyline, step_m)
    s = cumulative_length(base)
    target_pts = _project_onto(target_line, base)
    w = smoothstep((s - start_m) / max(length_m, 1e-3))
    if back_start_m is not None:
        back = _project_onto(back_line if back_line is not None else ahead.polyline, base)
        w_back = smoothstep((s - back_start_m) / max(back_length_m or length_m, 1e-3))
        lateral = (1 - w)[:, None] * base + w[:, None] * target_pts
        return (1 - w_back)[:, None] * lateral + w_back[:, None] * back
    path = (1 - w)[:, None] * base + w[:, None] * target_pts
    end = start_m + length_m
    if s[-1] < end + 20.0:  # the route ahead ends before the ramp does: continue along the target lane
        tail = _continue_along(target_line, path[-1], end + 20.0 - s[-1], step_m)
        if len(tail):
            path = np.vstack([path, tail])
    return path


def _project_onto(line: FloatArray, points: FloatArray) -> FloatArray:
    view = RouteAhead(0, line, cumulative_length(line), np.zeros(len(line), dtype=int), 0.0)
    station, _, _ = project_points(view, points)
    st = cumulative_length(line)
    return np.column_stack([np.interp(station, st, line[:, 0]), np.interp(station, st, line[:, 1])])


def _continue_along(line: FloatArray, start: FloatArray, length_m: float, step_m: float) -> FloatArray:
    view = RouteAhead(0, line, cumulative_length(line), np.zeros(len(line), dtype=int), 0.0)
    station, _, _ = project_points(view, start[None, :])
    st = cumulative_length(line)
    s = np.arange(float(station[0]) + step_m, min(float(station[0]) + length_m, float(st[-1])), step_m)
    return np.column_stack([np.interp(s, st, line[:, 0]), np.interp(s, st, line[:, 1])])
