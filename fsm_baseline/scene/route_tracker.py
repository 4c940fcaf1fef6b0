"""Where the ego is along its route, and what lies ahead on it.

The tracker keeps the index of the route edge the ego is on and searches only a short window
around it each cycle (the route is long, the car moves a few metres per cycle), so locating the
ego costs O(window), not O(route). ``ahead`` returns the route ahead as one polyline with the
events the states branch on (stop lines, intersections, checkpoints, lane changes, U-turns, zones).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from annieway_gym.routing import Route
from annieway_gym.types import Maneuver, Pose2D
from annieway_gym.world.geometry import FloatArray, cumulative_length, project_on_polyline, wrap_angle
from annieway_gym.world.road_graph import EdgeKind, RoadGraph

GOAL_RUNOUT_M = 8.0  # straight extension past the route's end, so the car can stop over the goal


class EventKind(enum.Enum):
    STOP_LINE = "stop_line"
    INTERSECTION = "intersection"  # entry into an intersection connector
    CHECKPOINT = "checkpoint"
    LANE_CHANGE = "lane_change"
    UTURN = "uturn"
    ZONE = "zone"  # entry into a zone
    GOAL = "goal"


@dataclass(frozen=True, slots=True)
class RouteEvent:
    """Something ahead on the route, ``distance_m`` along it from the ego's front bumper."""

    kind: EventKind
    distance_m: float
    route_index: int  # index into ``Route.edges`` of the edge it belongs to
    node: int  # the graph node where it happens
    maneuver: Maneuver | None = None
    checkpoint_position: int | None = None  # mission position for CHECKPOINT events


@dataclass(frozen=True, slots=True)
class RouteProgress:
    """The ego's position on the route this cycle."""

    route_index: int
    station_m: float  # along the current route edge
    distance_m: float  # lateral distance from the route (for off-track detection)
    heading_error_rad: float
    travelled_m: float  # route length from the start to here (monotone progress measure)


@dataclass(slots=True)
class RouteAhead:
    """The route ahead as one polyline starting at the edge the ego is on."""

    first_index: int
    polyline: FloatArray
    stations: FloatArray  # arc length at each polyline vertex
    vertex_route_index: np.ndarray  # route index of the edge each vertex belongs to
    ego_station_m: float  # station of the ego's projection on ``polyline``
    events: list[RouteEvent] = field(default_factory=list)

    def next(self, kind: EventKind) -> RouteEvent | None:
        return next((e for e in self.events if e.kind is kind), None)

    @property
    def length_m(self) -> float:
        return float(self.stations[-1]) if len(self.stations) else 0.0


