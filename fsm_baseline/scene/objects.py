"""Tracked objects and static obstacles in route coordinates (station along, offset across).

All objects are projected onto the route-ahead polyline at once (one compiled scan), once per cycle;
the states and managers then ask cheap questions: which object leads in my lane, what blocks it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import StaticObstacle, TrackedObject
from annieway_gym.world.geometry import FloatArray
from fsm_baseline.array_cache import ReadOnlyArrayCache
from fsm_baseline.scene import projection_kernels as K
from fsm_baseline.scene.route_tracker import RouteAhead


@dataclass(frozen=True, slots=True)
class ObjectOnRoute:
    """An object seen from the route: where along it, how far across, which way it moves."""

    obj: TrackedObject
    station_m: float  # of the object's centre along the route-ahead polyline
    offset_m: float  # left positive
    heading_error_rad: float  # object heading minus route heading
    gap_m: float  # ego front bumper to the object's near end, along the route
    in_lane: bool
    along_speed_mps: float  # speed component along the route (negative: oncoming)


@dataclass(frozen=True, slots=True)
class ObstacleOnRoute:
    obstacle: StaticObstacle
    gap_m: float  # ego front bumper to the obstacle's nearest point along the route
    in_lane: bool


@dataclass(frozen=True, slots=True)
class _Segments:
    """What projecting points on a polyline needs of it: its segment table (rows of
    :mod:`fsm_baseline.scene.projection_kernels`: starts, vectors, squared lengths at least 1e-12,
    lengths, headings) and the bounding box of its vertices."""

    line: FloatArray
    table: FloatArray
    lo_x: float
    lo_y: float
    hi_x: float
    hi_y: float

    @classmethod
    def of(cls, line: FloatArray) -> _Segments:
        a = line[:-1]
        seg = line[1:] - a
        seg_len2 = np.maximum(seg[:, 0] * seg[:, 0] + seg[:, 1] * seg[:, 1], 1e-12)  # (no fused multiply-add)
        lo, hi = line.min(axis=0).tolist(), line.max(axis=0).tolist()
        table = np.empty((7, len(seg)))
        table[K.AX], table[K.AY], table[K.SX], table[K.SY] = a[:, 0], a[:, 1], seg[:, 0], seg[:, 1]
        table[K.LEN2], table[K.LENGTH], table[K.HEADING] = seg_len2, np.sqrt(seg_len2), np.arctan2(seg[:, 1], seg[:, 0])
        return cls(line, table, lo[0], lo[1], hi[0], hi[1])


_SEGMENTS: ReadOnlyArrayCache[_Segments] = ReadOnlyArrayCache(_Segments.of, size=32)


def _segments(line: FloatArray) -> _Segments:
    """:class:`_Segments` of a polyline of two or more vertices; kept for read-only arrays (the
    route-ahead polylines, the same array for many cycles), computed afresh for any other."""
    return _SEGMENTS(line)


def project_points(ahead: RouteAhead, points: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Stations, signed offsets and segment headings of (N, 2) points on the route polyline."""
    line = ahead.polyline
    if len(line) < 2:
        d = points - line[0]
        return np.zeros(len(points)), np.hypot(d[:, 0], d[:, 1]), np.zeros(len(points))
    station, offset, heading = _project(_segments(line), ahead.stations, points)
    return np.array(station), np.array(offset), np.array(heading)


def _project(g: _Segments, stations: FloatArray, points: FloatArray) -> tuple[list[float], list[float], list[float]]:
    """:func:`project_points` on a polyline's segments, as lists: the nearest segment of each point
    (the first of equally near ones, as ``argmin`` picks it), in one compiled scan
    (:func:`fsm_baseline.scene.projection_kernels.project_points`)."""
    xy = np.ascontiguousarray(points.T, dtype=np.float64)
    out = K.project_points(g.table, np.ascontiguousarray(stations, dtype=np.float64), xy[0], xy[1]).tolist()
    return out[0], out[1], out[2]


