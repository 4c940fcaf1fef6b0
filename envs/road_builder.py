"""RoadGraph -> highway-env ``RoadNetwork``: one lane per drivable graph edge, indexed by node names.

Each LANE, VIRTUAL and UTURN edge becomes a :class:`GraphLane` (a highway-env ``AbstractLane``
backed by the edge's polyline as numpy arrays) under the lane index ``(src name, dst name, k)``;
``k`` separates parallel edges between the same nodes. ``RoadNetworkIndex`` maps edge <-> lane index
both ways, so vehicles that follow a route of edges never need highway-env's global nearest-lane
search. :class:`RoutePath` is a route's edges concatenated into one polyline with the station at
which each edge starts, the shape NPCs and the ego's reference path are driven along.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import AbstractLane, LineType
from highway_env.road.road import RoadNetwork

from annieway_gym.types import FloatArray, Pose2D
from annieway_gym.world.geometry import cumulative_length, wrap_angle
from annieway_gym.world.road_graph import Annotation, EdgeKind, RoadGraph
from envs import polyline_kernels

LaneIndex = tuple[str, str, int]
_PATH_CHUNK = 8  # segments per run of a path's bounding circles (its clearance tiles)
_PATH_CHUNK_MARGIN_M = 1e-9  # far above the rounding of distances on map coordinates (~1e-12 m)
_PATH_CACHE_SIZE = 1024  # routes kept per network (a mission map draws random routes)
_PATH_SCALAR_MAX = 256  # window segments up to which ``RoutePath.surely_off`` certifies a miss
_CLEAR_CELL_M = 0.5  # cell side of a path's clearance grid (see ``RoutePath.clearance_lb_m``)
_CLEAR_TILE_CELLS = 16  # cells per tile side; tiles are built on first use
_CLEAR_CAP_M = 8.0  # clearance bounds are capped here (an ego-lead reach is at most ~4 m)
_CLEAR_MARGIN_M = 1e-4  # far above the rounding of a projection's lateral offset (~1e-12 m)


def _bounding_circle(run: list[tuple[float, float, float, float, float]]) -> tuple[float, float, float]:
    """(centre x, centre y, radius) of a run of segments (ax, ay, sx, sy, ...): every point of the run's
    segments lies within the radius (the farthest vertex, plus a margin far above rounding; a segment
    is the hull of its ends)."""
    xs = [r[0] for r in run] + [run[-1][0] + run[-1][2]]
    ys = [r[1] for r in run] + [run[-1][1] + run[-1][3]]
    cx, cy = 0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))
    r = max(math.hypot(px - cx, py - cy) for px, py in zip(xs, ys, strict=True))
    return cx, cy, r * (1.0 + 1e-9) + _PATH_CHUNK_MARGIN_M


NETWORK_KINDS = frozenset({EdgeKind.LANE, EdgeKind.VIRTUAL, EdgeKind.UTURN})


class GraphLane(AbstractLane):
    """A fixed-width lane along a graph edge's polyline (piecewise linear, arc-length parametrised).

    highway-env's ``PolyLaneFixedWidth`` resamples through Python objects per metre; this keeps
    numpy arrays so that building the NQE map and projecting onto a lane stay cheap.
    """

    def __init__(self, points: FloatArray, width: float, edge: int, line_types: tuple[LineType, LineType] | None = None,
                 speed_limit: float = 20.0, priority: int = 0, forbidden: bool = False) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if len(pts) < 2:
            pts = np.vstack([pts[0], pts[0] + [1e-3, 0.0]])
        self.points = pts
        self.cum = cumulative_length(pts)
        self.cum_list: list[float] = self.cum.tolist()
        seg = np.diff(pts, axis=0)
        self._l2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
        # the same vectors as contiguous columns, for :meth:`local_xy`
        self._ax, self._ay = pts[:-1, 0].copy(), pts[:-1, 1].copy()
        self._sx, self._sy = seg[:, 0].copy(), seg[:, 1].copy()
        self._l2_list: list[float] = self._l2.tolist()
        self._seg_rows: list[tuple[float, float, float, float, float]] = list(zip(
            self._ax.tolist(), self._ay.tolist(), self._sx.tolist(), self._sy.tolist(), self._l2_list, strict=True))
        self.seg_heading = np.arctan2(seg[:, 1], seg[:, 0])
        self.heading_list: list[float] = self.seg_heading.tolist()
        self._seg5 = np.array((self._ax, self._ay, self._sx, self._sy, self._l2))  # the compiled scan's rows
        self._n_seg = len(self._seg_rows)
        self.length = float(self.cum[-1])
        self.width = float(width)
        self.edge = edge
        self.line_types = line_types or (LineType.NONE, LineType.NONE)
        self.speed_limit = speed_limit
        self.priority = priority
        self.forbidden = forbidden

    def _segment(self, longitudinal: float) -> int:
        i = bisect.bisect_right(self.cum_list, longitudinal) - 1
        return 0 if i < 0 else min(i, len(self.cum_list) - 2)

    def position(self, longitudinal: float, lateral: float) -> np.ndarray:
        i = self._segment(longitudinal)
        h = self.seg_heading[i]
        c, s = math.cos(h), math.sin(h)
        d = longitudinal - self.cum[i]
        return np.array([self.points[i, 0] + c * d - s * lateral, self.points[i, 1] + s * d + c * lateral])

    def heading_at(self, longitudinal: float) -> float:
        return self.heading_list[self._segment(longitudinal)]

    def width_at(self, longitudinal: float) -> float:
        return self.width

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        return self.local_xy(float(position[0]), float(position[1]))

    def local_xy(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(station, signed lateral offset) of a point: the first nearest segment, the end segments
        extended. The ego locates itself every frame (on lanes of a few tens of segments): a compiled
        scan (:func:`envs.polyline_kernels.nearest_segment`, the array form's operations)."""
        i, bt, btc, brx, bry = polyline_kernels.nearest_segment(self._seg5, x_m, y_m, 0, self._n_seg)
        rows = self._seg_rows
        ln = math.sqrt(rows[i][4])
        ti = bt if i in (0, len(rows) - 1) else btc
        lon = self.cum_list[i] + ti * ln
        _, _, sx, sy, _ = rows[i]
        lat = (sx * bry - sy * brx) / ln
        return lon, lat
    def from_config(cls, config: dict) -> GraphLane:
        return cls(np.asarray(config["points"]), config["width"], config["edge"])

    def to_config(self) -> dict:
        return {"class_path": f"{type(self).__module__}.{type(self).__name__}",
                "config": {"points": self.points.tolist(), "width": self.width, "edge": self.edge}}


