"""The planning problem of an RNDF zone: perimeter, parking spots, entries, exits, parked cars.

Coordinates are those of ``rndf.local_frame()`` (metres, x east, y north), the frame the road
graph uses. A spot is the rectangle from its entry waypoint (.1) to its checkpoint (.2), spot
width wide. Parking follows the DARPA rule: forward in, the car's front bumper at the
checkpoint, centred in the spot. Entry and exit ports sit on the perimeter; the poses the planner
uses there are moved inside until the whole footprint is free.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from annieway_gym.types import Pose2D
from annieway_gym.world.geometry import LocalFrame
from annieway_gym.world.rndf import Rndf, Waypoint, format_id
from fsm_baseline.planning.costmap import PlanningInputError, polygon_from_points
from fsm_baseline.planning.footprint import FootprintChecker, footprint_polygon
from fsm_baseline.planning.params import VehicleParams

DEFAULT_SPOT_WIDTH_M = 3.0


class UnknownZoneError(PlanningInputError):
    """A zone, spot or port id that the RNDF does not define."""


@dataclass(frozen=True, slots=True)
class SpotGeometry:
    """A parking spot in the local frame; ``heading_rad`` points from entry to checkpoint."""

    spot_id: str
    entry_xy_m: tuple[float, float]
    checkpoint_xy_m: tuple[float, float]
    heading_rad: float
    width_m: float
    polygon: Polygon

    def parked_pose(self, vehicle: VehicleParams) -> Pose2D:
        """Rear-axle pose of a car parked by the DARPA rule (front bumper at the checkpoint)."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        back = vehicle.rear_axle_to_front_m
        return Pose2D(self.checkpoint_xy_m[0] - back * c, self.checkpoint_xy_m[1] - back * s, self.heading_rad)


@dataclass(frozen=True, slots=True)
class ZonePort:
    """An entry into or exit out of the zone at a perimeter point; ``heading_rad`` points the way
    a car drives through it (into the zone for entries, out of it for exits)."""

    point_id: str
    xy_m: tuple[float, float]
    heading_rad: float
    lane_waypoint_id: str


@dataclass(frozen=True)
class ZoneMap:
    """Everything static the zone planner needs about one zone."""

    zone_id: int
    perimeter: Polygon
    spots: dict[str, SpotGeometry]
    entries: tuple[ZonePort, ...]
    exits: tuple[ZonePort, ...]
    obstacles: tuple[BaseGeometry, ...] = field(default_factory=tuple)

    def spot(self, spot_id: str) -> SpotGeometry:
        if spot_id not in self.spots:
            known = ", ".join(sorted(self.spots)) or "none"
            raise UnknownZoneError(f"zone {self.zone_id} has no spot {spot_id} (spots: {known})")
        return self.spots[spot_id]

    def with_obstacles(self, polygons: Iterable[BaseGeometry]) -> ZoneMap:
        return replace(self, obstacles=(*self.obstacles, *polygons))

    def with_parked_cars(self, spot_ids: Iterable[str], vehicle: VehicleParams | None = None) -> ZoneMap:
        """The zone with a car parked (by the DARPA rule) in each of ``spot_ids``."""
        v = vehicle or VehicleParams()
        cars = [footprint_polygon(self.spot(s).parked_pose(v), v) for s in spot_ids]
        return self.with_obstacles(cars)

    def neighbour_spots(self, spot_id: str) -> list[str]:
        """Spots beside the given one: their rectangles are less than half a spot width away."""
        target = self.spot(spot_id)
        gap = 0.5 * target.width_m
        return [sid for sid, s in self.spots.items() if sid != spot_id and s.polygon.distance(target.polygon) < gap]


def _xy(frame: LocalFrame, wp: Waypoint) -> tuple[float, float]:
    x, y = frame.to_xy(wp.lat_deg, wp.lon_deg)
    return float(x), float(y)


def _spot_geometry(spot_id: str, entry: tuple[float, float], checkpoint: tuple[float, float],
                   width_m: float) -> SpotGeometry:
    ex, ey = entry
    cx, cy = checkpoint
    heading = math.atan2(cy - ey, cx - ex)
    c, s = math.cos(heading), math.sin(heading)
    half = 0.5 * width_m
    nx, ny = -s * half, c * half
    poly = Polygon([(ex + nx, ey + ny), (ex - nx, ey - ny), (cx - nx, cy - ny), (cx + nx, cy + ny)])
    return SpotGeometry(spot_id, entry, checkpoint, heading, width_m, poly)


