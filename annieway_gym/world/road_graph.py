"""The road graph: the paper's world model (§III).

A directed graph whose edges are lane segments and whose nodes are RNDF points in the local metric
frame. Edges carry their geometry, width, boundary types, speed limit and the paper's annotations
(``Virtual``, ``Zone``, ``LaneChange``, ``KTurn``, ``Blocked``, ``PriorityLane``), plus links to
their left/right neighbour lanes, oncoming lanes and crossing lanes, so that scene analysis can ask
"is there a left neighbour, an oncoming lane, which lanes cross this one" in O(1).

Build one with :func:`annieway_gym.world.graph_builder.build_road_graph` (or
:meth:`RoadGraph.from_files`); this module holds the data model and the queries.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from annieway_gym.types import Mission, Pose2D
from annieway_gym.world.geometry import LocalFrame, project_on_polyline, resample_polyline, wrap_angle
from annieway_gym.world.rndf import LaneId, Rndf, WaypointId, format_id

if TYPE_CHECKING:  # pragma: no cover
    import networkx as nx

FloatArray = npt.NDArray[np.float64]


class NodeKind(enum.Enum):
    LANE = "lane"
    PERIMETER = "perimeter"
    SPOT = "spot"


class EdgeKind(enum.Enum):
    """What an edge is structurally; the paper's flags are in :class:`Annotation`."""

    LANE = "lane"  # between consecutive waypoints of an RNDF lane
    LANE_CHANGE = "lane_change"  # from a lane to an adjacent same-direction lane
    VIRTUAL = "virtual"  # implied lane through an intersection, exit -> entry
    UTURN = "uturn"  # U-turn exit or dead-end turn onto the oncoming lane
    ZONE = "zone"  # abstract connection inside a zone, or into / out of it
    SPOT = "spot"  # into a parking spot (wp1 -> wp2) or out of it in reverse (wp2 -> wp1)


class Annotation(enum.Flag):
    """The paper's edge annotations."""

    NONE = 0
    VIRTUAL = enum.auto()
    ZONE = enum.auto()
    LANE_CHANGE = enum.auto()
    KTURN = enum.auto()
    BLOCKED = enum.auto()
    PRIORITY_LANE = enum.auto()


@dataclass(slots=True)
class Node:
    """An RNDF point in local metres with its attributes."""

    index: int
    waypoint_id: WaypointId
    x_m: float
    y_m: float
    kind: NodeKind
    heading_rad: float = 0.0
    is_stop: bool = False
    checkpoint_id: int | None = None
    is_exit: bool = False
    is_entry: bool = False

    @property
    def name(self) -> str:
        return format_id(self.waypoint_id)

    @property
    def xy(self) -> tuple[float, float]:
        return (self.x_m, self.y_m)


@dataclass(slots=True)
class Edge:
    """A lane segment (or an abstract connection) from node ``src`` to node ``dst``."""

    index: int
    src: int
    dst: int
    kind: EdgeKind
    polyline: FloatArray
    length_m: float
    width_m: float
    area_id: int  # the segment or zone the edge belongs to (speed limits are per area)
    annotations: Annotation = Annotation.NONE
    lane_id: LaneId | None = None
    left_boundary: str | None = None
    right_boundary: str | None = None
    min_speed_mps: float | None = None
    max_speed_mps: float | None = None
    left_neighbour: int | None = None
    right_neighbour: int | None = None
    oncoming: tuple[int, ...] = ()  # nearest first; the first is the left oncoming lane
    crossing: tuple[int, ...] = ()  # virtual edges whose geometry intersects this edge
    intersection: int | None = None
    can_change_left: bool = False  # a same-direction left neighbour exists and the boundary allows it
    can_change_right: bool = False
    turn_angle_rad: float = 0.0  # heading change from src to dst direction (left positive)

    @property
    def is_blocked(self) -> bool:
        return bool(self.annotations & Annotation.BLOCKED)

    @property
    def has_left_neighbour(self) -> bool:
        return self.left_neighbour is not None

    @property
    def has_right_neighbour(self) -> bool:
        return self.right_neighbour is not None

    @property
    def has_oncoming(self) -> bool:
        return bool(self.oncoming)


@dataclass(slots=True)
class Intersection:
    """An intersection: its virtual lanes, where they start (entries) and end (exits).

    ``stop_entries`` are entry nodes with a stop line (4-way stop when all entries have one);
    ``priority_entries`` have none. ``conflicts`` maps each virtual edge to those it crosses.
    """

    index: int
    virtual_edges: tuple[int, ...]
    entry_nodes: tuple[int, ...]
    exit_nodes: tuple[int, ...]
    stop_entries: tuple[int, ...]
    priority_entries: tuple[int, ...]
    conflicts: dict[int, tuple[int, ...]]
    centre_xy_m: tuple[float, float]

    @property
    def is_all_way_stop(self) -> bool:
        return not self.priority_entries