@dataclass
class RoadNetworkIndex:
    """The network built from a graph, plus edge <-> lane-index lookups."""

    network: RoadNetwork
    lane_of_edge: dict[int, LaneIndex]
    edge_of_lane: dict[LaneIndex, int]
    lanes: dict[int, GraphLane]
    paths: dict[tuple[int, ...], RoutePath] = field(default_factory=dict)

    def route_path(self, graph: RoadGraph, edges: Sequence[int]) -> RoutePath:
        """The :class:`RoutePath` of ``edges`` on this network's graph, built once and shared.

        Building a path (concatenating, measuring and tabulating its polylines) costs more than a
        whole traffic frame, and NPCs spawn on a few routes over and over; a path is never changed
        after construction, so vehicles on the same route can share one.
        """
        key = tuple(edges)
        path = self.paths.get(key)
        if path is None:
            if len(self.paths) >= _PATH_CACHE_SIZE:
                self.paths.clear()
            path = self.paths[key] = RoutePath(graph, key)
        return path


_BOUNDARY_LINE = {"double_yellow": LineType.CONTINUOUS_LINE, "solid_yellow": LineType.CONTINUOUS_LINE,
                  "solid_white": LineType.CONTINUOUS_LINE, "broken_white": LineType.STRIPED}


def build_network(graph: RoadGraph) -> RoadNetworkIndex:
    """One :class:`GraphLane` per drivable edge (see the module docstring)."""
    net = RoadNetwork()
    lane_of_edge: dict[int, LaneIndex] = {}
    edge_of_lane: dict[LaneIndex, int] = {}
    lanes: dict[int, GraphLane] = {}
    for edge in graph.edges:
        if edge.kind not in NETWORK_KINDS:
            continue
        src, dst = graph.nodes[edge.src].name, graph.nodes[edge.dst].name
        k = len(net.graph.get(src, {}).get(dst, []))
        if edge.kind is EdgeKind.LANE:
            types = (_BOUNDARY_LINE.get(edge.left_boundary or "", LineType.NONE),
                     _BOUNDARY_LINE.get(edge.right_boundary or "", LineType.NONE))
        else:
            types = (LineType.NONE, LineType.NONE)
        lane = GraphLane(edge.polyline, edge.width_m, edge.index, types, speed_limit=edge.max_speed_mps or 20.0,
                         priority=1 if edge.annotations & Annotation.PRIORITY_LANE else 0)
        net.add_lane(src, dst, lane)
        lane_of_edge[edge.index] = (src, dst, k)
        edge_of_lane[(src, dst, k)] = edge.index
        lanes[edge.index] = lane
    return RoadNetworkIndex(net, lane_of_edge, edge_of_lane, lanes)