def _port_heading(perimeter: Polygon, point: tuple[float, float], lane_xy: tuple[float, float] | None,
                  inward: bool) -> float:
    """Heading through a port: along the lane connection when it crosses the perimeter the right
    way, else along the perimeter's normal at the point."""
    ring = np.asarray(perimeter.exterior.coords)[:-1]
    k = int(np.argmin(np.hypot(ring[:, 0] - point[0], ring[:, 1] - point[1])))
    prev_pt, next_pt = ring[k - 1], ring[(k + 1) % len(ring)]
    tangent = next_pt - prev_pt
    normal = np.array([-tangent[1], tangent[0]])
    probe = np.asarray(point) + 0.5 * normal / (np.linalg.norm(normal) + 1e-12)
    if not perimeter.contains(shapely.Point(probe)):
        normal = -normal
    if not inward:
        normal = -normal
    normal = normal / (np.linalg.norm(normal) + 1e-12)
    if lane_xy is not None:
        vec = (np.asarray(point) - np.asarray(lane_xy)) if inward else (np.asarray(lane_xy) - np.asarray(point))
        norm = float(np.linalg.norm(vec))
        if norm > 1e-6 and float(np.dot(vec / norm, normal)) > 0.5:
            return math.atan2(vec[1], vec[0])
    return math.atan2(normal[1], normal[0])


def build_zone_map(rndf: Rndf, zone_id: int) -> ZoneMap:
    """The zone ``zone_id`` of an RNDF as a planning problem; raises :class:`UnknownZoneError`."""
    if zone_id not in rndf.zones:
        known = ", ".join(str(z) for z in sorted(rndf.zones)) or "none"
        raise UnknownZoneError(f"the RNDF has no zone {zone_id} (zones: {known})")
    zone = rndf.zones[zone_id]
    frame = rndf.local_frame()
    if len(zone.perimeter.points) < 3:
        raise PlanningInputError(f"zone {zone_id} has an empty perimeter ({len(zone.perimeter.points)} points)")
    ring = [_xy(frame, p) for p in zone.perimeter.points]
    perimeter = polygon_from_points(ring, f"perimeter of zone {zone_id}")
    spots: dict[str, SpotGeometry] = {}
    for spot in zone.spots.values():
        if len(spot.waypoints) < 2:
            continue
        sid = format_id(spot.id)
        width = spot.width_m or DEFAULT_SPOT_WIDTH_M
        spots[sid] = _spot_geometry(sid, _xy(frame, spot.waypoints[0]), _xy(frame, spot.waypoints[1]), width)
    entries = []
    for ex in rndf.exits:
        if ex.entry_id[0] == zone_id and ex.entry_id[1] == 0 and ex.entry_id in rndf.waypoints:
            pt = _xy(frame, rndf.waypoints[ex.entry_id])
            lane = _xy(frame, rndf.waypoints[ex.exit_id]) if ex.exit_id in rndf.waypoints else None
            entries.append(ZonePort(format_id(ex.entry_id), pt, _port_heading(perimeter, pt, lane, True),
                                    format_id(ex.exit_id)))
    exits = []
    for ex in zone.perimeter.exits:
        if ex.exit_id in rndf.waypoints:
            pt = _xy(frame, rndf.waypoints[ex.exit_id])
            lane = _xy(frame, rndf.waypoints[ex.entry_id]) if ex.entry_id in rndf.waypoints else None
            exits.append(ZonePort(format_id(ex.exit_id), pt, _port_heading(perimeter, pt, lane, False),
                                  format_id(ex.entry_id)))
    return ZoneMap(zone_id, perimeter, spots, tuple(entries), tuple(exits))


def port_pose(port: ZonePort, checker: FootprintChecker, vehicle: VehicleParams, entering: bool,
              max_inset_m: float = 15.0, step_m: float = 0.25) -> Pose2D | None:
    """The first collision-free rear-axle pose just inside the zone at a port.

    For an entry the car has just crossed the perimeter (its rear bumper inside); for an exit it
    is about to cross (its front bumper inside). ``None`` when no free pose is found within
    ``max_inset_m``.
    """
    c, s = math.cos(port.heading_rad), math.sin(port.heading_rad)
    if entering:
        base = vehicle.rear_overhang_m
        sign = 1.0
    else:
        base = vehicle.rear_axle_to_front_m
        sign = -1.0
    insets = base + np.arange(0.0, max_inset_m, step_m)
    xs = port.xy_m[0] + sign * insets * c
    ys = port.xy_m[1] + sign * insets * s
    poses = np.column_stack([xs, ys, np.full(xs.shape, port.heading_rad)])
    free = checker.free(poses)
    hits = np.flatnonzero(free)
    if hits.size == 0:
        return None
    i = int(hits[0])
    return Pose2D(float(xs[i]), float(ys[i]), port.heading_rad)
