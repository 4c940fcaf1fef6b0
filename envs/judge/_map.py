"""What the judge needs from the road graph, precomputed once per episode so frames stay cheap.

* :class:`LaneTracker` finds the lane edge a point is on by looking at the edge it was on last
  time, its successors, predecessors, neighbours and the route window; the graph's global
  ``nearest_edges`` is asked only when that local search fails, and at most every
  ``lane_search_interval_s``.
* Stop lines and checkpoints are tables of (position, heading, half width), tested as gates in a
  single vectorised step.
* The drivable area is the lanes (a point within half the lane width of a lane centre line), plus
  zones, spots and intersection boxes as prepared shapely polygons.
* A corridor is the ego's lane ahead as one polyline (the route's next edges, otherwise the lane's
  own continuation), cached per edge; objects are projected on it to find the lead vehicle.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPoint, Point, Polygon

from annieway_gym.routing import Route
from annieway_gym.types import Mission
from annieway_gym.world.road_graph import Annotation, EdgeKind, NodeKind, RoadGraph
from envs.judge._geometry import FloatArray, Polyline, PolylineBundle, wrap
from envs.judge.params import JudgeParams

TRACK_KINDS = (EdgeKind.LANE, EdgeKind.VIRTUAL, EdgeKind.UTURN)
DEFAULT_HALF_WIDTH_M = 1.83
CORRIDOR_AHEAD_M = 130.0
_SHARED_BUNDLES_MAX = 4096  # a graph's bundle cache is emptied when it holds this many
_SHARED_ROUTES_MAX = 256  # a graph's corridor cache is emptied when it holds this many routes
_AREA_CELL_M = 2.0  # the grid of :meth:`MapIndex.in_areas_xy` (a power of two, so cell indices are exact)
_AREA_CELL_INV_M = 0.5
_AREA_CELL_MARGIN_M = 1e-3  # a cell is classified with this margin around it, far above any rounding
_AREA_CELLS_MAX = 200_000  # a tolerance's cell cache is emptied when it holds this many
_CELL_OUTSIDE, _CELL_INSIDE, _CELL_MIXED = 0, 1, 2


class _GraphCaches:
    """What a :class:`MapIndex` derives from the graph alone (centre lines, bundles, lane-tracking
    candidates), shared by every episode on the same graph object: an env keeps its graph across
    resets, and each episode's judge would otherwise build the same bundles again."""

    __slots__ = ("area_cells", "areas", "bundles", "candidates", "corridors", "graph_ref", "lines")

    def __init__(self, graph: RoadGraph) -> None:
        self.graph_ref = weakref.ref(graph)
        # drivable tolerance -> (the union of areas, the zone polygons), see ``MapIndex._build_areas``
        self.areas: dict[float, tuple[Any, dict[int, Polygon]]] = {}
        # drivable tolerance -> grid cell -> whether the united areas hold it, see ``MapIndex.in_areas_xy``
        self.area_cells: dict[float, dict[tuple[int, int], int]] = {}
        self.lines: dict[int, Polyline] = {}
        self.bundles: dict[tuple[int, ...], tuple[PolylineBundle, FloatArray]] = {}
        self.candidates: dict[int, tuple[int, ...]] = {}
        # the route's edges (None without a route) -> (edge, route index or -1) -> corridor, see ``MapIndex.corridor``
        self.corridors: dict[tuple[int, ...] | None, dict[tuple[int, int], Corridor]] = {}


_GRAPH_CACHES: dict[int, _GraphCaches] = {}  # id(graph) -> caches (graphs compare by value, so no hashing)


def _caches_of(graph: RoadGraph) -> _GraphCaches:
    key = id(graph)
    caches = _GRAPH_CACHES.get(key)
    if caches is None or caches.graph_ref() is not graph:
        caches = _GRAPH_CACHES[key] = _GraphCaches(graph)

        def _drop(_ref: Any, key: int = key, caches: _GraphCaches = caches) -> None:
            if _GRAPH_CACHES.get(key) is caches:
                del _GRAPH_CACHES[key]

        weakref.finalize(graph, _drop, None)
    return caches