class RoutePath:
    """A sequence of consecutive edges as one polyline; ``edge_start_m[k]`` is where edge k begins."""

    def __init__(self, graph: RoadGraph, edges: Sequence[int], start_station_m: float = 0.0) -> None:
        if not edges:
            raise ValueError("a route path needs at least one edge")
        self.edges = list(edges)
        parts, starts = [], []
        total = 0.0
        for k, e in enumerate(self.edges):
            line = graph.edges[e].polyline
            starts.append(total)
            parts.append(line if k == 0 else line[1:])
            total += float(cumulative_length(line)[-1]) if len(line) > 1 else 0.0
        pts = np.vstack(parts)
        keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
        self.points = pts[keep]
        self.cum = cumulative_length(self.points)
        seg = np.diff(self.points, axis=0) if len(self.points) > 1 else np.array([[1.0, 0.0]])
        self.seg_heading = np.arctan2(seg[:, 1], seg[:, 0])
        self.length_m = float(self.cum[-1])
        self.edge_start_m = np.array(starts)
        self.edge_starts: list[float] = starts
        self.start_of: dict[int, float] = {}
        for e, s in zip(self.edges, starts, strict=True):
            self.start_of.setdefault(e, s)
        self.start_station_m = start_station_m
        self.cum_list: list[float] = self.cum.tolist()
        # segment vectors and squared lengths, once: :meth:`project` slices them instead of
        # recomputing them on every call (the same element-wise operations, so the same values)
        pts = self.points
        self._ax, self._ay = pts[:-1, 0], pts[:-1, 1]
        self._sx, self._sy = pts[1:, 0] - pts[:-1, 0], pts[1:, 1] - pts[:-1, 1]
        self._l2 = np.maximum(self._sx * self._sx + self._sy * self._sy, 1e-12)
        self._l2_list: list[float] = self._l2.tolist()
        self._seg5 = np.array((self._ax, self._ay, self._sx, self._sy, self._l2))  # the compiled scan's rows
        self._pose_table: tuple[list[float], list[float], list[float], list[float], list[float]] | None = None
        self._seg_rows: list[tuple[float, float, float, float, float]] | None = None
        self._chunks: list[tuple[float, float, float] | None] | None = None
        self._clear_tiles: dict[tuple[int, int], list[float]] = {}
        self._min_turn_cos: float | None = None

    def pose_table(self) -> tuple[list[float], list[float], list[float], list[float], list[float]]:
        """(x, y, heading, cos heading, sin heading) per vertex as Python lists, built on first use.

        The heading of vertex i is that of segment i (the last vertex repeats the last segment's), so
        a station in segment i is ``(x[i] + cos[i] * d, y[i] + sin[i] * d)`` with ``d`` from ``cum[i]``:
        the NPCs' per-frame pose lookup runs on these floats (the cosines are numpy's, as before).
        """
        if self._pose_table is None:
            h = np.append(self.seg_heading, self.seg_heading[-1])
            self._pose_table = (self.points[:, 0].tolist(), self.points[:, 1].tolist(), h.tolist(),
                                np.cos(h).tolist(), np.sin(h).tolist())
        return self._pose_table

    def edge_at(self, station_m: float) -> tuple[int, int, float]:
        """(position in the route, edge, station on that edge) at a path station."""
        k = int(np.clip(np.searchsorted(self.edge_start_m, station_m, side="right") - 1, 0, len(self.edges) - 1))
        return k, self.edges[k], station_m - float(self.edge_start_m[k])

    def pose_at(self, station_m: float) -> tuple[float, float, float]:
        s = min(max(station_m, 0.0), self.length_m)
        # ``searchsorted(cum, s, side="right")`` is ``bisect_right`` on the same floats, and the pose table
        # holds the same vertex coordinates and segment headings as Python floats
        i = bisect.bisect_right(self.cum_list, s) - 1
        last = len(self.seg_heading) - 1
        i = 0 if i < 0 else (last if i > last else i)
        d = s - self.cum_list[i]
        table = self._pose_table
        if table is None:  # not built for a path only asked for a pose or two (a spawn attempt)
            h = float(self.seg_heading[i])
            return float(self.points[i, 0] + math.cos(h) * d), float(self.points[i, 1] + math.sin(h) * d), h
        px, py, ph, _, _ = table
        h = ph[i]
        return float(px[i] + math.cos(h) * d), float(py[i] + math.sin(h) * d), h

    def distance_sq_at(self, x_m: float, y_m: float, station_m: float) -> float:
        """The squared distance of a point to the segment holding ``station_m`` (the end segments for
        stations beyond the ends), computed as :meth:`project` computes it for that segment; ``inf``
        for a path without segments. That segment is always in :meth:`project`'s search window around
        a hint of ``station_m``, so the nearest segment there is at least this near."""
        rows = self._rows()
        if not rows:
            return math.inf
        k = bisect.bisect_right(self.cum_list, station_m) - 1
        k = 0 if k < 0 else (len(rows) - 1 if k > len(rows) - 1 else k)
        ax, ay, sx, sy, l2 = rows[k]
        rx, ry = x_m - ax, y_m - ay
        t = (rx * sx + ry * sy) / l2
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)  # np.minimum(np.maximum(t, 0.0), 1.0)
        ex, ey = rx - sx * t, ry - sy * t
        return ex * ex + ey * ey

    def project(self, x_m: float, y_m: float, hint_m: float | None = None, window_m: float = 30.0
                ) -> tuple[float, float]:
        """(station, signed lateral offset) of a point; searched around ``hint_m`` when given.

        The nearest segment of the window (the first one on a tie); the segment vectors are
        precomputed, and the window bounds come from ``bisect`` on the station list (what
        ``searchsorted`` gives, without its per-call cost).
        """
        n = len(self.points)
        if hint_m is not None and n > 2:
            cum = self.cum_list
            lo = max(bisect.bisect_left(cum, hint_m - window_m) - 1, 0)
            hi = min(bisect.bisect_left(cum, hint_m + window_m) + 1, n - 1)
        else:
            lo, hi = 0, n - 1
        if hi <= lo:
            return 0.0, 0.0
        # the first nearest segment of the window, by a compiled scan (the array form's operations)
        k, _, tk, rxk, ryk = polyline_kernels.nearest_segment(self._seg5, x_m, y_m, lo, hi)
        _, _, sxk, syk, l2k = self._rows()[k]
        ln = math.sqrt(l2k)
        lat = (sxk * ryk - syk * rxk) / ln
        return self.cum_list[k] + tk * ln, lat

    def clearance_lb_m(self, x_m: float, y_m: float) -> float:
        """A lower bound on the distance of a point to every segment of the path (0.0 without segments).

        From a grid of cells ``_CLEAR_CELL_M`` wide: a cell holds the distance of its centre to the path
        less the centre's distance to the cell's corners (and a margin above rounding), so the bound
        holds for every point in the cell. Tiles of cells are computed on first use and kept (paths are
        shared by the vehicles on a route and kept with the network, so the same tiles serve again).
        """
        if len(self.points) < 2:
            return 0.0
        ix, iy = math.floor(x_m / _CLEAR_CELL_M), math.floor(y_m / _CLEAR_CELL_M)
        key = (ix // _CLEAR_TILE_CELLS, iy // _CLEAR_TILE_CELLS)
        tile = self._clear_tiles.get(key)
        if tile is None:
            tile = self._clear_tiles[key] = self._clearance_tile(*key)
        return tile[(iy % _CLEAR_TILE_CELLS) * _CLEAR_TILE_CELLS + ix % _CLEAR_TILE_CELLS]

    def _clearance_tile(self, tx: int, ty: int) -> list[float]:
        """The lower bounds of one tile's cells, row by row (see :meth:`clearance_lb_m`), capped at
        ``_CLEAR_CAP_M`` (a smaller bound is still a bound): only runs of segments whose bounding circle
        comes within the cap (plus the tile's, a cell's and the circle's radii) of the tile's centre can
        matter; every other segment is farther than the cap from every point of the tile."""
        side_m = _CLEAR_TILE_CELLS * _CLEAR_CELL_M
        tcx, tcy = (tx + 0.5) * side_m, (ty + 0.5) * side_m
        reach_m = _CLEAR_CAP_M + (side_m + _CLEAR_CELL_M) * math.sqrt(0.5) + 1e-6
        rows = self._rows()
        chunks = self._chunks
        if chunks is None:
            chunks = self._chunks = [None] * ((len(rows) + _PATH_CHUNK - 1) // _PATH_CHUNK)
        near: list[int] = []
        for c in range(len(chunks)):
            circle = chunks[c]
            if circle is None:
                circle = chunks[c] = _bounding_circle(rows[c * _PATH_CHUNK:(c + 1) * _PATH_CHUNK])
            cx, cy, r = circle
            if math.hypot(tcx - cx, tcy - cy) - r <= reach_m:
                near.extend(range(c * _PATH_CHUNK, min((c + 1) * _PATH_CHUNK, len(rows))))
        cells = _CLEAR_TILE_CELLS * _CLEAR_TILE_CELLS
        if not near:  # every cell is farther than the cap from the path
            return [_CLEAR_CAP_M] * cells
        seg = np.array(near)
        ax, ay, sx, sy, l2 = self._ax[seg], self._ay[seg], self._sx[seg], self._sy[seg], self._l2[seg]
        k = np.arange(_CLEAR_TILE_CELLS, dtype=np.float64) + 0.5
        px, py = np.meshgrid((tx * _CLEAR_TILE_CELLS + k) * _CLEAR_CELL_M, (ty * _CLEAR_TILE_CELLS + k) * _CLEAR_CELL_M)
        px, py = px.reshape(-1, 1), py.reshape(-1, 1)  # row iy, column ix
        rx, ry = px - ax, py - ay
        t = np.minimum(np.maximum((rx * sx + ry * sy) / l2, 0.0), 1.0)
        ex, ey = rx - sx * t, ry - sy * t
        d = np.sqrt((ex * ex + ey * ey).min(axis=1))
        # a point of the cell is at most half its diagonal from the centre; the margin covers the rounding
        # of these distances and of locating a point's cell
        lb = d - (_CLEAR_CELL_M * math.sqrt(0.5) + 1e-6 * (1.0 + np.abs(px[:, 0]) + np.abs(py[:, 0])))
        return np.minimum(np.maximum(lb, 0.0), _CLEAR_CAP_M).tolist()

    def min_turn_cos(self) -> float:
        """The smallest cosine of the turn between consecutive segments (1.0 for one segment), less a margin."""
        if self._min_turn_cos is None:
            ln = np.sqrt(self._l2)
            ux, uy = self._sx / ln, self._sy / ln
            dots = ux[:-1] * ux[1:] + uy[:-1] * uy[1:]
            self._min_turn_cos = float(dots.min()) - 1e-9 if len(dots) else 1.0
        return self._min_turn_cos

    def surely_off(self, x_m: float, y_m: float, hint_m: float, after_m: float, reach_m: float,
                   window_m: float = 30.0) -> bool:
        """True where ``project(x_m, y_m, hint_m, window_m)`` is certain to give a lateral offset of at least
        ``reach_m`` in magnitude or a station of at most ``after_m`` (``after_m`` at or past the window's
        start); False where it cannot tell, not where the projection would say otherwise.

        Why it holds: the projection's lateral offset is the distance to the line of its (nearest) segment.
        Where the point's foot on that segment lies inside it, that is the distance to the path, at least
        :meth:`clearance_lb_m`; where the foot is an end shared with the window's next (or previous)
        segment, the point lies in the wedge between the two segments' normals there, and the offset is at
        least the distance times the cosine of the turn. Left are the window's own ends: a point past the
        last segment's end is not certified, a point before the first segment's start projects to that
        start's station, at most ``after_m``. The cheap part of an ego-lead check that is mostly a miss.
        """
        n = len(self.points)
        if n <= 2:
            return False
        cos_turn = self.min_turn_cos()
        if not cos_turn > 0.0 or not self.clearance_lb_m(x_m, y_m) * cos_turn > reach_m + _CLEAR_MARGIN_M:
            return False
        cum = self.cum_list
        lo = max(bisect.bisect_left(cum, hint_m - window_m) - 1, 0)
        hi = min(bisect.bisect_left(cum, hint_m + window_m) + 1, n - 1)
        if hi <= lo or hi - lo > _PATH_SCALAR_MAX:
            return False
        rows = self._rows()
        ax, ay, sx, sy, l2 = rows[hi - 1]
        if ((x_m - ax) * sx + (y_m - ay) * sy) / l2 > 1.0:  # past the window's end (``project``'s foot parameter)
            return False
        ax, ay, sx, sy, l2 = rows[lo]
        return not (((x_m - ax) * sx + (y_m - ay) * sy) / l2 < 0.0 and not cum[lo] <= after_m)

    def _rows(self) -> list[tuple[float, float, float, float, float]]:
        rows = self._seg_rows
        if rows is None:
            rows = self._seg_rows = list(zip(self._ax.tolist(), self._ay.tolist(), self._sx.tolist(),
                                             self._sy.tolist(), self._l2_list, strict=True))
        return rows

class LaneTracker:
    """The ego's current edge, found locally: the current edge, its successors and neighbours first,
    the graph's KD-tree only when the ego is far from all of them (a zone, a U-turn, a reset)."""

    def __init__(self, graph: RoadGraph, lanes: dict[int, GraphLane]) -> None:
        self.graph = graph
        self.lanes = lanes
        self.edge: int | None = None
        self.station_m = 0.0
        self.lateral_m = 0.0

    def _candidates(self, edge: int) -> list[int]:
        g = self.graph
        e = g.edges[edge]
        out = [edge]
        out += [o for o in g.out_edges[e.dst] if o in self.lanes]
        for n in (e.left_neighbour, e.right_neighbour, *e.oncoming):
            if n is not None and n in self.lanes:
                out.append(n)
        out += [o for o in g.out_edges[e.src] if o in self.lanes]
        return out

    def update(self, x_m: float, y_m: float, yaw_rad: float) -> int | None:
        """Re-locate the ego; returns the edge (``None`` off every lane, e.g. inside a zone)."""
        best: tuple[float, int, float, float] | None = None
        if self.edge is not None:
            lane = self.lanes[self.edge]
            lon, lat = lane.local_xy(x_m, y_m)
            if 0.0 <= lon <= lane.length and abs(lat) < 0.5 * lane.width and \
                    abs(wrap_angle(yaw_rad - lane.heading_at(lon))) < 0.5:
                self.station_m, self.lateral_m = lon, lat
                return self.edge
            for cand in self._candidates(self.edge):
                lane = self.lanes[cand]
                lon, lat = lane.local_xy(x_m, y_m)
                overrun = max(-lon, lon - lane.length, 0.0)
                err = abs(wrap_angle(yaw_rad - lane.heading_at(min(max(lon, 0.0), lane.length))))
                score = abs(lat) + overrun + 2.0 * err + (0.0 if cand == self.edge else 0.05)
                if best is None or score < best[0]:
                    best = (score, cand, lon, lat)
            if best is not None and best[0] > 0.75 * self.lanes[best[1]].width + 1.0:
                best = None
        if best is None:
            matches = [m for m in self.graph.nearest_edges(Pose2D(x_m, y_m, yaw_rad), 8.0) if m.edge in self.lanes]
            if not matches:
                self.edge = None
                return None
            m = matches[0]
            best = (m.score, m.edge, m.station_m, m.offset_m)
        self.edge, self.station_m, self.lateral_m = best[1], best[2], best[3]
        return self.edge