def objects_on_route(ahead: RouteAhead, objects: Sequence[TrackedObject], lane_width_m: float,
                     ego_front_station_m: float, lateral_margin_m: float = 0.3,
                     max_offset_m: float = 12.0) -> list[ObjectOnRoute]:
    """Objects near the route ahead, nearest first, with their gap to the ego's front bumper."""
    if not objects:
        return []
    line = ahead.polyline
    g = _segments(line) if len(line) >= 2 else None
    box = (g.lo_x, g.lo_y, g.hi_x, g.hi_y) if g is not None else tuple(line[0].tolist() * 2)
    # an object outside the polyline's bounding box grown by max_offset_m is farther than that
    # from every point of the polyline: its offset would rule it out, so it is not projected
    lo_x, lo_y, hi_x, hi_y = box[0] - max_offset_m, box[1] - max_offset_m, box[2] + max_offset_m, box[3] + max_offset_m
    inside, xy = [], []
    for i, o in enumerate(objects):
        x, y = o.pose.x_m, o.pose.y_m
        if not (x < lo_x or x > hi_x or y < lo_y or y > hi_y):
            inside.append(i)
            xy.append((x, y))
    if not inside:
        return []
    points = np.array(xy)
    projected = _project(g, ahead.stations, points) if g is not None else \
        tuple(a.tolist() for a in project_points(ahead, points))
    return _objects_near(ahead, objects, lane_width_m, ego_front_station_m, lateral_margin_m, max_offset_m, inside,
                         *projected)


def _objects_near(ahead: RouteAhead, objects: Sequence[TrackedObject], lane_width_m: float,
                  ego_front_station_m: float, lateral_margin_m: float, max_offset_m: float, inside: list[int],
                  stations: list[float], offsets: list[float], headings: list[float]) -> list[ObjectOnRoute]:
    """The projected objects ``inside`` (their stations, offsets, headings) within reach, nearest first."""
    length, half_lane = ahead.length_m, 0.5 * lane_width_m - lateral_margin_m
    out = []
    for k, i in enumerate(inside):
        obj, station, offset = objects[i], stations[k], offsets[k]
        if abs(offset) > max_offset_m or station >= length + obj.length_m:
            continue
        err = math.remainder(obj.pose.yaw_rad - headings[k], math.tau)
        sin_e, cos_e = abs(math.sin(err)), abs(math.cos(err))
        half_extent = 0.5 * (sin_e * obj.length_m + cos_e * obj.width_m)
        along_half = 0.5 * (cos_e * obj.length_m + sin_e * obj.width_m)
        out.append(ObjectOnRoute(obj, station, offset, err, station - along_half - ego_front_station_m,
                                 abs(offset) - half_extent < half_lane, obj.speed_mps * math.cos(err)))
    out.sort(key=_gap)
    return out


def _gap(o: ObjectOnRoute) -> float:
    return o.gap_m


def obstacles_on_route(ahead: RouteAhead, obstacles: Sequence[StaticObstacle], lane_width_m: float,
                       ego_front_station_m: float) -> list[ObstacleOnRoute]:
    """Static obstacles whose polygon reaches into the lane ahead, nearest first."""
    out = []
    for obs in obstacles:
        pts = np.asarray(obs.polygon_m, dtype=float)
        station, offset, _ = project_points(ahead, pts)
        inside = np.abs(offset) < 0.5 * lane_width_m
        if not np.any(np.abs(offset) < 0.5 * lane_width_m + 6.0):
            continue
        in_lane = bool(np.any(inside)) or bool(np.min(offset) < 0 < np.max(offset))
        out.append(ObstacleOnRoute(obs, float(np.min(station)) - ego_front_station_m, in_lane))
    out.sort(key=lambda o: o.gap_m)
    return out


def lead_vehicle(on_route: Sequence[ObjectOnRoute], min_gap_m: float = -2.0) -> ObjectOnRoute | None:
    """The nearest object in the ego's lane ahead of its front bumper."""
    return next((o for o in on_route if o.in_lane and o.gap_m > min_gap_m), None)