class RouteTracker:
    """Tracks the ego along a route (see the module docstring)."""

    def __init__(self, graph: RoadGraph, route: Route, window_back: int = 2, window_ahead: int = 12) -> None:
        self.graph = graph
        self.route = route
        self.index = 0
        self.window_back = window_back
        self.window_ahead = window_ahead
        self._cum = np.concatenate([[0.0], np.cumsum([graph.edges[e].length_m for e in route.edges])])
        # stop lines at intersection entries; a lane that runs straight on from one crosses the intersection
        self.entry_intersection = {n: inter.index for inter in graph.intersections for n in inter.stop_entries}

    @property
    def length_m(self) -> float:
        return float(self._cum[-1])

    def locate(self, pose: Pose2D, global_search: bool = False) -> RouteProgress:
        """Find the route edge the ego is on, searching forward of the last one first."""
        edges = self.route.edges
        if not edges:
            return RouteProgress(0, 0.0, 0.0, 0.0, 0.0)
        lo = 0 if global_search else max(self.index - self.window_back, 0)
        hi = len(edges) if global_search else min(self.index + self.window_ahead, len(edges))
        best: tuple[float, int, float, float] | None = None
        for i in range(lo, hi):
            edge = self.graph.edges[edges[i]]
            dist, station, heading, _ = project_on_polyline(edge.polyline, pose.x_m, pose.y_m)
            err = abs(wrap_angle(pose.yaw_rad - heading))
            # prefer the earliest good match ahead of the last index (routes revisit places)
            score = dist + 2.0 * err + (0.2 if i < self.index else 0.0) + 0.01 * (i - self.index)
            if best is None or score < best[0]:
                best = (score, i, station, dist)
        if best is None:
            best = (0.0, self.index, 0.0, 0.0)
        _, i, station, dist = best
        edge = self.graph.edges[edges[i]]
        _, _, heading, _ = project_on_polyline(edge.polyline, pose.x_m, pose.y_m)
        # at the end of an edge, hand over to the next one
        if station >= edge.length_m - 1e-3 and i + 1 < len(edges):
            i, station = i + 1, 0.0
        self.index = i
        return RouteProgress(i, station, dist, wrap_angle(pose.yaw_rad - heading), float(self._cum[i] + station))

    def rebase(self, route: Route) -> None:
        """Follow a new route (after a reroute) from its start."""
        self.route = route
        self.index = 0
        self._cum = np.concatenate([[0.0], np.cumsum([self.graph.edges[e].length_m for e in route.edges])])

    def continue_from(self, route_index: int) -> None:
        """Go on from route edge ``route_index`` (a zone, K-turn or recovery manoeuvre ended there)."""
        self.index = max(0, min(int(route_index), len(self.route.edges) - 1))

    def ahead(self, progress: RouteProgress, horizon_m: float, front_offset_m: float = 0.0) -> RouteAhead:
        """The route from the current edge for ``horizon_m`` beyond the ego, with its events."""
        g, edges = self.graph, self.route.edges
        parts: list[FloatArray] = []
        owners: list[np.ndarray] = []
        length = -progress.station_m
        i = progress.route_index
        while i < len(edges) and (length < horizon_m or not parts):
            line = g.edges[edges[i]].polyline
            part = line if not parts else line[1:]
            parts.append(part)
            owners.append(np.full(len(part), i))
            length += g.edges[edges[i]].length_m
            i += 1
        polyline = np.vstack(parts)
        if i >= len(edges) and len(polyline) >= 2:  # the route ends: run on straight for the final stop
            d = polyline[-1] - polyline[-2]
            d = d / max(float(np.hypot(*d)), 1e-9)
            extra = polyline[-1] + d * np.arange(1.0, GOAL_RUNOUT_M + 1.0)[:, None]
            polyline = np.vstack([polyline, extra])
            owners.append(np.full(len(extra), len(edges) - 1))
        stations = cumulative_length(polyline)
        ahead = RouteAhead(progress.route_index, polyline, stations, np.concatenate(owners), progress.station_m)
        ahead.events = self._events(progress, i, front_offset_m)
        return ahead

    def _events(self, progress: RouteProgress, end_index: int, front_offset_m: float) -> list[RouteEvent]:
        g, route = self.graph, self.route
        events: list[RouteEvent] = []
        dist = -progress.station_m - front_offset_m
        cp_positions = {p: k for k, p in enumerate(route.checkpoint_edge_index)}
        for i in range(progress.route_index, end_index):
            edge = g.edges[route.edges[i]]
            maneuver = route.maneuvers[i][1]
            start = dist
            dist += edge.length_m
            if edge.kind is EdgeKind.VIRTUAL or (edge.kind is EdgeKind.LANE and edge.src in self.entry_intersection):
                events.append(RouteEvent(EventKind.INTERSECTION, start, i, edge.src, maneuver))
            elif edge.kind is EdgeKind.LANE_CHANGE:
                events.append(RouteEvent(EventKind.LANE_CHANGE, start, i, edge.src, maneuver))
            elif edge.kind is EdgeKind.UTURN:
                events.append(RouteEvent(EventKind.UTURN, start, i, edge.src, maneuver))
            elif edge.kind is EdgeKind.ZONE and maneuver is Maneuver.ENTER_ZONE:
                events.append(RouteEvent(EventKind.ZONE, start, i, edge.src, maneuver))
            if g.nodes[edge.dst].is_stop and edge.kind in (EdgeKind.LANE, EdgeKind.LANE_CHANGE):
                events.append(RouteEvent(EventKind.STOP_LINE, dist, i, edge.dst, maneuver))
            if i in cp_positions:
                events.append(RouteEvent(EventKind.CHECKPOINT, dist, i, edge.dst,
                                         checkpoint_position=cp_positions[i]))
        if end_index >= len(route.edges) and route.edges:
            events.append(RouteEvent(EventKind.GOAL, dist, len(route.edges) - 1, g.edges[route.edges[-1]].dst))
        events.sort(key=lambda e: e.distance_m)
        return events


def heading_at(ahead: RouteAhead, station_m: float) -> float:
    """Heading of the route polyline at a station."""
    s = ahead.stations
    i = int(np.clip(np.searchsorted(s, station_m, side="right") - 1, 0, len(s) - 2))
    d = ahead.polyline[i + 1] - ahead.polyline[i]
    return math.atan2(float(d[1]), float(d[0]))
