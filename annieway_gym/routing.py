"""The mission planner: A* over the road graph through the MDF's checkpoints in order (paper §III).

The optimum is the shortest expected travel time: each edge costs its length over its speed
(the MDF limit, or a default where the MDF leaves it undefined) plus an expected delay for stop
lines, turns, lane changes, U-turns and parking. The heuristic is the straight-line distance
over the highest speed on the map, which never overestimates (every edge is at least as long as
its chord and every delay is >= 0), so A* returns optimal legs.

The search is our own rather than ``networkx.astar_path`` because the planner reroutes inside its
100 ms cycle: flat adjacency lists of (node, cost, edge) tuples and an inlined heuristic make it faster
on the same graph and weights (``benchmarks/bench_routing.py`` measures both in one run).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from annieway_gym.types import Maneuver, Mission, Pose2D
from annieway_gym.world.road_graph import Edge, EdgeKind, NodeKind, RoadGraph

MPH = 0.44704


class RouteError(ValueError):
    """A mission that cannot be routed: names the checkpoint and why."""


@dataclass(frozen=True, slots=True)
class RoutingParams:
    """Speeds and expected delays (seconds) of the travel-time cost."""

    default_lane_speed_mps: float = 20 * MPH  # where the MDF gives no limit
    default_zone_speed_mps: float = 10 * MPH
    turn_speed_mps: float = 10 * MPH  # through a turn at an intersection
    stop_delay_s: float = 6.0  # braking, the stop itself, precedence at a stop line
    left_turn_delay_s: float = 4.0  # yielding to oncoming traffic
    right_turn_delay_s: float = 1.5
    straight_delay_s: float = 1.0
    lane_change_delay_s: float = 3.0
    uturn_delay_s: float = 30.0  # a K-turn: stop, three-point turn
    zone_delay_s: float = 5.0  # entering/exiting a zone, manoeuvring
    park_delay_s: float = 10.0  # pulling in, the stop, reversing out
    turn_threshold_rad: float = math.radians(30.0)
    start_search_radius_m: float = 30.0


@dataclass(slots=True)
class Route:
    """A routed mission: edges in driving order with their maneuvers."""

    edges: list[int]
    checkpoints: list[int]
    checkpoint_edge_index: list[int]  # position in ``edges`` of the edge that reaches each checkpoint
    expected_time_s: float
    maneuvers: list[tuple[int, Maneuver]]
    start_edge: int | None = None
    start_station_m: float = 0.0
    leg_times_s: list[float] = field(default_factory=list)

    def to_json(self, graph: RoadGraph) -> dict[str, object]:
        """The ``annieway route --json`` object."""
        return {
            "checkpoints": list(self.checkpoints),
            "edges": [graph.edge_name(e) for e in self.edges],
            "expected_time_s": round(self.expected_time_s, 3),
            "maneuvers": [{"edge": graph.edge_name(e), "maneuver": m.value} for e, m in self.maneuvers],
        }


def maneuver_of(graph: RoadGraph, edge: Edge, params: RoutingParams | None = None) -> Maneuver:
    """The high-level maneuver of driving along ``edge``."""
    p = params or RoutingParams()
    src, dst = graph.nodes[edge.src], graph.nodes[edge.dst]
    if edge.kind is EdgeKind.LANE:
        return Maneuver.FOLLOW_LANE
    if edge.kind is EdgeKind.LANE_CHANGE:
        dx, dy = dst.x_m - src.x_m, dst.y_m - src.y_m
        left = math.cos(src.heading_rad) * dy - math.sin(src.heading_rad) * dx > 0
        return Maneuver.LANE_CHANGE_LEFT if left else Maneuver.LANE_CHANGE_RIGHT
    if edge.kind is EdgeKind.VIRTUAL:
        if edge.turn_angle_rad > p.turn_threshold_rad:
            return Maneuver.TURN_LEFT
        if edge.turn_angle_rad < -p.turn_threshold_rad:
            return Maneuver.TURN_RIGHT
        return Maneuver.STRAIGHT
    if edge.kind is EdgeKind.UTURN:
        return Maneuver.U_TURN
    if edge.kind is EdgeKind.SPOT:
        return Maneuver.PARK if dst.waypoint_id[2] == 2 else Maneuver.LEAVE_SPOT
    # zone connections
    if src.kind is NodeKind.LANE:
        return Maneuver.ENTER_ZONE
    if dst.kind is NodeKind.SPOT:
        return Maneuver.PARK
    return Maneuver.EXIT_ZONE


def edge_costs(graph: RoadGraph, params: RoutingParams | None = None) -> list[float]:
    """Expected travel time of every edge (seconds), blocked edges included."""
    p = params or RoutingParams()
    costs = []
    for edge in graph.edges:
        zone_like = edge.kind in (EdgeKind.ZONE, EdgeKind.SPOT)
        speed = edge.max_speed_mps or (p.default_zone_speed_mps if zone_like else p.default_lane_speed_mps)
        delay = 0.0
        if edge.kind is EdgeKind.VIRTUAL:
            speed = min(speed, p.turn_speed_mps) if abs(edge.turn_angle_rad) > p.turn_threshold_rad else speed
            m = maneuver_of(graph, edge, p)
            delay = {Maneuver.TURN_LEFT: p.left_turn_delay_s, Maneuver.TURN_RIGHT: p.right_turn_delay_s}.get(
                m, p.straight_delay_s)
        elif edge.kind is EdgeKind.LANE_CHANGE:
            delay = p.lane_change_delay_s
        elif edge.kind is EdgeKind.UTURN:
            delay = p.uturn_delay_s
        elif edge.kind is EdgeKind.SPOT:
            delay = p.park_delay_s / 2.0
        elif edge.kind is EdgeKind.ZONE:
            delay = p.zone_delay_s
        if graph.nodes[edge.dst].is_stop and edge.kind in (EdgeKind.LANE, EdgeKind.LANE_CHANGE):
            delay += p.stop_delay_s
        costs.append(edge.length_m / speed + delay)
    return costs


class MissionPlanner:
    """Routes missions on one road graph; reroutes around edges marked blocked.

    Costs and the adjacency are computed once; call :meth:`refresh` after changing speed limits.
    Blocked edges are read from the graph (``graph.mark_blocked``) at every search.
    """

    def __init__(self, graph: RoadGraph, params: RoutingParams | None = None) -> None:
        self.graph = graph
        self.params = params or RoutingParams()
        self.refresh()

    def refresh(self) -> None:
        g = self.graph
        self.costs = edge_costs(g, self.params)
        speeds = [e.length_m / c for e, c in zip(g.edges, self.costs, strict=True) if c > 0]
        self.max_speed_mps = max(speeds, default=1.0)
        self._xs = [n.x_m for n in g.nodes]
        self._ys = [n.y_m for n in g.nodes]
        self._adjacency: list[list[tuple[int, float, int]]] = [
            [(g.edges[e].dst, self.costs[e], e) for e in out] for out in g.out_edges]
        self._contract()

    def _contract(self) -> None:
        """Contract lane chains into super-edges between junction nodes.

        Most nodes lie inside a lane with one edge in and one out; the search only needs the
        junctions (branching or merging nodes and checkpoints). Each super-edge keeps the
        original edges so a path expands back exactly; costs add up, so optima are unchanged.
        """
        g = self.graph
        n = len(g.nodes)
        key = [len(g.out_edges[i]) != 1 or len(g.in_edges[i]) != 1 or g.nodes[i].checkpoint_id is not None
               for i in range(n)]
        self._key = key
        self._chains: list[tuple[int, float, tuple[int, ...]]] = []  # (end node, cost, edges)
        self._chain_of_edge = [-1] * len(g.edges)
        self._next_key: list[int] = list(range(n))  # for a chain node: the chain it lies on
        adjacency: list[list[tuple[int, float, int]]] = [[] for _ in range(n)]
        for u in range(n):
            if not key[u]:
                continue
            for first in g.out_edges[u]:
                edges, cost, v = [first], self.costs[first], g.edges[first].dst
                while not key[v] and v != u:
                    e = g.out_edges[v][0]
                    edges.append(e)
                    cost += self.costs[e]
                    v = g.edges[e].dst
                chain = len(self._chains)
                self._chains.append((v, cost, tuple(edges)))
                for e in edges:
                    self._chain_of_edge[e] = chain
                adjacency[u].append((v, cost, chain))
        self._super_adjacency = adjacency

    # --- search -------------------------------------------------------------------------------
    def heuristic(self, node: int, target: int) -> float:
        """Admissible lower bound of the travel time from ``node`` to ``target`` (seconds)."""
        return math.hypot(self._xs[node] - self._xs[target], self._ys[node] - self._ys[target]) / self.max_speed_mps

    def shortest_path(self, source: int, target: int) -> tuple[float, list[int]] | None:
        """A* from node ``source`` to node ``target``: (cost, edge list) or None if unreachable.

        Searches the contracted graph when both ends are junctions or lie on a chain that
        leads to one (the usual case: checkpoints are junctions), else the full graph.
        """
        if source == target:
            return 0.0, []
        if not self._key[target]:
            return self._search(source, target, self._adjacency, None)
        prefix: list[int] = []
        prefix_cost = 0.0
        u = source
        g = self.graph
        while not self._key[u]:  # walk a chain start up to its junction
            e = g.out_edges[u][0]
            if e in g.blocked:
                return None
            prefix.append(e)
            prefix_cost += self.costs[e]
            u = g.edges[e].dst
            if u == target:
                return prefix_cost, prefix
            if u == source:
                return None
        blocked_chains = {self._chain_of_edge[e] for e in g.blocked}
        found = self._search(u, target, self._super_adjacency, blocked_chains)
        if found is None:
            return None
        cost, chains = found
        edges = prefix + [e for c in chains for e in self._chains[c][2]]
        return prefix_cost + cost, edges

    def _search(self, source: int, target: int, adjacency: list[list[tuple[int, float, int]]],
                blocked: set[int] | None) -> tuple[float, list[int]] | None:
        """Plain A* over ``adjacency`` lists of (node, cost, arc); returns the arcs of the path."""
        if source == target:
            return 0.0, []
        xs, ys, hypot = self._xs, self._ys, math.hypot
        tx, ty, inv_v = xs[target], ys[target], 1.0 / self.max_speed_mps
        if blocked is None:
            blocked = self.graph.blocked
        # With a consistent heuristic a node's first pop is final, so stale heap entries are
        # recognised by their cost (lazy deletion) instead of a closed set.
        best = {source: 0.0}
        came: dict[int, tuple[int, int]] = {}
        heap = [(hypot(xs[source] - tx, ys[source] - ty) * inv_v, 0.0, source)]
        push, pop, inf = heapq.heappush, heapq.heappop, math.inf
        while heap:
            _, g_u, u = pop(heap)
            if g_u > best[u]:
                continue
            if u == target:
                edges: list[int] = []
                while u != source:
                    u, e = came[u]
                    edges.append(e)
                edges.reverse()
                return g_u, edges
            for v, w, e in adjacency[u]:
                if blocked and e in blocked:
                    continue
                g_v = g_u + w
                if g_v < best.get(v, inf):
                    best[v] = g_v
                    came[v] = (u, e)
                    push(heap, (g_v + hypot(xs[v] - tx, ys[v] - ty) * inv_v, g_v, v))
        return None

    # --- missions -----------------------------------------------------------------------------
    def plan(self, mission: Mission, start_pose: Pose2D | None = None, first_checkpoint: int = 0) -> Route:
        """Route ``mission`` from ``start_pose`` through its checkpoints from index ``first_checkpoint``.

        Without a start pose the route starts at the first checkpoint (DARPA's start chute).
        The start edge is the first edge, in order of distance and heading from the pose, that is
        not blocked and from which the next checkpoint can be reached (paper §IV-C).
        """
        g = self.graph
        checkpoints = list(mission.checkpoints[first_checkpoint:])
        if not checkpoints:
            raise RouteError("the mission has no checkpoints left to visit")
        targets = []
        for k, cid in enumerate(checkpoints, start=first_checkpoint):
            if cid not in g.checkpoint_node:
                raise RouteError(f"checkpoint {cid} (mission position {k + 1}) is not in RNDF {g.rndf.name!r}")
            targets.append(g.checkpoint_node[cid])
        if start_pose is None:
            start_node, cost = targets[0], 0.0
            edges: list[int] = []
            start_edge, start_station = None, 0.0
            legs_from = 1
            leg_times = [0.0]
            cp_index = [-1]
        else:
            start_edge, start_station, cost, edges = self._start(start_pose, targets[0], checkpoints[0])
            start_node = targets[0]
            legs_from = 1
            leg_times = [cost]
            cp_index = [len(edges) - 1]
        node = start_node
        for k in range(legs_from, len(targets)):
            leg = self.shortest_path(node, targets[k])
            if leg is None:
                raise RouteError(f"checkpoint {checkpoints[k]} (mission position {first_checkpoint + k + 1}) is "
                                 f"unreachable from checkpoint {checkpoints[k - 1]}"
                                 + (f" ({len(g.blocked_edges)} edge(s) blocked)" if g.blocked_edges else ""))
            leg_cost, leg_edges = leg
            edges.extend(leg_edges)
            cost += leg_cost
            leg_times.append(leg_cost)
            cp_index.append(len(edges) - 1)
            node = targets[k]
        maneuvers = [(e, maneuver_of(g, g.edges[e], self.params)) for e in edges]
        return Route(edges=edges, checkpoints=checkpoints, checkpoint_edge_index=cp_index, expected_time_s=cost,
                     maneuvers=maneuvers, start_edge=start_edge, start_station_m=start_station,
                     leg_times_s=leg_times)

    def _start(self, pose: Pose2D, target: int, checkpoint: int) -> tuple[int, float, float, list[int]]:
        """Pick the start edge (paper §IV-C) and route from it to the first target."""
        g = self.graph
        matches = g.nearest_edges(pose, self.params.start_search_radius_m, include_blocked=False)
        if not matches:
            raise RouteError(f"no unblocked lane within {self.params.start_search_radius_m:.0f} m of the start pose "
                             f"({pose.x_m:.1f}, {pose.y_m:.1f})")
        for m in matches:
            edge = g.edges[m.edge]
            remaining = self.costs[m.edge] * max(0.0, 1.0 - m.station_m / edge.length_m)
            if edge.dst == target:
                return m.edge, m.station_m, remaining, [m.edge]
            leg = self.shortest_path(edge.dst, target)
            if leg is not None:
                return m.edge, m.station_m, remaining + leg[0], [m.edge, *leg[1]]
        raise RouteError(f"checkpoint {checkpoint} is unreachable from every lane near the start pose")

    def reroute(self, mission: Mission, pose: Pose2D, next_checkpoint: int,
                blocked_edges: Sequence[int] = ()) -> Route:
        """Mark ``blocked_edges`` blocked and route the rest of the mission from ``pose`` (Replan/Reroute)."""
        for e in blocked_edges:
            self.graph.mark_blocked(e)
        return self.plan(mission, pose, first_checkpoint=next_checkpoint)
