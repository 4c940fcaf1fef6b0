"""Builds the :class:`RoadGraph` from an :class:`Rndf`.

Lane centre lines are interpolated through their waypoints with scipy's modified Akima spline
(no overshoot on unevenly spaced waypoints); implied intersection lanes are cubic Hermite curves
between the exit and entry headings; zone connections are straight abstract edges. Crossings are
found with shapely's STRtree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import Akima1DInterpolator
from scipy.spatial import cKDTree
from shapely import LineString, STRtree

from annieway_gym.world.geometry import (
    FloatArray,
    cumulative_length,
    hermite_curve,
    polyline_length,
    project_on_polyline,
    wrap_angle,
)
from annieway_gym.world.rndf import FEET_TO_M, Exit, Lane, LaneId, Rndf, WaypointId
from annieway_gym.world.road_graph import (
    Annotation,
    Edge,
    EdgeKind,
    Intersection,
    Node,
    NodeKind,
    RoadGraph,
    ZoneArea,
    heading_of,
)

LANE_CHANGE_BOUNDARIES = (None, "broken_white")


@dataclass(frozen=True, slots=True)
class GraphParams:
    """Choices the RNDF leaves open, with units."""

    default_lane_width_m: float = 12 * FEET_TO_M  # the DARPA sample's usual lane width
    default_spot_width_m: float = 16 * FEET_TO_M
    zone_edge_width_m: float = 10.0
    sample_step_m: float = 1.0
    lane_change_length_m: float = 15.0  # AnnieWAY's lane-change trigger distance
    neighbour_distance_factor: float = 1.6  # lanes closer than this x mean width are adjacent
    oncoming_distance_factor: float = 3.0
    uturn_min_angle_rad: float = math.radians(120.0)
    intersection_join_m: float = 15.0  # connector end points closer than this belong to one intersection


def build_road_graph(rndf: Rndf, params: GraphParams | None = None) -> RoadGraph:
    """Build the road graph of ``rndf`` in its local frame (see the module docstring)."""
    return _Builder(rndf, params or GraphParams()).build()


class _Builder:
    def __init__(self, rndf: Rndf, params: GraphParams) -> None:
        self.rndf = rndf
        self.p = params
        self.frame = rndf.local_frame()
        self.nodes: list[Node] = []
        self.node_of: dict[WaypointId, int] = {}
        self.edges: list[Edge] = []
        self.lane_edges: dict[LaneId, list[int]] = {}
        self.lane_lines: dict[LaneId, FloatArray] = {}
        self.lane_width: dict[LaneId, float] = {}

    # ------------------------------------------------------------------------------------------
    def build(self) -> RoadGraph:
        self._make_nodes()
        for seg in self.rndf.segments.values():
            for lane in seg.lanes.values():
                self._lane(lane)
        self._exits()
        self._neighbours()
        self._dead_ends()
        self._lane_changes()
        self._crossings()
        intersections = self._intersections()
        zones = self._zones()
        self._node_headings()
        out_edges: list[list[int]] = [[] for _ in self.nodes]
        in_edges: list[list[int]] = [[] for _ in self.nodes]
        for e in self.edges:
            out_edges[e.src].append(e.index)
            in_edges[e.dst].append(e.index)
        checkpoint_node = {cid: self.node_of[wid] for cid, wid in self.rndf.checkpoints.items()}
        return RoadGraph(rndf=self.rndf, frame=self.frame, nodes=self.nodes, edges=self.edges,
                         intersections=intersections, zones=zones, node_of=self.node_of, out_edges=out_edges,
                         in_edges=in_edges, lane_edges=self.lane_edges, checkpoint_node=checkpoint_node,
                         sample_step_m=self.p.sample_step_m)

    def _add_edge(self, src: int, dst: int, kind: EdgeKind, polyline: FloatArray, width_m: float, area_id: int,
                  annotations: Annotation = Annotation.NONE, **attrs: object) -> Edge:
        edge = Edge(index=len(self.edges), src=src, dst=dst, kind=kind, polyline=polyline,
                    length_m=max(polyline_length(polyline), 1e-3), width_m=width_m, area_id=area_id,
                    annotations=annotations, **attrs)  # type: ignore[arg-type]
        self.edges.append(edge)
        return edge

    def _xy(self, node: int) -> FloatArray:
        n = self.nodes[node]
        return np.array([n.x_m, n.y_m])

    # --- nodes --------------------------------------------------------------------------------
    def _make_nodes(self) -> None:
        wps = list(self.rndf.waypoints.values())
        xs, ys = self.frame.to_xy([w.lat_deg for w in wps], [w.lon_deg for w in wps])
        stops = self.rndf.stops()
        checkpoint_at = {wid: cid for cid, wid in self.rndf.checkpoints.items()}
        for wp, x, y in zip(wps, np.atleast_1d(xs), np.atleast_1d(ys), strict=True):
            zone, lane, _ = wp.id
            if zone in self.rndf.zones:
                kind = NodeKind.PERIMETER if lane == 0 else NodeKind.SPOT
            else:
                kind = NodeKind.LANE
            self.node_of[wp.id] = len(self.nodes)
            self.nodes.append(Node(index=len(self.nodes), waypoint_id=wp.id, x_m=float(x), y_m=float(y), kind=kind,
                                   is_stop=wp.id in stops, checkpoint_id=checkpoint_at.get(wp.id)))
        for ex in self.rndf.exits:
            self.nodes[self.node_of[ex.exit_id]].is_exit = True
            self.nodes[self.node_of[ex.entry_id]].is_entry = True

    # --- lanes --------------------------------------------------------------------------------
    def _lane(self, lane: Lane) -> None:
        idx = [self.node_of[w.id] for w in lane.waypoints]
        pts = np.array([[self.nodes[i].x_m, self.nodes[i].y_m] for i in idx])
        width = lane.width_m or self.p.default_lane_width_m
        self.lane_width[lane.id] = width
        pieces = _spline_pieces(pts, self.p.sample_step_m)
        self.lane_edges[lane.id] = []
        for k, piece in enumerate(pieces):
            e = self._add_edge(idx[k], idx[k + 1], EdgeKind.LANE, piece, width, lane.id[0], lane_id=lane.id,
                               left_boundary=lane.left_boundary, right_boundary=lane.right_boundary)
            self.lane_edges[lane.id].append(e.index)
        self.lane_lines[lane.id] = (np.vstack([pieces[0]] + [p[1:] for p in pieces[1:]]) if pieces else pts)

    def _lane_heading(self, node: int, arriving: bool) -> float:
        """Heading of the lane at a lane node: leaving it, or arriving at it."""
        wid = self.nodes[node].waypoint_id
        edges = self.lane_edges.get((wid[0], wid[1]), [])
        if not edges:
            return 0.0
        for e in edges:
            edge = self.edges[e]
            if arriving and edge.dst == node:
                return heading_of(edge.polyline, at_end=True)
            if not arriving and edge.src == node:
                return heading_of(edge.polyline)
        # first node when arriving / last node when leaving: use the adjacent edge's direction
        edge = self.edges[edges[0]] if self.edges[edges[0]].src == node else self.edges[edges[-1]]
        return heading_of(edge.polyline, at_end=edge.dst == node)

    # --- exits --------------------------------------------------------------------------------
    def _exits(self) -> None:
        for ex in self.rndf.exits:
            self._exit(ex)

    def _exit(self, ex: Exit) -> None:
        src, dst = self.node_of[ex.exit_id], self.node_of[ex.entry_id]
        a, b = self.nodes[src], self.nodes[dst]
        p0, p1 = self._xy(src), self._xy(dst)
        if a.kind is not NodeKind.LANE or b.kind is not NodeKind.LANE:
            zone = a.waypoint_id[0] if a.kind is not NodeKind.LANE else b.waypoint_id[0]
            self._add_edge(src, dst, EdgeKind.ZONE, np.vstack([p0, p1]), self.p.zone_edge_width_m, zone,
                           Annotation.ZONE)
            return
        yaw0 = self._lane_heading(src, arriving=True)
        yaw1 = self._lane_heading(dst, arriving=False)
        turn = wrap_angle(yaw1 - yaw0)
        lane_edge = next((e for e in self.lane_edges.get(a.waypoint_id[:2], []) if self.edges[e].src == src
                          and self.edges[e].dst == dst), None)
        if lane_edge is not None:
            # An exit to the lane's own next waypoint (NQE lane 19): the lane crosses an intersection
            # there, so its edge is the intersection connector.
            self.edges[lane_edge].kind = EdgeKind.VIRTUAL
            self.edges[lane_edge].annotations |= Annotation.VIRTUAL
            return
        width = min(self.lane_width[(a.waypoint_id[0], a.waypoint_id[1])],
                    self.lane_width[(b.waypoint_id[0], b.waypoint_id[1])])
        if abs(turn) >= self.p.uturn_min_angle_rad and a.waypoint_id[0] == b.waypoint_id[0]:
            line = _uturn_curve(p0, yaw0, p1, self.p.sample_step_m)
            self._add_edge(src, dst, EdgeKind.UTURN, line, width, a.waypoint_id[0], Annotation.KTURN,
                           turn_angle_rad=turn)
            return
        line = hermite_curve(p0, yaw0, p1, yaw1, self.p.sample_step_m)
        self._add_edge(src, dst, EdgeKind.VIRTUAL, line, width, a.waypoint_id[0], Annotation.VIRTUAL,
                       turn_angle_rad=turn)

    # --- neighbours ---------------------------------------------------------------------------
    def _neighbours(self) -> None:
        for seg in self.rndf.segments.values():
            lanes = [ln.id for ln in seg.lanes.values() if self.lane_edges.get(ln.id)]
            if len(lanes) < 2:
                continue
            for lane_id in lanes:
                for e in self.lane_edges[lane_id]:
                    self._edge_neighbours(self.edges[e], [o for o in lanes if o != lane_id])

    def _edge_neighbours(self, edge: Edge, others: list[LaneId]) -> None:
        mid = edge.polyline[len(edge.polyline) // 2]
        yaw = heading_of(edge.polyline[max(len(edge.polyline) // 2 - 1, 0):len(edge.polyline) // 2 + 2])
        left: tuple[float, int] | None = None
        right: tuple[float, int] | None = None
        oncoming: list[tuple[float, int, bool]] = []
        for other in others:
            line = self.lane_lines[other]
            dist, station, heading, _ = project_on_polyline(line, float(mid[0]), float(mid[1]))
            width = 0.5 * (edge.width_m + self.lane_width[other])
            target = self._edge_at_station(other, station)
            closest = _point_at(line, station)
            side_left = math.cos(yaw) * (closest[1] - mid[1]) - math.sin(yaw) * (closest[0] - mid[0]) > 0
            cos = math.cos(wrap_angle(heading - yaw))
            if cos > 0.5 and dist <= self.p.neighbour_distance_factor * width:
                if side_left and (left is None or dist < left[0]):
                    left = (dist, target)
                if not side_left and (right is None or dist < right[0]):
                    right = (dist, target)
            elif cos < -0.5 and dist <= self.p.oncoming_distance_factor * width:
                oncoming.append((dist, target, side_left))
        edge.left_neighbour = left[1] if left else None
        edge.right_neighbour = right[1] if right else None
        oncoming.sort(key=lambda o: (not o[2], o[0]))
        edge.oncoming = tuple(o[1] for o in oncoming)
        if left and edge.left_boundary in LANE_CHANGE_BOUNDARIES and \
                self.edges[left[1]].right_boundary in LANE_CHANGE_BOUNDARIES:
            edge.can_change_left = True
        if right and edge.right_boundary in LANE_CHANGE_BOUNDARIES and \
                self.edges[right[1]].left_boundary in LANE_CHANGE_BOUNDARIES:
            edge.can_change_right = True
        if edge.can_change_left or edge.can_change_right:
            edge.annotations |= Annotation.LANE_CHANGE

    def _edge_at_station(self, lane_id: LaneId, station_m: float) -> int:
        total = 0.0
        edges = self.lane_edges[lane_id]
        for e in edges:
            total += self.edges[e].length_m
            if station_m <= total:
                return e
        return edges[-1]

    # --- dead ends ----------------------------------------------------------------------------
    def _dead_ends(self) -> None:
        """A lane ending with no exit gets a K-turn edge onto its oncoming lane, if it has one."""
        has_out = {e.src for e in self.edges}
        for lane_id, edges in self.lane_edges.items():
            last = self.edges[edges[-1]] if edges else None
            if last is None or last.dst in has_out or not last.oncoming:
                continue
            target_lane = self.edges[last.oncoming[0]].lane_id
            if target_lane is None:
                continue
            end = self._xy(last.dst)
            candidates = [self.edges[e].src for e in self.lane_edges[target_lane]]
            dst = min(candidates, key=lambda n: float(np.hypot(*(self._xy(n) - end))))
            line = _uturn_curve(end, heading_of(last.polyline, at_end=True), self._xy(dst), self.p.sample_step_m)
            self._add_edge(last.dst, dst, EdgeKind.UTURN, line, last.width_m, lane_id[0], Annotation.KTURN,
                           turn_angle_rad=math.pi)

    # --- lane changes -------------------------------------------------------------------------
    def _lane_changes(self) -> None:
        """Edges from a lane node to a node of the adjacent lane at least one change length ahead."""
        exit_nodes = {e.src for e in self.edges if e.kind in (EdgeKind.VIRTUAL, EdgeKind.UTURN)}
        for lane_id, edges in list(self.lane_edges.items()):
            for e in edges:
                edge = self.edges[e]
                for allowed, target in ((edge.can_change_left, edge.left_neighbour),
                                        (edge.can_change_right, edge.right_neighbour)):
                    if not allowed or target is None:
                        continue
                    dst = self._change_target(edge, target)
                    if dst is None or (dst in exit_nodes and self.nodes[dst].is_stop):
                        continue
                    line = np.vstack([self._xy(edge.src), self._xy(dst)])
                    self._add_edge(edge.src, dst, EdgeKind.LANE_CHANGE, line, edge.width_m, lane_id[0],
                                   Annotation.LANE_CHANGE, lane_id=lane_id)

    def _change_target(self, edge: Edge, target_edge: int) -> int | None:
        lane = self.edges[target_edge].lane_id
        if lane is None:
            return None
        line = self.lane_lines[lane]
        start = self._xy(edge.src)
        _, station, _, _ = project_on_polyline(line, float(start[0]), float(start[1]))
        s_nodes = cumulative_length_at_nodes(self, lane)
        for node, s in s_nodes:
            if s >= station + self.p.lane_change_length_m:
                return node
        return None

    # --- crossings ----------------------------------------------------------------------------
    def _crossings(self) -> None:
        connectors = [e for e in self.edges if e.kind in (EdgeKind.VIRTUAL, EdgeKind.UTURN)]
        if not connectors:
            return
        tree = STRtree([LineString(e.polyline) for e in connectors])
        for edge in self.edges:
            if edge.kind not in (EdgeKind.LANE, EdgeKind.VIRTUAL, EdgeKind.UTURN):
                continue
            hits = tree.query(LineString(edge.polyline), predicate="intersects")
            crossing = []
            for h in hits.tolist():
                other = connectors[h]
                if other.index == edge.index or other.src == edge.src:
                    continue  # itself, or diverging from the same exit point
                if edge.kind is EdgeKind.LANE and {other.src, other.dst} & {edge.src, edge.dst}:
                    continue  # a connector leaving or joining this lane edge, not crossing it
                crossing.append(other.index)
            edge.crossing = tuple(sorted(crossing))

    # --- intersections ------------------------------------------------------------------------
    def _intersections(self) -> list[Intersection]:
        result: list[Intersection] = []
        for members in self._connector_clusters():
            index = len(result)
            member_set = set(members)
            entries = tuple(sorted({self.edges[m].src for m in members}))
            exits = tuple(sorted({self.edges[m].dst for m in members}))
            prio = tuple(n for n in entries if not self.nodes[n].is_stop)
            pts = np.array([self._xy(n) for n in entries + exits])
            result.append(Intersection(
                index=index, virtual_edges=tuple(sorted(members)), entry_nodes=entries, exit_nodes=exits,
                stop_entries=tuple(n for n in entries if self.nodes[n].is_stop), priority_entries=prio,
                conflicts={m: tuple(c for c in self.edges[m].crossing if c in member_set) for m in members},
                centre_xy_m=(float(pts[:, 0].mean()), float(pts[:, 1].mean()))))
            for m in members:
                edge = self.edges[m]
                edge.intersection = index
                if not self.nodes[edge.src].is_stop:
                    edge.annotations |= Annotation.PRIORITY_LANE
            # lanes that run through the intersection or enter it without a stop line have priority
            for edge in self.edges:
                if edge.kind is not EdgeKind.LANE:
                    continue
                passes_through = bool(set(edge.crossing) & member_set)
                if passes_through:
                    edge.intersection = index
                if passes_through or edge.dst in prio:
                    edge.annotations |= Annotation.PRIORITY_LANE
        return result

    def _connector_clusters(self) -> list[list[int]]:
        """Group intersection connectors: crossing ones, and ones whose end points are close."""
        virtual = [e for e in self.edges if e.kind is EdgeKind.VIRTUAL]
        parent = {e.index: e.index for e in virtual}

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for e in virtual:
            for c in e.crossing:
                if c in parent:
                    parent[find(c)] = find(e.index)
        ends = [(e.index, n) for e in virtual for n in (e.src, e.dst)]
        if ends:
            tree = cKDTree(np.array([self._xy(n) for _, n in ends]))
            for i, j in tree.query_pairs(self.p.intersection_join_m):
                parent[find(ends[i][0])] = find(ends[j][0])
        clusters: dict[int, list[int]] = {}
        for e in virtual:
            clusters.setdefault(find(e.index), []).append(e.index)
        return sorted(clusters.values(), key=min)

    # --- zones --------------------------------------------------------------------------------
    def _zones(self) -> dict[int, ZoneArea]:
        zones = {}
        for zone in self.rndf.zones.values():
            perim = np.array([self._xy(self.node_of[p.id]) for p in zone.perimeter.points])
            entries = tuple(sorted({self.node_of[ex.entry_id] for ex in self.rndf.exits
                                    if ex.entry_id[0] == zone.id and ex.entry_id[1] == 0}))
            exits = tuple(sorted(self.node_of[ex.exit_id] for ex in zone.perimeter.exits))
            spots = {n: (self.node_of[s.waypoints[0].id], self.node_of[s.waypoints[1].id])
                     for n, s in zone.spots.items()}
            widths = {n: s.width_m or self.p.default_spot_width_m for n, s in zone.spots.items()}
            zones[zone.id] = ZoneArea(zone.id, perim, entries, exits, spots, widths)
            self._zone_edges(zones[zone.id])
        return zones

    def _zone_edges(self, zone: ZoneArea) -> None:
        w = self.p.zone_edge_width_m
        ann = Annotation.ZONE

        def link(a: int, b: int, kind: EdgeKind = EdgeKind.ZONE, width: float = w) -> None:
            if a != b:
                self._add_edge(a, b, kind, np.vstack([self._xy(a), self._xy(b)]), width, zone.zone_id, ann)

        spot_entries = [wp1 for wp1, _ in zone.spots.values()]
        for entry in zone.entry_nodes:
            for target in spot_entries + list(zone.exit_nodes):
                link(entry, target)
        for n, (wp1, wp2) in zone.spots.items():
            link(wp1, wp2, EdgeKind.SPOT, zone.spot_width_m[n])
            link(wp2, wp1, EdgeKind.SPOT, zone.spot_width_m[n])
            for target in [s for s in spot_entries if s != wp1] + list(zone.exit_nodes):
                link(wp1, target)

    # --- node headings ------------------------------------------------------------------------
    def _node_headings(self) -> None:
        for node in self.nodes:
            if node.kind is NodeKind.LANE:
                node.heading_rad = self._lane_heading(node.index, arriving=False)
        for zone in self.rndf.zones.values():
            for spot in zone.spots.values():
                a, b = (self.node_of[w.id] for w in spot.waypoints)
                yaw = math.atan2(self.nodes[b].y_m - self.nodes[a].y_m, self.nodes[b].x_m - self.nodes[a].x_m)
                self.nodes[a].heading_rad = self.nodes[b].heading_rad = yaw
        for edge in self.edges:
            if edge.kind is EdgeKind.ZONE and self.nodes[edge.src].kind is NodeKind.LANE:
                self.nodes[edge.dst].heading_rad = heading_of(edge.polyline)
            elif edge.kind is EdgeKind.ZONE and self.nodes[edge.dst].kind is NodeKind.LANE:
                self.nodes[edge.src].heading_rad = heading_of(edge.polyline)


def cumulative_length_at_nodes(builder: _Builder, lane_id: LaneId) -> list[tuple[int, float]]:
    """(node, station along the lane) for each node of a lane."""
    edges = builder.lane_edges[lane_id]
    out = [(builder.edges[edges[0]].src, 0.0)]
    s = 0.0
    for e in edges:
        s += builder.edges[e].length_m
        out.append((builder.edges[e].dst, s))
    return out


def _point_at(line: FloatArray, station_m: float) -> FloatArray:
    s = cumulative_length(line)
    return np.array([np.interp(station_m, s, line[:, 0]), np.interp(station_m, s, line[:, 1])])


def _spline_pieces(points: FloatArray, step_m: float) -> list[FloatArray]:
    """Split a smooth curve through ``points`` into one polyline per consecutive pair."""
    n = len(points)
    if n < 2:
        return []
    chord = np.hypot(*np.diff(points, axis=0).T)
    if n < 3 or np.any(chord < 1e-6):
        return [np.vstack([points[i], points[i + 1]]) for i in range(n - 1)]
    knots = np.concatenate([[0.0], np.cumsum(chord)])
    fx = Akima1DInterpolator(knots, points[:, 0], method="makima")
    fy = Akima1DInterpolator(knots, points[:, 1], method="makima")
    pieces = []
    for i in range(n - 1):
        m = max(math.ceil(chord[i] / step_m), 1)
        t = np.linspace(knots[i], knots[i + 1], m + 1)
        piece = np.column_stack([fx(t), fy(t)])
        piece[0], piece[-1] = points[i], points[i + 1]
        pieces.append(piece)
    return pieces


def _uturn_curve(p0: FloatArray, yaw0: float, p1: FloatArray, step_m: float) -> FloatArray:
    """A U-shaped connector: forward out of ``p0``, round, into ``p1`` heading back."""
    gap = float(np.hypot(*(p1 - p0)))
    reach = max(gap, 4.0)
    d = np.array([math.cos(yaw0), math.sin(yaw0)])
    mid = 0.5 * (p0 + p1) + d * reach * 0.75
    first = hermite_curve(p0, yaw0, mid, math.atan2(*(p1 - p0)[::-1]), step_m)
    second = hermite_curve(mid, math.atan2(*(p1 - p0)[::-1]), p1, yaw0 + math.pi, step_m)
    return np.vstack([first, second[1:]])