@dataclass(slots=True)
class ZoneArea:
    """A zone in local metres: perimeter polygon, entry/exit nodes, spots."""

    zone_id: int
    perimeter_xy_m: FloatArray
    entry_nodes: tuple[int, ...]
    exit_nodes: tuple[int, ...]
    spots: dict[int, tuple[int, int]]  # spot number -> (wp1 node, wp2 node)
    spot_width_m: dict[int, float]


@dataclass(frozen=True, slots=True)
class EdgeMatch:
    """An edge near a pose: how far, where along it, how well the heading agrees."""

    edge: int
    distance_m: float
    station_m: float
    heading_error_rad: float
    offset_m: float
    score: float


MATCHABLE_KINDS = frozenset({EdgeKind.LANE, EdgeKind.VIRTUAL})


@dataclass
class RoadGraph:
    """The directed road graph of an RNDF in a local metric frame (see the module docstring)."""

    rndf: Rndf
    frame: LocalFrame
    nodes: list[Node]
    edges: list[Edge]
    intersections: list[Intersection]
    zones: dict[int, ZoneArea]
    node_of: dict[WaypointId, int]
    out_edges: list[list[int]]
    in_edges: list[list[int]]
    lane_edges: dict[LaneId, list[int]]
    checkpoint_node: dict[int, int]
    sample_step_m: float = 1.0
    blocked: set[int] = field(default_factory=set)  # edges annotated Blocked (kept in step with the flags)
    _tree: cKDTree | None = field(default=None, repr=False)
    _tree_edge: npt.NDArray[np.int64] | None = field(default=None, repr=False)

    # --- construction shortcuts ---------------------------------------------------------------
    @classmethod
    def from_files(cls, rndf_path: str | Path, mdf_path: str | Path | None = None,
                   strict: bool = True) -> RoadGraph:
        """Read an RNDF (and optionally its MDF's speed limits) and build the graph."""
        from annieway_gym.world.graph_builder import build_road_graph
        from annieway_gym.world.mdf import read_mdf
        from annieway_gym.world.rndf import read_rndf

        rndf = read_rndf(rndf_path, strict=strict)
        graph = build_road_graph(rndf)
        if mdf_path is not None:
            graph.apply_speed_limits(read_mdf(mdf_path, rndf, strict=strict).to_mission())
        return graph

    # --- lookups ------------------------------------------------------------------------------
    def node(self, waypoint: WaypointId | str) -> Node:
        """The node of an RNDF point, by id tuple or by its ``"M.N.P"`` name."""
        if isinstance(waypoint, str):
            parts = waypoint.split(".")
            if len(parts) != 3 or not all(p.isdigit() for p in parts):
                raise KeyError(f"'{waypoint}' is not a waypoint id M.N.P")
            waypoint = (int(parts[0]), int(parts[1]), int(parts[2]))
        return self.nodes[self.node_of[waypoint]]

    def edge_between(self, src: WaypointId | str, dst: WaypointId | str) -> Edge:
        a, b = self.node(src).index, self.node(dst).index
        for e in self.out_edges[a]:
            if self.edges[e].dst == b:
                return self.edges[e]
        raise KeyError(f"no edge {self.nodes[a].name} -> {self.nodes[b].name}")

    def edge_name(self, edge: int) -> str:
        e = self.edges[edge]
        return f"{self.nodes[e.src].name}->{self.nodes[e.dst].name}"

    def edges_of_kind(self, *kinds: EdgeKind) -> list[Edge]:
        return [e for e in self.edges if e.kind in kinds]

    def lane_polyline(self, lane_id: LaneId) -> FloatArray:
        """The centre line of an RNDF lane as one polyline (metres)."""
        parts = [self.edges[e].polyline for e in self.lane_edges[lane_id]]
        if not parts:
            n = self.node((*lane_id, 1))
            return np.array([[n.x_m, n.y_m]])
        return np.vstack([parts[0]] + [p[1:] for p in parts[1:]])

    def sample_edge(self, edge: int, step_m: float = 1.0) -> FloatArray:
        """Points every ``step_m`` along an edge, for building simulator lanes."""
        return resample_polyline(self.edges[edge].polyline, step_m)

    # --- blockades ------------------------------------------------------------------------------
    def mark_blocked(self, edge: int) -> None:
        """Annotate an edge ``Blocked`` (a blockade was seen on it): routing avoids it."""
        self.edges[edge].annotations |= Annotation.BLOCKED
        self.blocked.add(edge)

    def clear_blocked(self, edges: Iterable[int] | None = None) -> None:
        for e in (list(self.blocked) if edges is None else edges):
            self.edges[e].annotations &= ~Annotation.BLOCKED
            self.blocked.discard(e)

    @property
    def blocked_edges(self) -> list[int]:
        return sorted(self.blocked)

    # --- speed limits ---------------------------------------------------------------------------
    def apply_speed_limits(self, mission: Mission) -> None:
        """Set each edge's limits from the mission's per-segment/zone limits (``None`` = undefined).

        Edges between areas (intersection lanes, zone entries/exits) take the lower of the
        limits of the areas they connect.
        """
        for edge in self.edges:
            areas = {edge.area_id, self.nodes[edge.src].waypoint_id[0], self.nodes[edge.dst].waypoint_id[0]}
            limits = [mission.speed_limits[a] for a in areas if a in mission.speed_limits]
            maxima = [lim.max_mps for lim in limits if lim.max_mps is not None]
            minima = [lim.min_mps for lim in limits if lim.min_mps is not None]
            edge.max_speed_mps = min(maxima) if maxima else None
            edge.min_speed_mps = min(minima) if minima else None

    # --- spatial queries ------------------------------------------------------------------------
    def _index(self) -> tuple[cKDTree, npt.NDArray[np.int64]]:
        if self._tree is None or self._tree_edge is None:
            points, owners = [], []
            for edge in self.edges:
                if edge.kind not in MATCHABLE_KINDS:
                    continue
                pts = resample_polyline(edge.polyline, self.sample_step_m)
                points.append(pts)
                owners.append(np.full(len(pts), edge.index))
            self._tree = cKDTree(np.vstack(points))
            self._tree_edge = np.concatenate(owners).astype(np.int64)
        return self._tree, self._tree_edge

    def nearest_edges(self, pose: Pose2D, max_distance_m: float = 30.0, heading_weight_m_per_rad: float = 5.0,
                      include_blocked: bool = True) -> list[EdgeMatch]:
        """Lane and intersection edges near ``pose``, best first by distance plus heading error.

        The score is ``distance_m + heading_weight_m_per_rad * |heading error|``: the order in which
        the paper's Reroute iterates candidate start edges "according to distance and direction".
        """
        tree, owner = self._index()
        idx = tree.query_ball_point([pose.x_m, pose.y_m], r=max_distance_m + self.sample_step_m)
        candidates = set(owner[idx].tolist()) if idx else set()
        matches = []
        for e in candidates:
            edge = self.edges[e]
            if edge.is_blocked and not include_blocked:
                continue
            dist, station, heading, offset = project_on_polyline(edge.polyline, pose.x_m, pose.y_m)
            if dist > max_distance_m:
                continue
            err = abs(wrap_angle(pose.yaw_rad - heading))
            matches.append(EdgeMatch(e, dist, station, err, offset, dist + heading_weight_m_per_rad * err))
        matches.sort(key=lambda m: (m.score, m.edge))
        return matches

    def nearest_edge(self, pose: Pose2D, max_distance_m: float = 30.0) -> EdgeMatch | None:
        matches = self.nearest_edges(pose, max_distance_m)
        return matches[0] if matches else None

    def station_on_edge(self, edge: int, x_m: float, y_m: float) -> float:
        """Distance along ``edge`` of the point's projection (metres from its start)."""
        return project_on_polyline(self.edges[edge].polyline, x_m, y_m)[1]

    def distance_along(self, edges: Sequence[int], start_station_m: float = 0.0,
                       end_station_m: float | None = None) -> float:
        """Length along a sequence of consecutive edges, from a station on the first to one on the last."""
        if not edges:
            return 0.0
        total = sum(self.edges[e].length_m for e in edges)
        end_cut = 0.0 if end_station_m is None else self.edges[edges[-1]].length_m - end_station_m
        return float(total - start_station_m - end_cut)

    # --- export ---------------------------------------------------------------------------------
    def to_networkx(self, weights: Sequence[float] | None = None) -> nx.DiGraph:
        """The same graph as a ``networkx.DiGraph`` (node = index, edge attr ``weight`` and ``edge``).

        Parallel edges between the same pair of nodes keep the cheapest weight.
        """
        import networkx as nx

        g = nx.DiGraph()
        for n in self.nodes:
            g.add_node(n.index, x=n.x_m, y=n.y_m)
        for e in self.edges:
            w = e.length_m if weights is None else weights[e.index]
            if g.has_edge(e.src, e.dst) and g[e.src][e.dst]["weight"] <= w:
                continue
            g.add_edge(e.src, e.dst, weight=w, edge=e.index)
        return g

    def summary(self) -> dict[str, int]:
        kinds = {k.value: 0 for k in EdgeKind}
        for e in self.edges:
            kinds[e.kind.value] += 1
        return {"nodes": len(self.nodes), "edges": len(self.edges), "intersections": len(self.intersections),
                "zones": len(self.zones), **{f"edges_{k}": v for k, v in kinds.items()}}


def heading_of(points: FloatArray, at_end: bool = False) -> float:
    """Direction of travel at the start (or end) of a polyline."""
    if len(points) < 2:
        return 0.0
    a, b = (points[-2], points[-1]) if at_end else (points[0], points[1])
    return math.atan2(float(b[1] - a[1]), float(b[0] - a[0]))
