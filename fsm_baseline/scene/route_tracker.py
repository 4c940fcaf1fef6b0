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
from fsm_baseline.scene import projection_kernels as K

GOAL_RUNOUT_M = 8.0  # straight extension past the route's end, so the car can stop over the goal
JUMP_SLACK_M = 20.0  # route length the car may cover between two locates without a penalty
JUMP_COST_PER_M = 0.05  # score (metres of lateral distance) per metre of route skipped beyond that
NEAR_BOX_M = 1.0  # edges whose bounding box is this near the ego are projected first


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
        self._segments: _RouteSegments | None = None
        self._ahead_cache: dict[tuple[int, int], tuple[FloatArray, FloatArray, np.ndarray]] = {}
        self._events_cache: dict[tuple[int, int], list[tuple[float, list[_EdgeEvent]]]] = {}
        self._cache_route: Route | None = None
        self._travelled_m = 0.0  # route station of the last located pose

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
        best: tuple[float, int, float, float, float] | None = None
        for i, dist, station, heading in self._candidates(lo, hi, pose):
            score = self._score(i, dist, station, heading, pose)
            if best is None or score < best[0]:
                best = (score, i, station, dist, heading)
        if best is None:
            i = self.index
            edge = self.graph.edges[edges[i]]
            station, dist, (_, _, heading, _) = 0.0, 0.0, project_on_polyline(edge.polyline, pose.x_m, pose.y_m)
        else:
            _, i, station, dist, heading = best
            edge = self.graph.edges[edges[i]]
        # at the end of an edge, hand over to the next one
        if station >= edge.length_m - 1e-3 and i + 1 < len(edges):
            i, station = i + 1, 0.0
        self.index = i
        self._travelled_m = float(self._cum[i] + station)
        return RouteProgress(i, station, dist, wrap_angle(pose.yaw_rad - heading), self._travelled_m)

    def _candidates(self, lo: int, hi: int, pose: Pose2D) -> list[tuple[int, float, float, float]]:
        """``(i, distance, station, heading)`` of the pose projected on the route edges ``i`` in
        ``lo..hi-1`` that may score best, in route order.

        A score is at least the edge's distance (the other terms are not negative), which is at
        least the distance to the edge's bounding box; so the edges near the pose are projected
        first, and an edge whose box is farther than the best of their scores cannot win and is
        not projected (the route is long and a window holds hundreds of segments, measured in
        bench_planner). Every edge projected gives what projecting the whole window gives.
        """
        if hi <= lo:
            return []
        if self._segments is None or self._segments.route is not self.route:
            self._segments = _RouteSegments(self.graph, self.route)
        rs = self._segments
        x, y = pose.x_m, pose.y_m
        if any(rs.single[lo:hi]) or not (math.isfinite(x) and math.isfinite(y)):
            return [(i, *r) for i, r in zip(range(lo, hi), self._project(lo, hi, pose), strict=True)]
        box_m = rs.box_distances(lo, hi, x, y)
        near = [lo + k for k, d in enumerate(box_m) if d <= NEAR_BOX_M] or [lo + box_m.index(min(box_m))]
        first, last = near[0], near[-1] + 1
        out = [(i, *r) for i, r in zip(range(first, last), self._project(first, last, pose), strict=True)]
        bound = min(self._score(i, d, st, h, pose) for i, d, st, h in out) + 1e-6
        before = [lo + k for k, d in enumerate(box_m[:first - lo]) if d <= bound]
        after = [last + k for k, d in enumerate(box_m[last - lo:]) if d <= bound]
        if before:
            out = [(i, *r) for i, r in zip(range(before[0], first), self._project(before[0], first, pose),
                                           strict=True)] + out
        if after:
            out += [(i, *r) for i, r in zip(range(last, after[-1] + 1), self._project(last, after[-1] + 1, pose),
                                            strict=True)]
        return out

    def _score(self, i: int, dist: float, station: float, heading: float, pose: Pose2D) -> float:
        """How well route edge ``i`` matches the pose (lower is better; see :meth:`locate`)."""
        err = abs(wrap_angle(pose.yaw_rad - heading))
        # prefer the earliest good match ahead of the last index (routes revisit places); a match
        # further along the route than the car can have driven since the last cycle is a later
        # visit of the same place (a loop back onto this lane), not where the car is
        skip = float(self._cum[i]) + station - self._travelled_m - JUMP_SLACK_M
        return dist + 2.0 * err + (0.2 if i < self.index else 0.0) + 0.01 * (i - self.index) \
            + (JUMP_COST_PER_M * skip if skip > 0.0 else 0.0)

    def _project(self, lo: int, hi: int, pose: Pose2D) -> list[tuple[float, float, float]]:
        """``project_on_polyline`` of the pose onto route edges ``lo..hi-1``: (distance, station, heading).

        One compiled scan of the edges' segments (:func:`fsm_baseline.scene.projection_kernels.project_on_edges`),
        with the arithmetic of ``project_on_polyline`` and its choice among equally near segments (the first).
        """
        assert self._segments is not None
        rs = self._segments
        if any(rs.single[lo:hi]):
            out = []
            for i in range(lo, hi):
                dist, station, heading, _ = project_on_polyline(self.graph.edges[self.route.edges[i]].polyline,
                                                                pose.x_m, pose.y_m)
                out.append((dist, station, heading))
            return out
        out = K.project_on_edges(rs.table, rs.offsets, lo, hi, pose.x_m, pose.y_m).tolist()
        return list(zip(*out, strict=True))

    def rebase(self, route: Route) -> None:
        """Follow a new route (after a reroute) from its start."""
        self.route = route
        self.index = 0
        self._travelled_m = 0.0
        self._cum = np.concatenate([[0.0], np.cumsum([self.graph.edges[e].length_m for e in route.edges])])
        self._segments = None  # the caches follow the route (also one changed in place and passed again)
        self._ahead_cache.clear()
        self._events_cache.clear()

    def continue_from(self, route_index: int) -> None:
        """Go on from route edge ``route_index`` (a zone, K-turn or recovery manoeuvre ended there)."""
        self.index = max(0, min(int(route_index), len(self.route.edges) - 1))
        self._travelled_m = float(self._cum[self.index])

    def ahead(self, progress: RouteProgress, horizon_m: float, front_offset_m: float = 0.0) -> RouteAhead:
        """The route from the current edge for ``horizon_m`` beyond the ego, with its events."""
        g, edges = self.graph, self.route.edges
        length = -progress.station_m
        i = progress.route_index
        while i < len(edges) and (length < horizon_m or i == progress.route_index):
            length += g.edges[edges[i]].length_m
            i += 1
        polyline, stations, owners = self._ahead_arrays(progress.route_index, i)
        ahead = RouteAhead(progress.route_index, polyline, stations, owners, progress.station_m)
        ahead.events = self._events(progress, i, front_offset_m)
        return ahead

    def _ahead_arrays(self, first: int, end: int) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """Polyline, stations and owners of route edges ``first..end-1`` (read-only, cached).

        The car stays on one edge for many cycles, so the route ahead is rebuilt only when it
        reaches a new edge or the horizon takes in another one.
        """
        if self._cache_route is not self.route:
            self._ahead_cache.clear()
            self._events_cache.clear()
            self._cache_route = self.route
        cached = self._ahead_cache.get((first, end))
        if cached is not None:
            return cached
        g, edges = self.graph, self.route.edges
        parts: list[FloatArray] = []
        owners: list[np.ndarray] = []
        for i in range(first, end):
            line = g.edges[edges[i]].polyline
            part = line if not parts else line[1:]
            parts.append(part)
            owners.append(np.full(len(part), i))
        polyline = np.vstack(parts)
        if end >= len(edges) and len(polyline) >= 2:  # the route ends: run on straight for the final stop
            d = polyline[-1] - polyline[-2]
            d = d / max(float(np.hypot(*d)), 1e-9)
            extra = polyline[-1] + d * np.arange(1.0, GOAL_RUNOUT_M + 1.0)[:, None]
            polyline = np.vstack([polyline, extra])
            owners.append(np.full(len(extra), len(edges) - 1))
        stations = cumulative_length(polyline)
        owner = np.concatenate(owners)
        for arr in (polyline, stations, owner):
            arr.flags.writeable = False
        if len(self._ahead_cache) > 64:
            self._ahead_cache.clear()
        self._ahead_cache[(first, end)] = (polyline, stations, owner)
        return polyline, stations, owner

    def _events(self, progress: RouteProgress, end_index: int, front_offset_m: float) -> list[RouteEvent]:
        """The events on route edges ``progress.route_index..end_index-1`` (and the goal), nearest first.

        What happens on each edge is kept with the route-ahead arrays (it is the same while the car
        is on the same edges); the distances are summed edge by edge every cycle.
        """
        route = self.route
        events: list[RouteEvent] = []
        dist = -progress.station_m - front_offset_m
        for length_m, on_edge in self._edge_events(progress.route_index, end_index):
            start = dist
            dist += length_m
            for kind, at_end, i, node, maneuver, position in on_edge:
                events.append(RouteEvent(kind, dist if at_end else start, i, node, maneuver, position))
        if end_index >= len(route.edges) and route.edges:
            events.append(RouteEvent(EventKind.GOAL, dist, len(route.edges) - 1, self.graph.edges[route.edges[-1]].dst))
        events.sort(key=_distance)
        return events

    def _edge_events(self, first: int, end: int) -> list[tuple[float, list[_EdgeEvent]]]:
        """Per route edge ``first..end-1``: its length and its events (kept while the route stays)."""
        if self._cache_route is not self.route:
            self._ahead_cache.clear()
            self._events_cache.clear()
            self._cache_route = self.route
        cached = self._events_cache.get((first, end))
        if cached is not None:
            return cached
        g, route = self.graph, self.route
        cp_positions = {p: k for k, p in enumerate(route.checkpoint_edge_index)}
        out: list[tuple[float, list[_EdgeEvent]]] = []
        for i in range(first, end):
            edge = g.edges[route.edges[i]]
            maneuver = route.maneuvers[i][1]
            on_edge: list[_EdgeEvent] = []
            if edge.kind is EdgeKind.VIRTUAL or (edge.kind is EdgeKind.LANE and edge.src in self.entry_intersection):
                on_edge.append((EventKind.INTERSECTION, False, i, edge.src, maneuver, None))
            elif edge.kind is EdgeKind.LANE_CHANGE:
                on_edge.append((EventKind.LANE_CHANGE, False, i, edge.src, maneuver, None))
            elif edge.kind is EdgeKind.UTURN:
                on_edge.append((EventKind.UTURN, False, i, edge.src, maneuver, None))
            elif edge.kind is EdgeKind.ZONE and maneuver is Maneuver.ENTER_ZONE:
                on_edge.append((EventKind.ZONE, False, i, edge.src, maneuver, None))
            if g.nodes[edge.dst].is_stop and edge.kind in (EdgeKind.LANE, EdgeKind.LANE_CHANGE):
                on_edge.append((EventKind.STOP_LINE, True, i, edge.dst, maneuver, None))
            if i in cp_positions:
                on_edge.append((EventKind.CHECKPOINT, True, i, edge.dst, None, cp_positions[i]))
            out.append((edge.length_m, on_edge))
        if len(self._events_cache) > 64:
            self._events_cache.clear()
        self._events_cache[(first, end)] = out
        return out


