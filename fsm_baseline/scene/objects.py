"""Tracked objects and static obstacles in route coordinates (station along, offset across).

All objects are projected onto the route-ahead polyline at once with numpy, once per cycle;
the states and managers then ask cheap questions: which object leads in my lane, what blocks it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import StaticObstacle, TrackedObject
from annieway_gym.world.geometry import FloatArray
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


def project_points(ahead: RouteAhead, points: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Stations, signed offsets and segment headings of (N, 2) points on the route polyline."""
    line = ahead.polyline
    if len(line) < 2:
        d = points - line[0]
        return np.zeros(len(points)), np.hypot(d[:, 0], d[:, 1]), np.zeros(len(points))
    a = line[:-1]
    seg = line[1:] - a
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    rel = points[:, None, :] - a[None, :, :]  # (N, M, 2)
    t = np.minimum(np.maximum(np.einsum("nmk,mk->nm", rel, seg) / seg_len2, 0.0), 1.0)  # np.clip, less overhead
    closest = a[None, :, :] + t[:, :, None] * seg[None, :, :]
    dist = np.hypot(points[:, None, 0] - closest[:, :, 0], points[:, None, 1] - closest[:, :, 1])
    j = np.argmin(dist, axis=1)
    rows = np.arange(len(points))
    seg_j = seg[j]
    station = ahead.stations[j] + t[rows, j] * np.sqrt(seg_len2[j])
    cross = seg_j[:, 0] * (points[:, 1] - closest[rows, j, 1]) - seg_j[:, 1] * (points[:, 0] - closest[rows, j, 0])
    offset = np.copysign(dist[rows, j], cross)
    heading = np.arctan2(seg_j[:, 1], seg_j[:, 0])
    return station, offset, heading


def objects_on_route(ahead: RouteAhead, objects: Sequence[TrackedObject], lane_width_m: float,
                     ego_front_station_m: float, lateral_margin_m: float = 0.3,
                     max_offset_m: float = 12.0) -> list[ObjectOnRoute]:
    """Objects near the route ahead, nearest first, with their gap to the ego's front bumper."""
    if not objects:
        return []
    pts = np.array([[o.pose.x_m, o.pose.y_m] for o in objects])
    # an object outside the polyline's bounding box grown by max_offset_m is farther than that
    # from every point of the polyline: its offset would rule it out, so it is not projected
    line = ahead.polyline
    lo, hi = line.min(axis=0) - max_offset_m, line.max(axis=0) + max_offset_m
    inside = np.flatnonzero(~np.any((pts < lo) | (pts > hi), axis=1)).tolist()
    if not inside:
        return []
    station_a, offset_a, heading_a = project_points(ahead, pts[inside])
    stations, offsets, headings = station_a.tolist(), offset_a.tolist(), heading_a.tolist()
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
    out.sort(key=lambda o: o.gap_m)
    return out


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