@dataclass(frozen=True, slots=True)
class LaneFix:
    """Where a point is on a lane edge: station, signed offset (left positive), lane heading there."""

    edge: int
    station_m: float
    offset_m: float
    heading_rad: float
    half_width_m: float
    heading_error_rad: float


@dataclass(frozen=True, slots=True)
class Corridor:
    """A lane ahead as one polyline; ``start_edge`` is the edge it begins on (station 0 = that edge's start)."""

    line: Polyline
    start_edge: int
    half_width_m: float
    #: (x, y, squared radius) of the discs around the line's 10 m pieces, see ``core._lead_candidates`` (filled there)
    lead_pieces: list[tuple[float, float, float]] = field(default_factory=list, compare=False, repr=False)
    #: per level p, the bounding boxes (x min, x max, y min, y max) of ``2**p`` consecutive lead pieces' discs
    lead_boxes: list[list[tuple[float, float, float, float]]] = field(default_factory=list, compare=False, repr=False)


class MapIndex:
    """Precomputed tables and caches over one road graph, mission and route."""

    def __init__(self, graph: RoadGraph, mission: Mission, route: Route | None, params: JudgeParams) -> None:
        self.graph = graph
        self.mission = mission
        self.route = route
        self.p = params
        shared = _caches_of(graph)
        self._lines: dict[int, Polyline] = shared.lines
        # a corridor is made of the graph and the route's edges alone: episodes on the same graph and route
        # (an env's resets) share them, each would otherwise build the same polylines again
        route_key = None if route is None else tuple(route.edges)
        corridors = shared.corridors.get(route_key)
        if corridors is None:
            if len(shared.corridors) >= _SHARED_ROUTES_MAX:
                shared.corridors.clear()
            corridors = shared.corridors[route_key] = {}
        self._corridors: dict[tuple[int, int], Corridor] = corridors
        self._candidates: dict[int, tuple[int, ...]] = shared.candidates
        self._bundles: dict[tuple[int, ...], tuple[PolylineBundle, FloatArray]] = shared.bundles
        self.route_pos: dict[int, list[int]] = {}
        if route is not None:
            for i, e in enumerate(route.edges):
                self.route_pos.setdefault(e, []).append(i)
        self.last_point: tuple[float, float] | None = None  # the point of the last ``fix_on``
        self.last_projection: dict[int, tuple[float, float]] = {}  # edge -> (station, offset) of that point
        self._build_stop_table()
        self._build_areas()
        self.merge_edges = self._merge_edges()

    # --- edges --------------------------------------------------------------------------------
    def line(self, edge: int) -> Polyline:
        line = self._lines.get(edge)
        if line is None:
            line = self._lines[edge] = Polyline(self.graph.edges[edge].polyline)
        return line

    def bundle(self, edges: tuple[int, ...]) -> tuple[PolylineBundle, FloatArray]:
        """The edges' centre lines stacked for one-pass projection, with their half widths (cached)."""
        cached = self._bundles.get(edges)
        if cached is None:
            if len(self._bundles) >= _SHARED_BUNDLES_MAX:
                self._bundles.clear()
            cached = (PolylineBundle([self.line(e) for e in edges]), np.array([self.half_width(e) for e in edges]))
            self._bundles[edges] = cached
        return cached

    def half_width(self, edge: int) -> float:
        w = self.graph.edges[edge].width_m
        return w / 2.0 if w > 0 else DEFAULT_HALF_WIDTH_M

    def speed_limit(self, edge: int) -> float | None:
        """The edge's MDF limit, or its area's limit in the mission when the graph has none applied."""
        e = self.graph.edges[edge]
        if e.max_speed_mps is not None:
            return e.max_speed_mps
        lim = self.mission.speed_limits.get(e.area_id)
        return lim.max_mps if lim is not None else None

    def zone_limit(self, zone_id: int) -> float | None:
        lim = self.mission.speed_limits.get(zone_id)
        return lim.max_mps if lim is not None else None

    # --- lane tracking ------------------------------------------------------------------------
    def candidates(self, edge: int) -> tuple[int, ...]:
        """Edges the ego can be on one frame after being on ``edge``."""
        cached = self._candidates.get(edge)
        if cached is not None:
            return cached
        g = self.graph
        e = g.edges[edge]
        cands = {edge}
        for n in (e.src, e.dst):
            cands.update(g.out_edges[n])
            cands.update(g.in_edges[n])
        for nb in (e.left_neighbour, e.right_neighbour, *e.oncoming):
            if nb is not None:
                cands.add(nb)
                nbe = g.edges[nb]
                cands.update(g.out_edges[nbe.dst])
                cands.update(g.in_edges[nbe.src])
        result = tuple(sorted(c for c in cands if g.edges[c].kind in TRACK_KINDS))
        self._candidates[edge] = result
        return result

    def fix_on(self, edges: tuple[int, ...] | list[int], x_m: float, y_m: float, yaw_rad: float,
               prefer: set[int] | None = None, margin_m: float = 0.0) -> LaneFix | None:
        """The best edge containing the point (|offset| <= half width + margin), by offset and heading."""
        best: tuple[float, LaneFix] | None = None
        edges = tuple(edges)
        if not edges:
            return None
        bundle, half_widths = self.bundle(edges)
        s, o, h = bundle.project_point(x_m, y_m)
        # each polyline's projection depends on that polyline alone (see ``PolylineBundle``): kept per edge
        # for this point, for the route progress that projects the same point on some of the same edges
        self.last_point = (x_m, y_m)
        self.last_projection = dict(zip(edges, zip(s, o, strict=True), strict=True))
        # ``wrap`` on Python floats: ``%`` on floats is numpy's ``remainder`` (``fmod``, the same sign fix)
        errs = [abs((yaw_rad - hd + math.pi) % (2.0 * math.pi) - math.pi) for hd in h]
        for e, station, offset, heading, length, hw, err in zip(edges, s, o, h, bundle.length_m.tolist(),
                                                               half_widths.tolist(), errs, strict=True):
            if station < -0.5 or station > length + 0.5:
                continue
            if abs(offset) > hw + margin_m:
                continue
            score = abs(offset) + 5.0 * err - (2.0 if prefer and e in prefer else 0.0)
            if best is None or score < best[0]:
                best = (score, LaneFix(e, min(max(station, 0.0), length), offset, heading, hw, err))
        return best[1] if best else None

    def global_fix(self, x_m: float, y_m: float, yaw_rad: float, radius_m: float) -> LaneFix | None:
        from annieway_gym.types import Pose2D

        matches = self.graph.nearest_edges(Pose2D(x_m, y_m, yaw_rad), radius_m)
        return self.fix_on([m.edge for m in matches], x_m, y_m, yaw_rad)

    def route_window(self, index: int, ahead: int = 6) -> list[int]:
        if self.route is None:
            return []
        lo = max(index - 1, 0)
        return self.route.edges[lo:index + ahead]

    # --- corridor -------------------------------------------------------------------------------
    def _next_edge(self, edge: int, route_index: int | None) -> tuple[int | None, int | None]:
        g = self.graph
        if self.route is not None and route_index is not None:
            j = route_index + 1
            while j < len(self.route.edges):
                nxt = self.route.edges[j]
                kind = g.edges[nxt].kind
                if g.edges[nxt].src == g.edges[edge].dst and kind in TRACK_KINDS:
                    return nxt, j
                if kind is EdgeKind.LANE_CHANGE:
                    break  # the lane ahead is this lane's own continuation
                break
        outs = [o for o in g.out_edges[g.edges[edge].dst] if g.edges[o].kind in TRACK_KINDS]
        if not outs:
            return None, None
        same_lane = [o for o in outs if g.edges[o].lane_id is not None and g.edges[o].lane_id == g.edges[edge].lane_id]
        pick = same_lane[0] if same_lane else min(outs, key=lambda o: (abs(g.edges[o].turn_angle_rad), o))
        return pick, None

    def corridor(self, edge: int, route_index: int | None) -> Corridor:
        """The lane ahead from the start of ``edge``, following the route where it goes on in this lane."""
        key = (edge, -1 if route_index is None else route_index)
        cached = self._corridors.get(key)
        if cached is not None:
            return cached
        parts = [self.graph.edges[edge].polyline]
        total = self.graph.edges[edge].length_m
        cur, idx = edge, route_index
        seen = {edge}
        while total < CORRIDOR_AHEAD_M:
            nxt, idx = self._next_edge(cur, idx)
            if nxt is None or nxt in seen:
                break
            seen.add(nxt)
            parts.append(self.graph.edges[nxt].polyline[1:])
            total += self.graph.edges[nxt].length_m
            cur = nxt
        pts = np.vstack([p for p in parts if len(p)])
        corridor = Corridor(Polyline(pts), edge, self.half_width(edge))
        self._corridors[key] = corridor
        return corridor

    # --- stop lines -----------------------------------------------------------------------------
    def _node_half_width(self, node: int) -> float:
        g = self.graph
        for e in g.in_edges[node] + g.out_edges[node]:
            if g.edges[e].kind in (EdgeKind.LANE, EdgeKind.SPOT):
                return self.half_width(e)
        if g.nodes[node].kind is NodeKind.SPOT:
            for zone in g.zones.values():
                for n, (a, b) in zone.spots.items():
                    if node in (a, b):
                        return zone.spot_width_m[n] / 2.0
        return DEFAULT_HALF_WIDTH_M

    def _build_stop_table(self) -> None:
        g = self.graph
        stops = [n.index for n in g.nodes if n.is_stop]
        self.stop_nodes = np.array(stops, dtype=np.int64)
        self.stop_xy = np.array([[g.nodes[n].x_m, g.nodes[n].y_m] for n in stops], dtype=float).reshape(-1, 2)
        self.stop_heading = np.array([g.nodes[n].heading_rad for n in stops], dtype=float)
        self.stop_hw = np.array([self._node_half_width(n) for n in stops], dtype=float)
        inter = {}
        for it in g.intersections:
            for n in it.stop_entries:
                inter[n] = it.index
        self.stop_intersection = np.array([inter.get(n, -1) for n in stops], dtype=np.int64)
        #: intersections where precedence among stop lines applies (two or more stop entries)
        self.precedence_intersections = {it.index for it in g.intersections if len(it.stop_entries) >= 2}
        self.stop_precedence = np.array([inter.get(n, -1) in self.precedence_intersections for n in stops],
                                        dtype=bool)
        # the same table as Python floats for :meth:`stop_gate_point` (the cosines are numpy's, as in
        # :meth:`stop_gate`; the gate's lateral bound is the same sum)
        self._stop_rows: list[tuple[float, float, float, float, float, float]] = list(zip(
            self.stop_xy[:, 0].tolist(), self.stop_xy[:, 1].tolist(), self.stop_heading.tolist(),
            np.cos(self.stop_heading).tolist(), np.sin(self.stop_heading).tolist(),
            (self.stop_hw + self.p.stop_gate_lateral_margin_m).tolist(), strict=True))
        self.stop_intersection_l: list[int] = self.stop_intersection.tolist()
        #: (row, x, y) of the stop lines where precedence applies, in row order
        self.precedence_stops: list[tuple[int, float, float]] = [
            (row, x, y) for row, (x, y, prec) in enumerate(zip(self.stop_xy[:, 0].tolist(), self.stop_xy[:, 1].tolist(),
                                                                self.stop_precedence.tolist(), strict=True)) if prec]
        self.stop_nodes_l: list[int] = self.stop_nodes.tolist()

    def stop_gate(self, fx: FloatArray, fy: FloatArray, yaw: FloatArray,
                  rows: np.ndarray | None = None) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """Front points (M,) against stop lines (S,): along distance past the line, lateral, gate ok (M, S).

        The gate: within half a lane width (plus margin) of the stop node across the lane, and heading
        within the checkpoint tolerance of the lane direction.
        """
        xy = self.stop_xy if rows is None else self.stop_xy[rows]
        hd = self.stop_heading if rows is None else self.stop_heading[rows]
        hw = self.stop_hw if rows is None else self.stop_hw[rows]
        c, s = np.cos(hd)[None], np.sin(hd)[None]
        dx = fx[:, None] - xy[None, :, 0]
        dy = fy[:, None] - xy[None, :, 1]
        along = dx * c + dy * s
        lateral = -dx * s + dy * c
        ok = (np.abs(lateral) <= hw[None] + self.p.stop_gate_lateral_margin_m) & \
             (np.abs(wrap(yaw[:, None] - hd[None])) <= self.p.checkpoint_heading_tol_rad)
        return along, lateral, ok

    def stop_gate_point(self, fx: float, fy: float, yaw: float, row: int) -> tuple[float, bool]:
        """:meth:`stop_gate` of one front point against one stop line: (along, gate ok).

        The same IEEE operations as the array form, on Python floats (``%`` on floats is numpy's
        ``remainder``: both are ``fmod`` with the same sign correction), for the judge's per-frame
        checks of one point against a few stop lines, where numpy's per-call cost is all the work.
        """
        x, y, hd, c, s, bound = self._stop_rows[row]
        dx, dy = fx - x, fy - y
        along = dx * c + dy * s
        lateral = -dx * s + dy * c
        ok = abs(lateral) <= bound and \
            abs((yaw - hd + math.pi) % (2.0 * math.pi) - math.pi) <= self.p.checkpoint_heading_tol_rad
        return along, ok

    # --- drivable area --------------------------------------------------------------------------
    def _build_areas(self) -> None:
        """The drivable areas besides lanes (zones, spots, intersection boxes, zone connections), united, and the
        zone polygons: from the graph and the tolerance alone, so built once per graph and tolerance (the
        union costs more than many frames) and shared read-only by every episode's index."""
        shared = _caches_of(self.graph).areas
        key = float(self.p.drivable_tolerance_m)
        cached = shared.get(key)
        if cached is None:
            cached = shared[key] = self._union_areas()
        self.area, self.zone_polys = cached
        self._area_cells = shared_cells = _caches_of(self.graph).area_cells.setdefault(key, {})
        if len(shared_cells) >= _AREA_CELLS_MAX:
            shared_cells.clear()

    def _union_areas(self) -> tuple[Any, dict[int, Polygon]]:
        g = self.graph
        tol = self.p.drivable_tolerance_m
        polys: list[Polygon] = []
        zone_polys: dict[int, Polygon] = {}
        for zone in g.zones.values():
            if len(zone.perimeter_xy_m) >= 3:
                poly = Polygon(zone.perimeter_xy_m).buffer(0)
                zone_polys[zone.zone_id] = poly
                polys.append(poly)
            for n, (a, b) in zone.spots.items():
                pa, pb = np.array(g.nodes[a].xy), np.array(g.nodes[b].xy)
                d = pb - pa
                length = float(np.hypot(*d))
                if length < 1e-6:
                    continue
                u = d / length
                v = np.array([-u[1], u[0]]) * zone.spot_width_m[n] / 2.0
                polys.append(Polygon([pa + v, pb + u * 2.0 + v, pb + u * 2.0 - v, pa - v]))
        for it in g.intersections:
            pts = [g.nodes[n].xy for n in it.entry_nodes + it.exit_nodes]
            if pts:
                polys.append(MultiPoint(pts).convex_hull.buffer(DEFAULT_HALF_WIDTH_M))
        for zone in g.zones.values():  # the abstract zone connections start and end on the perimeter
            for n in zone.entry_nodes + zone.exit_nodes:
                polys.append(Point(g.nodes[n].xy).buffer(2 * DEFAULT_HALF_WIDTH_M))
        lane_nodes = {n.index for n in g.nodes if n.kind is NodeKind.LANE}
        for e in g.edges:  # the way from a lane to a zone's perimeter point and back out is road too
            if e.kind is EdgeKind.ZONE and {e.src, e.dst} & lane_nodes:
                polys.append(LineString(e.polyline).buffer(2 * DEFAULT_HALF_WIDTH_M))
        area = shapely.union_all([p.buffer(tol) for p in polys]) if polys else None
        if area is not None:
            shapely.prepare(area)
        for poly in zone_polys.values():
            shapely.prepare(poly)
        return area, zone_polys

    def in_areas(self, xs: FloatArray, ys: FloatArray) -> np.ndarray:
        if self.area is None:
            return np.zeros(len(xs), dtype=bool)
        return np.asarray(shapely.contains_xy(self.area, xs, ys))

    def in_areas_xy(self, xs: list[float], ys: list[float]) -> list[bool]:
        """:meth:`in_areas` of a few points: from a grid of cells, each classified once per graph and tolerance
        as surely outside or surely inside the united areas where it is (a margin of ``_AREA_CELL_MARGIN_M`` around
        the cell apart from, or inside, them: every point of the cell gets that answer from ``contains_xy``);
        ``contains_xy`` itself for points in cells the areas' boundary passes through."""
        if self.area is None:
            return [False] * len(xs)
        cells = self._area_cells
        out = []
        rest = []
        for k, (x, y) in enumerate(zip(xs, ys, strict=True)):
            if not (math.isfinite(x) and math.isfinite(y)):
                rest.append(k)
                out.append(False)
                continue
            key = (math.floor(x * _AREA_CELL_INV_M), math.floor(y * _AREA_CELL_INV_M))  # a power of two: exact
            state = cells.get(key)
            if state is None:
                state = cells[key] = self._classify_cell(key)
            if state == _CELL_MIXED:
                rest.append(k)
            out.append(state == _CELL_INSIDE)
        if rest:
            found = shapely.contains_xy(self.area, [xs[k] for k in rest], [ys[k] for k in rest]).tolist()
            for k, inside in zip(rest, found, strict=True):
                out[k] = inside
        return out

    def _classify_cell(self, key: tuple[int, int]) -> int:
        lo_x, lo_y = key[0] * _AREA_CELL_M - _AREA_CELL_MARGIN_M, key[1] * _AREA_CELL_M - _AREA_CELL_MARGIN_M
        hi_x = (key[0] + 1) * _AREA_CELL_M + _AREA_CELL_MARGIN_M
        hi_y = (key[1] + 1) * _AREA_CELL_M + _AREA_CELL_MARGIN_M
        cell = shapely.box(lo_x, lo_y, hi_x, hi_y)
        if not shapely.intersects(self.area, cell):
            return _CELL_OUTSIDE
        if shapely.contains_properly(self.area, cell):
            return _CELL_INSIDE
        return _CELL_MIXED

    def zone_of(self, x_m: float, y_m: float) -> int | None:
        for zid, poly in self.zone_polys.items():
            if shapely.contains_xy(poly, x_m, y_m):
                return zid
        return None

    def lane_excess(self, edges: tuple[int, ...] | list[int], xs: FloatArray, ys: FloatArray) -> FloatArray:
        """For points (M,): how far outside the nearest of ``edges`` they are (<= 0 inside a lane)."""
        edges = tuple(edges)
        if not edges:
            return np.full(len(xs), np.inf)
        bundle, half_widths = self.bundle(edges)
        s, o, _ = bundle.project(xs, ys)  # (M, G)
        inside_span = (s >= -0.5) & (s <= bundle.length_m[None] + 0.5)
        excess = np.where(inside_span, np.abs(o) - half_widths[None], np.inf)
        return np.asarray(excess.min(axis=1))

    # --- merges ---------------------------------------------------------------------------------
    def _merge_edges(self) -> set[int]:
        """Virtual lanes from a stop line that cross or join a priority lane: the ego merges into traffic."""
        g = self.graph
        result = set()
        for it in g.intersections:
            if not it.priority_entries:
                continue
            for e in it.virtual_edges:
                if not g.nodes[g.edges[e].src].is_stop:
                    continue
                if any(g.edges[c].annotations & Annotation.PRIORITY_LANE for c in it.conflicts.get(e, ())):
                    result.add(e)
        return result


def spot_geometry(graph: RoadGraph) -> dict[int, tuple[int, int, float]]:
    """Spot checkpoint node -> (wp1 node, wp2 node, half width)."""
    out = {}
    for zone in graph.zones.values():
        for n, (a, b) in zone.spots.items():
            out[b] = (a, b, zone.spot_width_m[n] / 2.0)
    return out


def heading_between(graph: RoadGraph, a: int, b: int) -> float:
    na, nb = graph.nodes[a], graph.nodes[b]
    return math.atan2(nb.y_m - na.y_m, nb.x_m - na.x_m)