_EdgeEvent = tuple[EventKind, bool, int, int, "Maneuver | None", "int | None"]  # kind, at the edge's end, ...


def _distance(event: RouteEvent) -> float:
    return event.distance_m


class _RouteSegments:
    """The segments of every route edge in one array, edge ``i``'s from ``offsets[i]`` on."""

    def __init__(self, graph: RoadGraph, route: Route) -> None:
        self.route = route
        lines = [graph.edges[e].polyline for e in route.edges]
        self.single = [len(line) < 2 for line in lines]
        counts = [max(len(line) - 1, 0) for line in lines]
        self.offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        multi = [line for line in lines if len(line) >= 2]
        self.a = np.vstack([line[:-1] for line in multi]) if multi else np.zeros((0, 2))
        self.seg = np.vstack([line[1:] - line[:-1] for line in multi]) if multi else np.zeros((0, 2))
        self.seg_len2 = np.maximum(self.seg[:, 0] * self.seg[:, 0] + self.seg[:, 1] * self.seg[:, 1], 1e-12)
        self.cum0 = np.concatenate([cumulative_length(line)[:-1] for line in multi]) if multi else np.zeros(0)
        self.offsets_list: list[int] = self.offsets.tolist()
        self.table = np.empty((6, len(self.seg)))  # rows of projection_kernels' route segment table
        self.table[K.AX], self.table[K.AY] = self.a[:, 0], self.a[:, 1]
        self.table[K.SX], self.table[K.SY] = self.seg[:, 0], self.seg[:, 1]
        self.table[K.LEN2], self.table[K.ROUTE_STATION] = self.seg_len2, self.cum0
        self.boxes = _boxes(lines)

    def box_distances(self, lo: int, hi: int, x_m: float, y_m: float) -> list[float]:
        """Distances from a point to the bounding boxes of route edges ``lo..hi-1``, each no more
        than the distance to the edge itself (rounded down)."""
        out = []
        for lo_x, lo_y, hi_x, hi_y in self.boxes[lo:hi]:
            dx = lo_x - x_m if x_m < lo_x else (x_m - hi_x if x_m > hi_x else 0.0)
            dy = lo_y - y_m if y_m < lo_y else (y_m - hi_y if y_m > hi_y else 0.0)
            out.append(math.sqrt(dx * dx + dy * dy) * (1.0 - 1e-9))
        return out


def _boxes(lines: list[FloatArray]) -> list[tuple[float, float, float, float]]:
    """``(min x, min y, max x, max y)`` of each polyline: two reductions over all of them at once."""
    if not lines or any(len(line) == 0 for line in lines):
        return [(*line.min(axis=0).tolist(), *line.max(axis=0).tolist()) if len(line) else
                (math.inf, math.inf, -math.inf, -math.inf) for line in lines]
    starts = np.cumsum([0] + [len(line) for line in lines[:-1]])
    points = np.vstack(lines)
    lo, hi = np.minimum.reduceat(points, starts, axis=0).tolist(), np.maximum.reduceat(points, starts, axis=0).tolist()
    return [(x0, y0, x1, y1) for (x0, y0), (x1, y1) in zip(lo, hi, strict=True)]


def heading_at(ahead: RouteAhead, station_m: float) -> float:
    """Heading of the route polyline at a station."""
    s = ahead.stations
    i = int(np.clip(np.searchsorted(s, station_m, side="right") - 1, 0, len(s) - 2))
    d = ahead.polyline[i + 1] - ahead.polyline[i]
    return math.atan2(float(d[1]), float(d[0]))
