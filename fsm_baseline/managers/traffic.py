"""The moving traffic check (MTC, paper ref [9]): may the ego merge into or cross moving traffic?

Each vehicle is predicted at constant speed along the lanes it may take (its edge and every
successor within the horizon). Where a predicted path comes within ``conflict_radius_m`` of the
ego's path, that is a conflict point. The ego may go when, at every conflict point, the other
vehicle arrives at least ``merge_gap_s`` (DARPA: pull into traffic that leaves a gap of at least
10 s) after the ego enters the intersection, at least ``clear_margin_s`` after the ego has cleared
the point, and no vehicle is within ``merge_spacing_m`` (DARPA: 8 m) of it now; the answer must
hold for ``hysteresis_s`` before it turns from "wait" to "go", so a flickering track does not
start the car. (Asking for the 10 s after the ego has *cleared* the point instead would ask for a
gap of 10 s plus the crossing time: in dense traffic DARPA's excess-delay rule then fails.)
"""

from __future__ import annotations

import bisect
import itertools
import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import FloatArray, cumulative_length, resample_polyline, wrap_angle
from annieway_gym.world.road_graph import MATCHABLE_KINDS, EdgeKind, RoadGraph
from fsm_baseline.managers import traffic_kernels as kernels


@dataclass(frozen=True, slots=True)
class Conflict:
    object_id: int
    ego_station_m: float  # where on the ego path
    other_distance_m: float  # how far the other vehicle is from the point along its lane
    other_arrival_s: float
    ego_clear_s: float

    @property
    def gap_s(self) -> float:
        return self.other_arrival_s - self.ego_clear_s


@dataclass(frozen=True, slots=True)
class MtcResult:
    free: bool  # the raw check this cycle
    go: bool  # after hysteresis
    conflicts: tuple[Conflict, ...]
    reason: str


class _LaneIndex:
    """Every lane and connector segment of a graph, for matching many objects a cycle.

    ``best_match`` gives the first of ``RoadGraph.nearest_edges`` (the same candidate edges,
    projection arithmetic and ordering) without projecting every nearby edge's whole polyline:
    only the segments within reach are measured, and per edge the nearest one is kept.
    """

    def __init__(self, graph: RoadGraph) -> None:
        starts, vecs, owner, local, cum0 = [], [], [], [], []
        self.stations: dict[int, FloatArray] = {}
        for edge in graph.edges:
            if edge.kind not in MATCHABLE_KINDS or len(edge.polyline) < 2:
                continue
            line = edge.polyline
            st = cumulative_length(line)
            self.stations[edge.index] = st
            starts.append(line[:-1])
            vecs.append(line[1:] - line[:-1])
            owner.append(np.full(len(line) - 1, edge.index))
            local.append(np.arange(len(line) - 1))
            cum0.append(st[:-1])
        self.a = np.vstack(starts)
        self.seg = np.vstack(vecs)
        self.seg_len2 = np.maximum(np.einsum("ij,ij->i", self.seg, self.seg), 1e-12)
        self.owner = np.concatenate(owner)
        # the candidate runs of _least_per_run need each edge's segments together and the edges in order
        assert not len(self.owner) or bool(np.all(np.diff(self.owner) >= 0)), "edges out of order"
        self.local = np.concatenate(local)
        self.cum0 = np.concatenate(cum0)
        # sample points every metre along each segment, each naming its segment
        length = np.sqrt(self.seg_len2)
        n = np.maximum(np.ceil(length).astype(int), 1)
        seg_of = np.repeat(np.arange(len(n)), n + 1)
        frac = np.concatenate([np.linspace(0.0, 1.0, k + 1) for k in n])
        pts = self.a[seg_of] + frac[:, None] * self.seg[seg_of]
        self.tree = cKDTree(pts)
        self.tree_seg = seg_of
        self.heading = np.array([math.atan2(dy, dx) for dx, dy in self.seg.tolist()])
        # the same per segment, one table for the compiled lane match (rows: traffic_kernels.AX ...)
        self.seg_f = np.ascontiguousarray(np.vstack([self.a.T, self.seg.T, self.seg_len2, self.heading, self.cum0]))
        self.owner = np.ascontiguousarray(self.owner, dtype=np.int64)
        # per GRID_CELL_M square the segments that may lie within GRID_REACH_M of it (the compiled match's candidates)
        b = self.a + self.seg
        lo_xy = np.minimum(self.a, b) - GRID_REACH_M  # each segment's box, grown
        hi_xy = np.maximum(self.a, b) + GRID_REACH_M
        origin = lo_xy.min(axis=0)
        cells = np.floor((np.hstack([lo_xy, hi_xy]) - np.tile(origin, 2)) / GRID_CELL_M).astype(np.int64)
        nx, ny = (cells[:, 2:].max(axis=0) + 1).tolist()
        self.grid_f = np.array([origin[0], origin[1], GRID_CELL_M, nx, ny], dtype=float)
        self.grid_start, self.grid_segs = kernels.grid_cells(np.ascontiguousarray(cells[:, [0, 2, 1, 3]]), nx, ny)
        # every edge's polyline end to end, edge e's from poly_off[e] (the compiled conflict search's lanes)
        polys = [np.asarray(e.polyline, dtype=float).reshape(-1, 2) for e in graph.edges]
        self.poly_xy = np.ascontiguousarray(np.concatenate(polys) if polys else np.zeros((0, 2)))
        self.poly_off = np.array([0, *itertools.accumulate(len(line) for line in polys)], dtype=np.int64)
        # the lane and connector edges out of each node (successors'), end to end, node v's from succ_off[v]
        succ = [[e for e in out if graph.edges[e].kind in (EdgeKind.LANE, EdgeKind.VIRTUAL)] for out in graph.out_edges]
        self.succ = np.array([e for out in succ for e in out], dtype=np.int64)
        self.succ_off = np.array([0, *itertools.accumulate(len(out) for out in succ)], dtype=np.int64)
        self.edge_dst_arr = np.array([e.dst for e in graph.edges], dtype=np.int64)
        self.edge_len_arr = np.array([e.length_m for e in graph.edges], dtype=float)
        # every edge's vertex stations end to end, edge e's from station_off[e] (first_vertex_at's)
        edge_st = [self.stations[e.index] if e.index in self.stations else cumulative_length(e.polyline)
                   for e in graph.edges]
        self.station_flat = np.ascontiguousarray(np.concatenate(edge_st) if edge_st else np.zeros(0), dtype=float)
        self.station_off = np.array([0, *itertools.accumulate(len(st) for st in edge_st)], dtype=np.int64)
        self.n_edges = len(graph.edges)
        # per edge its samples (contiguous: segments are stored edge by edge) and their bounding box
        self.samples = pts
        self.sample_index = np.arange(len(pts))
        edge_of_sample = self.owner[seg_of]
        bounds = np.flatnonzero(np.diff(edge_of_sample)) + 1
        lo, hi = np.concatenate([[0], bounds]), np.concatenate([bounds, [len(pts)]])
        self.sample_range = {int(edge_of_sample[i]): (int(i), int(j)) for i, j in zip(lo, hi, strict=True)}
        self.box_edge = edge_of_sample[lo]
        self.box = np.array([[pts[i:j, 0].min(), pts[i:j, 1].min(), pts[i:j, 0].max(), pts[i:j, 1].max()]
                             for i, j in zip(lo, hi, strict=True)]).reshape(-1, 4)
        self.single = {e.index for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) < 2}
        self.graph = graph
        self._successors: dict[int, list[int]] = {}
        self.edge_dst = [e.dst for e in graph.edges]
        self.edge_length = [e.length_m for e in graph.edges]
        self._joins: dict[tuple[int, int], bool] = {}
        self._station_lists: dict[int, list[float]] = {}
        self._cells: dict[tuple[int, int, float], np.ndarray] = {}
        self._chains: dict[tuple[int, ...], _Chain] = {}
        self._come_near: tuple[set[int] | None, dict[tuple[int, ...], bool]] = (None, {})
        self._recent: dict[tuple[float, float, float, float, float], tuple[int, float, float] | None] = {}
        self._facts_memo: tuple[tuple[tuple[int, ...], str, bytes], _Box, FloatArray] | None = None
        self._near_memo: tuple[tuple[tuple[int, ...], bytes, float], set[int]] | None = None
        self._lane_reach: tuple[set[int] | None, list[float]] = (None, [])
        self._reach_arr: tuple[list[float] | None, FloatArray] = (None, np.zeros(0))
        self._steps = self._step_tables()  # (the lane reach's tables: once per graph, not in a cycle)
        # how far a matched station may lie past its edge's length (its own length left below zero)
        self.station_excess_m = max([float(st[-1]) - self.edge_length[e] for e, st in self.stations.items()] + [0.0])

    def best_match(self, pose: Pose2D, max_distance_m: float, heading_weight_m_per_rad: float
                   ) -> tuple[int, float, float] | None:
        """(edge, station, |heading error|) of the best-scoring edge, or None if none is near.

        A pose asked for again (a vehicle standing still, or the same vehicle for the moving traffic
        check and the collision check in one cycle) gets the answer worked out before.
        """
        key = (pose.x_m, pose.y_m, pose.yaw_rad, max_distance_m, heading_weight_m_per_rad)
        known = self._recent.get(key, _UNKNOWN)
        if known is _UNKNOWN:
            known = self._best_match_of(pose, max_distance_m, heading_weight_m_per_rad)
            self._remember(key, known)
        return known  # type: ignore[return-value]

    def best_matches(self, poses: Sequence[Pose2D], max_distance_m: float, heading_weight_m_per_rad: float
                     ) -> list[tuple[int, float, float] | None]:
        """:meth:`best_match` of each pose, all measured in one compiled pass.

        Not looked up among the remembered matches: the compiled pass costs about a microsecond a pose,
        less than the remembering (keys, look-ups and the clearing of a full memory, measured in
        bench_planner).
        """
        return self._best_matches_of(poses, max_distance_m, heading_weight_m_per_rad)

    def _remember(self, key: tuple[float, float, float, float, float], match: tuple[int, float, float] | None
                  ) -> None:
        if len(self._recent) >= MAX_RECENT_MATCHES:
            self._recent.clear()
        self._recent[key] = match

    def _best_match_of(self, pose: Pose2D, max_distance_m: float, heading_weight_m_per_rad: float
                       ) -> tuple[int, float, float] | None:
        if self.single:  # one-point edges: leave the odd map to the graph's own search
            matches = self.graph.nearest_edges(pose, max_distance_m, heading_weight_m_per_rad)
            return (matches[0].edge, matches[0].station_m, matches[0].heading_error_rad) if matches else None
        if self._on_grid(pose, max_distance_m):
            edge, station, err = kernels.grid_match(pose.x_m, pose.y_m, pose.yaw_rad, self.seg_f, self.owner,
                                                    self.grid_f, self.grid_start, self.grid_segs, max_distance_m,
                                                    heading_weight_m_per_rad)
            return None if edge < 0 else (edge, station, err)
        segs = self.cell_segments(pose.x_m, pose.y_m, max_distance_m)
        if not len(segs):
            return None
        if math.isfinite(pose.x_m) and math.isfinite(pose.y_m) and math.isfinite(pose.yaw_rad):
            edge, station, err = kernels.best_match(pose.x_m, pose.y_m, pose.yaw_rad, self.seg_f, self.owner, segs,
                                                    max_distance_m, heading_weight_m_per_rad)
            return None if edge < 0 else (edge, station, err)
        return self._best_match_numpy(pose, segs, max_distance_m, heading_weight_m_per_rad)

    def _best_match_numpy(self, pose: Pose2D, segs: np.ndarray, max_distance_m: float,
                          heading_weight_m_per_rad: float) -> tuple[int, float, float] | None:
        """The lane match among ``segs`` in numpy, for a pose that is not finite (its NaN rules)."""
        p = np.array([pose.x_m, pose.y_m])
        a, seg, seg_len2 = self.a[segs], self.seg[segs], self.seg_len2[segs]
        t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0), 1.0)  # np.clip's values
        closest = a + seg * t[:, None]
        dist = np.hypot(*(p - closest).T)
        # per edge its nearest segment, the first of equals (as the edge's own projection picks)
        first = _least_per_run(self.owner[segs], dist)
        best: tuple[float, int, float, float] | None = None
        for k in first.tolist():
            d = float(dist[k])
            if d > max_distance_m:
                continue
            err = abs(wrap_angle(pose.yaw_rad - float(self.heading[segs[k]])))
            score = d + heading_weight_m_per_rad * err
            edge = int(self.owner[segs[k]])
            if best is None or (score, edge) < (best[0], best[1]):
                best = (score, edge, float(self.cum0[segs[k]] + t[k] * math.sqrt(seg_len2[k])), err)
        return None if best is None else (best[1], best[2], best[3])

    def _best_matches_of(self, poses: Sequence[Pose2D], max_distance_m: float, heading_weight_m_per_rad: float
                         ) -> list[tuple[int, float, float] | None]:
        """:meth:`best_match` of each pose, the segments of all of them measured in one pass.

        The arithmetic per pose and segment is the single-pose one, element by element, so each
        answer is the one :meth:`best_match` gives for that pose alone.
        """
        out: list[tuple[int, float, float] | None] = [None] * len(poses)
        if not poses:
            return out
        if self.single:  # one-point edges: leave the odd map to the graph's own search
            for n, pose in enumerate(poses):
                matches = self.graph.nearest_edges(pose, max_distance_m, heading_weight_m_per_rad)
                out[n] = (matches[0].edge, matches[0].station_m, matches[0].heading_error_rad) if matches else None
            return out
        xyyaw = _table([(pose.x_m, pose.y_m, pose.yaw_rad) for pose in poses], 3)
        if max_distance_m <= GRID_MAX_DISTANCE_M and bool(np.isfinite(xyyaw).all()):  # (_on_grid's test, at once)
            rows = kernels.grid_matches(xyyaw, self.seg_f, self.owner, self.grid_f, self.grid_start, self.grid_segs,
                                        max_distance_m, heading_weight_m_per_rad)
            return [(int(e), st, er) if e >= 0.0 else None for e, st, er in rows.tolist()]
        found = [self.cell_segments(pose.x_m, pose.y_m, max_distance_m) for pose in poses]
        counts = [len(hits) for hits in found]
        if not sum(counts):
            return out
        if bool(np.isfinite(xyyaw).all()):
            bounds = np.array([0, *itertools.accumulate(counts)], dtype=np.int64)
            rows = kernels.best_matches(xyyaw, self.seg_f, self.owner, np.concatenate(found), bounds,
                                        max_distance_m, heading_weight_m_per_rad)
            for n, (e, st, er) in enumerate(rows.tolist()):
                if e >= 0.0:
                    out[n] = (int(e), st, er)
            return out
        xy = np.array([[pose.x_m, pose.y_m] for pose in poses])
        who, segs = np.repeat(np.arange(len(poses)), counts), np.concatenate(found)
        p = xy[who]
        a, seg, seg_len2 = self.a[segs], self.seg[segs], self.seg_len2[segs]
        t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0), 1.0)  # np.clip's values
        closest = a + seg * t[:, None]
        dist = np.hypot(*(p - closest).T)
        # per pose and edge its nearest segment, the first of equals (as the edge's own projection picks)
        owner = self.owner[segs]
        first = _least_per_run(who * self.n_edges + owner, dist)
        first = first[dist[first] <= max_distance_m]
        if not len(first):
            return out
        # the score of each (pose, edge), then per pose the least (score, edge)
        yaw = np.array([pose.yaw_rad for pose in poses])
        err = np.abs((yaw[who[first]] - self.heading[segs[first]] + math.pi) % (2.0 * math.pi) - math.pi)
        score = dist[first] + heading_weight_m_per_rad * err
        pick = np.lexsort((owner[first], score, who[first]))
        w = who[first][pick]
        pick = pick[np.concatenate([[True], w[1:] != w[:-1]])]
        k = first[pick]
        station = self.cum0[segs[k]] + t[k] * np.sqrt(seg_len2[k])
        for n, e, st, er in zip(who[k].tolist(), owner[k].tolist(), station.tolist(), err[pick].tolist(), strict=True):
            out[n] = (e, st, er)
        return out

    @staticmethod
    def _on_grid(pose: Pose2D, max_distance_m: float) -> bool:
        """Can the compiled match over the grid's candidates answer for this pose (finite, and the
        distance within the grid's reach)?"""
        return (max_distance_m <= GRID_MAX_DISTANCE_M and math.isfinite(pose.x_m) and math.isfinite(pose.y_m)
                and math.isfinite(pose.yaw_rad))

    def cell_segments(self, x_m: float, y_m: float, max_distance_m: float) -> np.ndarray:
        """The segments that may lie within ``max_distance_m`` of a point at (x, y), ascending.

        Those of every point of the same ``CELL_M`` square, from one sample search per square and
        distance: the segments with a sample within ``max_distance_m`` + 0.5 m (a segment within
        the distance has one, see ``edges_near``) of some point of the square have one within that
        plus half the square's diagonal of its centre. More candidates than a search per point
        finds, but the nearest of each edge within the distance among them is the same; a search
        per point and cycle cost more than the matching itself (measured in bench_planner).
        """
        if not (math.isfinite(x_m) and math.isfinite(y_m)):  # (no square: the point's own search, which refuses)
            idx = self.tree.query_ball_point([x_m, y_m], r=max_distance_m + 0.5 + 1e-6)
            return _sorted_unique(self.tree_seg[idx]) if idx else np.zeros(0, dtype=np.intp)
        key = (math.floor(x_m / CELL_M), math.floor(y_m / CELL_M), max_distance_m)
        segs = self._cells.get(key)
        if segs is None:
            centre = [(key[0] + 0.5) * CELL_M, (key[1] + 0.5) * CELL_M]
            idx = self.tree.query_ball_point(centre, r=max_distance_m + 0.5 + CELL_REACH_M)
            segs = _sorted_unique(self.tree_seg[idx]) if idx else np.zeros(0, dtype=np.intp)
            if len(self._cells) >= MAX_CELLS:
                self._cells.clear()
            self._cells[key] = segs
        return segs

    def chain(self, edges: tuple[int, ...]) -> _Chain:
        """The vertices of ``edges`` as a path joins them, and their segment lengths (:class:`_Chain`),
        made once per chain of edges: an object keeps its predicted chains for many cycles."""
        chain = self._chains.get(edges)
        if chain is None:
            lines = [self.graph.edges[e].polyline for e in edges]
            xy = np.concatenate([lines[0], *(line[1:] for line in lines[1:])])
            d = xy[1:] - xy[:-1]
            chain = _Chain(xy, np.hypot(d[:, 0], d[:, 1]))
            if len(self._chains) >= MAX_CHAINS:
                self._chains.clear()
            self._chains[edges] = chain
        return chain

    def first_vertex_at(self, edge: int, station_m: float) -> int:
        """The first vertex of ``edge`` at or past ``station_m`` (``np.searchsorted``'s left side; a
        bisection on the stations as floats: numpy's per-call overhead, measured in bench_planner)."""
        stations = self._station_lists.get(edge)
        if stations is None:
            s0 = self.stations.get(edge)
            s0 = cumulative_length(self.graph.edges[edge].polyline) if s0 is None else s0
            stations = self._station_lists[edge] = s0.tolist()
        return bisect.bisect_left(stations, station_m)

    def successors(self, node: int) -> list[int]:
        """The lane and connector edges out of ``node``, in the graph's order."""
        out = self._successors.get(node)
        if out is None:
            out = self._successors[node] = [e for e in self.graph.out_edges[node]
                                            if self.graph.edges[e].kind in (EdgeKind.LANE, EdgeKind.VIRTUAL)]
        return out

    def path_facts(self, path: FloatArray) -> tuple[_Box, FloatArray]:
        """The bounding box and the arc lengths (``cumulative_length``) of ``path``, the same as last
        time for the same path (the ego waiting at its line)."""
        key = (path.shape, path.dtype.str, path.tobytes())
        if self._facts_memo is None or self._facts_memo[0] != key:
            self._facts_memo = (key, _Box.of(path), cumulative_length(path))
        return self._facts_memo[1], self._facts_memo[2]

    def edges_near(self, points: FloatArray, radius_m: float) -> set[int]:
        """Every edge with a point within ``radius_m`` of one of ``points`` (and possibly a few more).

        The samples lie at most a metre apart along each segment, so every point of a segment is
        within half a metre of one: a segment point within ``radius_m`` of a query point has a
        sample within ``radius_m + 0.5``. Only the samples in the points' box grown by that much
        are measured.
        """
        key = (points.shape, points.tobytes(), radius_m)
        if self._near_memo is not None and self._near_memo[0] == key:
            return self._near_memo[1]  # the same path as last time (the ego waiting at its line)
        near = self._edges_near(points, radius_m)
        self._near_memo = (key, near)
        return near

    def _edges_near(self, points: FloatArray, radius_m: float) -> set[int]:
        r = radius_m + 0.5 + 1e-6
        lo, hi = points.min(axis=0) - r, points.max(axis=0) + r
        box = self.box
        cand = np.flatnonzero((box[:, 0] <= hi[0]) & (box[:, 2] >= lo[0]) & (box[:, 1] <= hi[1]) & (box[:, 3] >= lo[1]))
        if not len(cand):
            return set()
        ranges = [self.sample_range[e] for e in self.box_edge[cand].tolist()]
        idx = np.concatenate([self.sample_index[i:j] for i, j in ranges])
        pts = self.samples[idx]
        inside = (pts[:, 0] >= lo[0]) & (pts[:, 0] <= hi[0]) & (pts[:, 1] >= lo[1]) & (pts[:, 1] <= hi[1])
        idx, pts = idx[inside], pts[inside]
        if not len(idx):
            return set()
        d, _ = cKDTree(points).query(pts, distance_upper_bound=2.0 * r)
        return set(self.owner[self.tree_seg[idx[d <= r]]].tolist())

    def may_come_near(self, edges: tuple[int, ...], near: set[int]) -> bool:
        """Could a path along ``edges`` (the first one from some point on) reach ``near``'s region?

        A path joins successive edges by its last vertex and the next edge's second one: where
        that is not the next edge's own first segment (the edges do not meet exactly), that
        joining segment is no edge's, and the answer is yes. Remembered per chain while ``near``
        is the same set (``edges_near``'s answer for the same path): objects keep their chains.
        """
        if self._come_near[0] is not near or len(self._come_near[1]) >= MAX_CHAINS:
            self._come_near = (near, {})
        known = self._come_near[1]
        answer = known.get(edges)
        if answer is None:
            answer = known[edges] = any(e in near or (k and not self._seamless(edges[k - 1], e))
                                        for k, e in enumerate(edges))
        return answer

    def lane_reach(self, near: set[int]) -> list[float]:
        """Per edge ``e``: the least summed length of the edges a lane path from ``e`` passes (after
        ``e``, before the step) on its way to a step :meth:`may_come_near` counts (an edge of ``near``,
        or a joining segment that is no edge's); -1.0 for an edge of ``near``, inf where there is none.

        A lane search (:func:`_lane_chains`) adds an edge only while the lengths before it sum to less
        than its horizon, ``e``'s own length left counted (not below ``-station_excess_m``): a search
        from ``e`` with a horizon at most this value less that excess finds no chain that may come
        near. One reverse Dijkstra per ``near`` set (the ego path waiting at its line keeps it).
        """
        if self._lane_reach[0] is near:
            return self._lane_reach[1]
        if min(self.edge_length, default=0.0) < 0.0:  # (no bound from negative lengths)
            need = [-1.0] * self.n_edges
            self._reach_arr = (need, np.array(need))
        else:
            mask = np.zeros(self.n_edges, dtype=np.bool_)
            mask[list(near)] = True
            arr = kernels.lane_reach(mask, np.array(self.edge_length, dtype=float), *self._steps)
            need = arr.tolist()
            self._reach_arr = (need, arr)
        self._lane_reach = (near, need)
        return need

    def screen(self, objects: Sequence[TrackedObject], matches: Sequence[tuple[int, float, float] | None],
               horizons_m: Sequence[float], ego_path: FloatArray, box: _Box, reach_m: float, near: set[int]
               ) -> list[tuple[bool, bool | None]]:
        """Per object: is it sure, from its lane match alone, that ``conflicts_with`` measures no path
        of it (far), and does the first segment of its lane paths come within ``reach_m`` of an ego
        vertex (None: no lane paths, or no first segment on its edge)?

        Far when the object is on its lane (``_lane_chains`` gives chains), the lane search from its
        edge stops before a step that may come near (:meth:`lane_reach`, with a margin far above the
        rounding of the length sums: no chain passes :meth:`may_come_near`), and the first segment
        of its lane paths, from it to its edge's vertex, lies outside the ego path's ``box`` grown by
        ``reach_m + NEAR_SLACK_M`` (then it is not near either). Then no path of it is measured, and
        the lane search itself can be left out. The first segment's distance is the plain segment
        distance's (none measured for a segment outside the grown box). All objects in one compiled pass
        (:func:`traffic_kernels.screen`).
        """
        if not objects:
            return []
        rows = [(obj.pose.x_m, obj.pose.y_m, -1.0 if m is None else float(m[0]), 0.0 if m is None else m[1],
                 0.0 if m is None else m[2], h) for obj, m, h in zip(objects, matches, horizons_m, strict=True)]
        x_lo, y_lo, x_hi, y_hi = box
        out = kernels.screen(_table(rows, 6), self._reach_array(near), self.station_excess_m, REACH_SLACK_M,
                             MATCH_HEADING_RAD, self.station_flat, self.station_off, self.poly_xy, self.poly_off,
                             np.ascontiguousarray(ego_path, dtype=float), x_lo, y_lo, x_hi, y_hi,
                             reach_m + NEAR_SLACK_M, reach_m)
        return [(bool(far), None if head == kernels.HEAD_ABSENT else head == kernels.HEAD_NEAR)
                for far, head, _ in out.tolist()]

    def _step_tables(self) -> tuple[np.ndarray, ...]:
        """Per edge its steps to the successors of its end node (the successor, and whether the join is
        no edge's own segment) and its predecessors, as flat tables (:func:`traffic_kernels.lane_reach`)."""
        steps = [self.successors(self.edge_dst[p]) for p in range(self.n_edges)]
        step_off = np.array([0, *itertools.accumulate(len(s) for s in steps)], dtype=np.int64)
        step_lo, step_hi = step_off[:-1].copy(), step_off[1:].copy()
        step_edge = np.array([e for s in steps for e in s], dtype=np.int64)
        step_open = np.array([not self._seamless(p, e) for p, s in enumerate(steps) for e in s], dtype=np.bool_)
        preds: list[list[int]] = [[] for _ in range(self.n_edges)]
        for p, s in enumerate(steps):
            for e in s:
                preds[e].append(p)
        pred_off = np.array([0, *itertools.accumulate(len(q) for q in preds)], dtype=np.int64)
        return (step_lo, step_hi, step_edge, step_open, pred_off,
                np.array([p for q in preds for p in q], dtype=np.int64))

    def _reach_array(self, near: set[int]) -> FloatArray:
        """:meth:`lane_reach` as an array, made once per answer."""
        need = self.lane_reach(near)
        if self._reach_arr[0] is not need:
            self._reach_arr = (need, np.array(need, dtype=float))
        return self._reach_arr[1]

    def _seamless(self, prev: int, nxt: int) -> bool:
        key = (prev, nxt)
        same = self._joins.get(key)
        if same is None:
            a, b = self.graph.edges[prev].polyline, self.graph.edges[nxt].polyline
            same = self._joins[key] = bool(len(a) and len(b) and np.array_equal(a[-1], b[0]) and nxt in self.stations)
        return same


CELL_M = 4.0  # the squares whose points share their lane-match candidates
CELL_REACH_M = 0.5 * math.sqrt(2.0) * CELL_M + 1e-6  # a point of a square is this close to its centre, at most
GRID_CELL_M = 4.0  # the squares of the compiled match's candidate grid
GRID_REACH_M = 4.5  # a square holds every segment whose box grown by this meets it
GRID_MAX_DISTANCE_M = 4.0  # (the grid answers matches up to this far; the reach leaves 0.5 m for rounding)
MAX_CELLS = 20_000  # squares remembered per graph (then forgotten all at once)
MAX_CHAINS = 2_000  # chains of edges remembered per graph (likewise)
MAX_RECENT_MATCHES = 512  # lane matches remembered per graph (likewise)
_UNKNOWN = object()
REACH_SLACK_M = 1e-6  # what a lane-reach bound must exceed a horizon by (the sums round to ~1e-13 m)


def _least_per_run(group: np.ndarray, value: FloatArray) -> np.ndarray:
    """Per run of equal ``group`` values (``group`` never decreases), the index of its least
    ``value``, the first of equals: what a stable sort by group and value puts first in each run.

    A candidate segment's group is its pose and edge; the segments of an edge are stored in order,
    so the first of equals is the edge's own projection's pick. (np.lexsort on four keys cost more
    than the rest of the matching, measured in bench_planner.)
    """
    starts = np.flatnonzero(np.concatenate(([True], group[1:] != group[:-1])))
    least = np.minimum.reduceat(value, starts)
    at = np.flatnonzero(value == np.repeat(least, np.diff(np.append(starts, len(value)))))
    g = group[at]
    return at[np.concatenate(([True], g[1:] != g[:-1]))]


def _table(rows: Sequence[tuple[float, ...]], width: int, dtype: type = float) -> np.ndarray:
    """``np.array(rows)`` of rows of ``width`` numbers, the same values (``np.fromiter`` takes about half
    the time of ``np.array`` on a list of a few dozen tuples: some 4 µs against 8 µs here)."""
    return np.fromiter(itertools.chain.from_iterable(rows), dtype, len(rows) * width).reshape(len(rows), width)


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    """``np.unique`` of a 1-d integer array (sorted, each value once)."""
    v = np.sort(values)
    return v[np.concatenate([[True], v[1:] != v[:-1]])] if len(v) else v


_INDEX: dict[int, tuple[weakref.ref[RoadGraph], _LaneIndex]] = {}


def prepare_map(graph: RoadGraph) -> None:
    """Build the map's lane index now (about 0.1 s on the NQE map), so that the first cycle with
    traffic does not: the planner calls it when it loads a mission."""
    _lane_index(graph)


def _lane_index(graph: RoadGraph) -> _LaneIndex:
    """The graph's lane index, built once per graph (held only as long as the graph lives)."""
    entry = _INDEX.get(id(graph))
    if entry is None or entry[0]() is not graph:
        for key in [k for k, (ref, _) in _INDEX.items() if ref() is None]:
            del _INDEX[key]
        entry = (weakref.ref(graph), _LaneIndex(graph))
        _INDEX[id(graph)] = entry
    return entry[1]


@dataclass(slots=True)
class _Branch:
    """One predicted path before it is resampled.

    Its vertices: the object's position ``xy_m``, the vertices of its edge ``edges[0]`` from index
    ``first_vertex`` on, then each further edge's polyline without its first vertex. ``raw`` marks
    the off-map line (``xy_m`` and a point along the object's heading), which is used as it is.
    """

    xy_m: tuple[float, float]
    edges: tuple[int, ...]
    first_vertex: int = 0
    raw: FloatArray | None = None

    def line(self, graph: RoadGraph, step_m: float) -> FloatArray:
        """The path resampled every ``step_m`` (``resample_polyline``'s points); the off-map line as it is."""
        if self.raw is not None:
            return self.raw
        chain = _lane_index(graph).chain(self.edges)
        if self.first_vertex >= len(chain.xy):  # (the object's position alone)
            return np.array([self.xy_m])
        line = kernels.lane_line(self.xy_m[0], self.xy_m[1], chain.xy, self.first_vertex, step_m)
        if not len(line):  # (a vanishing step: resample_polyline's own arithmetic)
            points = np.concatenate((np.array([self.xy_m]), chain.xy[self.first_vertex:]))
            return resample_polyline(points, step_m)
        return line


@dataclass(frozen=True, slots=True)
class _Chain:
    """The vertices of successive edges as a path joins them (the first edge's, then each further
    edge's without its first vertex), and the length of each segment between them (``np.hypot``
    of the difference, as ``cumulative_length`` measures it)."""

    xy: FloatArray
    h: FloatArray


def resample(points: FloatArray, step_m: float) -> FloatArray:
    """``resample_polyline``'s points, bit for bit, in fewer numpy calls.

    The same arithmetic element by element: the arc lengths are the sequential sums of ``np.hypot``
    of the vertex differences, the stations ``linspace``'s ``k * (length / n)`` with the last one
    the length, the coordinates ``np.interp``'s. ``resample_polyline`` spends most of its time in
    numpy's per-call overhead on lines of a few dozen vertices (``linspace``, ``column_stack``,
    measured in bench_planner); a predicted path is resampled once per lane search.
    """
    if len(points) < 2:
        return points.copy()
    d = points[1:] - points[:-1]
    return _resample_at(points, np.concatenate(([0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1])))), step_m)


def _resample_at(points: FloatArray, s: FloatArray, step_m: float) -> FloatArray:
    """:func:`resample` of ``points`` (two or more) with their arc lengths ``s``."""
    total = s[-1]
    if total <= 0:
        return points.copy()
    n = max(math.ceil(total / step_m), 1)
    step = total / n
    if not step > 0.0:
        return resample_polyline(points, step_m)  # (linspace's other arithmetic for a vanishing step)
    stations = np.arange(n + 1) * step
    stations[-1] = total
    out = np.empty((n + 1, 2))
    out[:, 0] = np.interp(stations, s, points[:, 0])
    out[:, 1] = np.interp(stations, s, points[:, 1])
    return out


def _branches(graph: RoadGraph, index: _LaneIndex, obj: TrackedObject, match: tuple[int, float, float] | None,
              horizon_m: float, step_m: float, max_branches: int, first_only: bool) -> list[_Branch]:
    """The paths of :func:`predicted_paths`, in its order, not yet resampled (``match``: the object's
    :meth:`_LaneIndex.best_match` with 4 m and 4 m/rad)."""
    xy = (obj.pose.x_m, obj.pose.y_m)
    chains = _lane_chains(graph, index, match, horizon_m, max_branches, first_only)
    if chains is None:
        return [_off_map(obj, horizon_m, step_m)]
    k, edge_chains = chains
    return [_Branch(xy, edges, k) for edges in edge_chains]


def _off_map(obj: TrackedObject, horizon_m: float, step_m: float) -> _Branch:
    """The path of an object on no lane: its last motion."""
    p0 = np.array([obj.pose.x_m, obj.pose.y_m])
    d = np.array([math.cos(obj.pose.yaw_rad), math.sin(obj.pose.yaw_rad)])
    return _Branch((obj.pose.x_m, obj.pose.y_m), (), raw=np.vstack([p0, p0 + d * max(horizon_m, step_m)]))


def _lane_chains(graph: RoadGraph, index: _LaneIndex, match: tuple[int, float, float] | None, horizon_m: float,
                 max_branches: int, first_only: bool) -> tuple[int, list[tuple[int, ...]]] | None:
    """The first vertex and the edge chains of :func:`_branches`'s lane paths, or None off the map."""
    if match is None or match[2] > MATCH_HEADING_RAD:
        return None
    edge_id, station, _ = match
    k = index.first_vertex_at(edge_id, station)
    edge_length, edge_dst, successors_of = index.edge_length, index.edge_dst, index.successors
    out: list[tuple[int, ...]] = []
    stack: list[tuple[tuple[int, ...], float]] = [((edge_id,), float(graph.edges[edge_id].length_m - station))]
    while stack and len(out) < max_branches:
        edges, length = stack.pop()
        successors = successors_of(edge_dst[edges[-1]])
        if length >= horizon_m or not successors:
            out.append(edges)
            if first_only:
                return k, out
            continue
        for e in successors:
            stack.append(((*edges, e), length + edge_length[e]))
    out.extend(edges for edges, _ in stack)
    return k, out


def _lane_searches(index: _LaneIndex, matches: Sequence[tuple[int, float, float] | None], horizons_m: Sequence[float],
                   max_branches: int) -> list[tuple[int, list[tuple[int, ...]]] | None]:
    """:func:`_lane_chains` (all chains) of each match and horizon, the searches of those on their lane in
    one compiled pass (:func:`traffic_kernels.lane_searches`; in Python a search cost about as much as
    the rest of an object's share of the moving traffic check, measured in bench_planner)."""
    out: list[tuple[int, list[tuple[int, ...]]] | None] = [None] * len(matches)
    on_lane = [n for n, m in enumerate(matches) if m is not None and not m[2] > MATCH_HEADING_RAD]
    if not on_lane:
        return out
    rows = [(float(matches[n][0]), matches[n][1], horizons_m[n]) for n in on_lane]  # type: ignore[index]
    per_obj, chain_end, edges = kernels.lane_searches(_table(rows, 3), max_branches, index.station_flat,
                                                      index.station_off, index.succ, index.succ_off,
                                                      index.edge_dst_arr, index.edge_len_arr)
    ends, flat = [0, *chain_end.tolist()], edges.tolist()
    first = 0
    for n, (k, last) in zip(on_lane, per_obj.tolist(), strict=True):
        out[n] = (k, [tuple(flat[ends[c]:ends[c + 1]]) for c in range(first, last)])
        first = last
    return out


MATCH_HEADING_RAD = math.radians(60)  # an object more across its best lane than this is off the map


def _predicted_lines(graph: RoadGraph, obj: TrackedObject, horizon_m: float, step_m: float,
                     max_branches: int, first_only: bool) -> list[FloatArray]:
    index = _lane_index(graph)
    match = index.best_match(obj.pose, 4.0, 4.0)
    branches = _branches(graph, index, obj, match, horizon_m, step_m, max_branches, first_only)
    return [b.line(graph, step_m) for b in branches]


def predicted_paths(graph: RoadGraph, obj: TrackedObject, horizon_m: float, step_m: float = 2.0,
                    max_branches: int = 8) -> list[FloatArray]:
    """Polylines the object may follow from where it is, along its lane and all successors."""
    return _predicted_lines(graph, obj, horizon_m, step_m, max_branches, first_only=False)


def predicted_path(graph: RoadGraph, obj: TrackedObject, horizon_m: float, step_m: float = 2.0) -> FloatArray:
    """The first of :func:`predicted_paths` (the last-listed successor at every node), alone."""
    return _predicted_lines(graph, obj, horizon_m, step_m, 1, first_only=True)[0]


NEAR_SLACK_M = 1e-6  # what the prefilter adds to every radius (resampled points lie on the lines to 1e-12 m)


def conflicts_with(ego_path: FloatArray, ego_clear_time: FloatArray, graph: RoadGraph,
                   objects: Sequence[TrackedObject], horizon_s: float, conflict_radius_m: float,
                   exclude: set[int] | None = None, stop_lines_xy_m: FloatArray | None = None) -> list[Conflict]:
    """Conflict points between the ego path and every object's predicted paths.

    ``ego_clear_time[i]`` is when the ego's rear will have passed path vertex ``i``. A predicted
    path that reaches one of ``stop_lines_xy_m`` before the conflict is not a conflict: that
    vehicle must stop there first (who goes first then is the precedence rule's business).

    The result is that of measuring every predicted path (:func:`predicted_paths`) against the
    ego path. Only a path that can come within the conflict radius is measured: one whose edges
    all lie farther from every ego vertex (by the lane index's samples) and whose first segment,
    from the object to its lane, does too, has no point that close. The others are measured
    together (:func:`_first_conflicts`). An object none of whose paths would be measured, by a
    bound worked out once per ego path (:meth:`_LaneIndex.screen`), is not even searched.
    """
    stops = np.zeros((0, 2)) if stop_lines_xy_m is None else np.asarray(stop_lines_xy_m, dtype=float).reshape(-1, 2)
    todo = [obj for obj in objects if not (exclude and obj.object_id in exclude)]
    if not todo or not len(ego_path):
        return []  # (no ego vertex: no distance under any radius)
    index = _lane_index(graph)
    reach_m = conflict_radius_m + 0.5 * max(obj.width_m for obj in todo) + NEAR_SLACK_M
    near_edges = index.edges_near(ego_path, reach_m)
    box, ego_s = index.path_facts(ego_path)
    matches = index.best_matches([obj.pose for obj in todo], 4.0, 4.0)
    horizons_m = [max(max(obj.speed_mps, 0.0) * horizon_s, 2.0 * conflict_radius_m) for obj in todo]
    screened = index.screen(todo, matches, horizons_m, ego_path, box, reach_m, near_edges)
    live = [n for n, (far, _) in enumerate(screened) if not far]
    todo, matches, horizons_m = [todo[n] for n in live], [matches[n] for n in live], [horizons_m[n] for n in live]
    heads = [screened[n][1] for n in live]
    chains = _lane_searches(index, matches, horizons_m, 8)
    jobs: list[_Job] = []
    for n, obj in enumerate(todo):
        radius_m = conflict_radius_m + 0.5 * obj.width_m
        lane = chains[n]
        if lane is None:  # (on no lane: its straight line, always measured)
            jobs.append(_Job(obj, _off_map(obj, horizons_m[n], 2.0), radius_m))
            continue
        k, edge_chains = lane
        head = heads[n] is not False  # (no first segment on its edge: every path measured)
        for edges in edge_chains:
            if head or index.may_come_near(edges, near_edges):
                jobs.append(_Job(obj, _Branch((obj.pose.x_m, obj.pose.y_m), edges, k), radius_m))
    found = _first_conflicts(graph, ego_path, box, jobs, reach_m, stops)
    out: list[Conflict] = []
    for job, hit in zip(jobs, found, strict=True):
        if hit is None:
            continue
        i, other_s = hit
        obj = job.obj
        speed = max(obj.speed_mps, 0.0)
        dist = max(other_s - 0.5 * obj.length_m, 0.0)
        arrival = dist / speed if speed > 0.1 else (0.0 if dist <= conflict_radius_m else math.inf)
        out.append(Conflict(obj.object_id, float(ego_s[i]), dist, arrival, float(ego_clear_time[i])))
    return out


class _Box(NamedTuple):
    """The bounding box of a path's vertices."""

    x_lo: float
    y_lo: float
    x_hi: float
    y_hi: float

    @classmethod
    def of(cls, points: FloatArray) -> _Box:
        (x_lo, y_lo), (x_hi, y_hi) = points.min(axis=0).tolist(), points.max(axis=0).tolist()
        return cls(x_lo, y_lo, x_hi, y_hi)


@dataclass(slots=True)
class _Job:
    """One predicted path to measure against the ego path."""

    obj: TrackedObject
    branch: _Branch
    radius_m: float  # closer than this to an ego vertex is a conflict


def _first_conflict_of(ego_path: FloatArray, path: FloatArray, job: _Job, stops: FloatArray
                       ) -> tuple[int, float] | None:
    """(ego vertex, the other's distance along its path) of the first conflict along the ego path on
    one resampled path, or None (none, or the vehicle stops at a line first): the plain measurement."""
    d = np.hypot(ego_path[:, None, 0] - path[None, :, 0], ego_path[:, None, 1] - path[None, :, 1])
    close = d < job.radius_m
    if not close.any():
        return None
    i, j = np.argwhere(close)[0]
    path_s = cumulative_length(path)
    if len(stops) and _stops_first(path, j, stops, job.obj, path_s):
        return None
    return int(i), float(path_s[j])


def _together(index: _LaneIndex, job: _Job) -> bool:
    """Can :func:`_first_conflicts` measure this path with the others (a lane path with a vertex
    after the object's)? The off-map line is measured alone."""
    b = job.branch
    return b.raw is None and bool(b.edges) and b.first_vertex < len(index.chain(b.edges).xy)


def _first_conflicts(graph: RoadGraph, ego_path: FloatArray, box: _Box, jobs: list[_Job], reach_m: float,
                     stops: FloatArray) -> list[tuple[int, float] | None]:
    """:func:`_first_conflict_of` of each job's resampled path, the lane paths measured in one
    compiled pass (:func:`traffic_kernels.first_conflicts`: the points of ``_Branch.line``, only those
    within ``reach_m`` of the ego path's bounding box measured). Measured alone in numpy, a path cost
    a dozen numpy calls on a few dozen points (numpy's per-call overhead, measured in bench_planner).
    """
    out: list[tuple[int, float] | None] = [None] * len(jobs)
    index = _lane_index(graph)
    fast: list[int] = []
    edges_flat: list[int] = []
    job_i: list[tuple[int, int, int]] = []
    job_f: list[tuple[float, float, float]] = []
    for k, job in enumerate(jobs):
        if _together(index, job):
            b = job.branch
            fast.append(k)
            job_i.append((len(edges_flat), len(edges_flat) + len(b.edges), b.first_vertex))
            edges_flat += b.edges
            job_f.append((b.xy_m[0], b.xy_m[1], job.radius_m))
        else:
            out[k] = _first_conflict_of(ego_path, job.branch.line(graph, 2.0), job, stops)
    if not fast:
        return out
    x_lo, y_lo, x_hi, y_hi = box
    hits = kernels.first_conflicts(np.ascontiguousarray(ego_path, dtype=float), x_lo, y_lo, x_hi, y_hi, reach_m,
                                   np.ascontiguousarray(stops, dtype=float), index.poly_xy, index.poly_off,
                                   np.array(edges_flat, dtype=np.int64), _table(job_i, 3, np.int64),
                                   _table(job_f, 3), 2.0)
    for k, (kind, i, other_m, stop_m) in zip(fast, hits.tolist(), strict=True):
        if kind == kernels.HIT:
            obj = jobs[k].obj
            if stop_m != stop_m or not _would_stop(stop_m - 0.5 * obj.length_m, obj):  # (NaN: no stop line)
                out[k] = (int(i), other_m)
        elif kind == kernels.NO_LENGTH:
            out[k] = _first_conflict_of(ego_path, jobs[k].branch.line(graph, 2.0), jobs[k], stops)
    return out


def ego_clear_times(path_stations_m: FloatArray, v0_mps: float, accel_mps2: float, cruise_mps: float,
                    ego_length_m: float) -> FloatArray:
    """When the ego's rear passes each station, accelerating from ``v0`` to ``cruise`` (seconds)."""
    s = path_stations_m + ego_length_m
    t_acc = max(cruise_mps - v0_mps, 0.0) / accel_mps2
    s_acc = v0_mps * t_acc + 0.5 * accel_mps2 * t_acc * t_acc
    during = (-v0_mps + np.sqrt(np.maximum(v0_mps * v0_mps + 2.0 * accel_mps2 * s, 0.0))) / accel_mps2
    after = t_acc + (s - s_acc) / max(cruise_mps, 0.1)
    return np.where(s <= s_acc, during, after)


def ego_clear_time(path_station_m: float, v0_mps: float, accel_mps2: float, cruise_mps: float,
                   ego_length_m: float) -> float:
    """:func:`ego_clear_times` of one station, in the same arithmetic (numpy's per-call overhead on a
    one-element array, measured in bench_planner)."""
    s = path_station_m + ego_length_m
    t_acc = max(cruise_mps - v0_mps, 0.0) / accel_mps2
    s_acc = v0_mps * t_acc + 0.5 * accel_mps2 * t_acc * t_acc
    if s <= s_acc:
        return (-v0_mps + math.sqrt(max(v0_mps * v0_mps + 2.0 * accel_mps2 * s, 0.0))) / accel_mps2
    return t_acc + (s - s_acc) / max(cruise_mps, 0.1)


STOP_LINE_RADIUS_M = 3.0  # a predicted path this close to a stop line passes it


def _stops_first(path: FloatArray, conflict_index: int, stops: FloatArray, obj: TrackedObject,
                 path_s: FloatArray | None = None) -> bool:
    """Will this vehicle stop at a stop line before reaching the conflict?

    Yes if it stands at a line now, or a line lies more than a metre ahead of it on the way to
    the conflict and it can still stop there comfortably. A vehicle that has just pulled away
    from its line is crossing: a conflict.
    """
    ahead = path[: conflict_index + 1]
    near = np.hypot(ahead[:, None, 0] - stops[None, :, 0], ahead[:, None, 1] - stops[None, :, 1]).min(axis=1)
    k = np.flatnonzero(near < STOP_LINE_RADIUS_M)
    if not len(k):
        return False
    closest = int(k[np.argmin(near[k])])  # where the path crosses the line
    ahead_m = float((cumulative_length(path) if path_s is None else path_s)[closest]) - 0.5 * obj.length_m
    return _would_stop(ahead_m, obj)


def _would_stop(ahead_m: float, obj: TrackedObject) -> bool:
    """Will ``obj``, its front ``ahead_m`` before a stop line, stop there?"""
    v = max(obj.speed_mps, 0.0)
    if v < 0.5:
        return True
    if ahead_m <= 1.0:
        return False  # at the line and moving: it is crossing
    return v * v / (2.0 * ahead_m) <= STOP_DECEL_MPS2


STOP_DECEL_MPS2 = 3.0  # a vehicle that would need more than this to stop at its line may run it


class MovingTrafficCheck:
    """Gap acceptance with hysteresis over the conflict points (see the module docstring)."""

    def __init__(self, merge_gap_s: float = 10.0, merge_spacing_m: float = 8.0, hysteresis_s: float = 1.0,
                 horizon_s: float = 15.0, conflict_radius_m: float = 4.0, clear_margin_s: float = 3.0) -> None:
        self.merge_gap_s = merge_gap_s
        self.merge_spacing_m = merge_spacing_m
        self.clear_margin_s = clear_margin_s
        self.hysteresis_s = hysteresis_s
        self.horizon_s = horizon_s
        self.conflict_radius_m = conflict_radius_m
        self._free_since: float | None = None

    def reset(self) -> None:
        self._free_since = None

    def check(self, time_s: float, graph: RoadGraph, ego_path: FloatArray, ego_clear_time: FloatArray,
              objects: Sequence[TrackedObject], exclude: set[int] | None = None,
              stop_lines_xy_m: FloatArray | None = None, ego_entry_s: float = 0.0) -> MtcResult:
        """``ego_entry_s``: when the ego will enter the intersection from now (its gap starts there)."""
        conflicts = conflicts_with(ego_path, ego_clear_time, graph, objects, self.horizon_s,
                                   self.conflict_radius_m, exclude, stop_lines_xy_m)
        needed_s = self.merge_gap_s + max(ego_entry_s, 0.0)
        blocking = [c for c in conflicts
                    if c.other_distance_m < self.merge_spacing_m or c.other_arrival_s < needed_s
                    or c.gap_s < self.clear_margin_s]
        free = not blocking
        if free:
            self._free_since = time_s if self._free_since is None else self._free_since
        else:
            self._free_since = None
        since = self._free_since if self._free_since is not None else time_s  # (0.0 is a time, not "never")
        go = free and time_s - since >= self.hysteresis_s - 1e-9
        if blocking:
            c = min(blocking, key=lambda c: c.gap_s)
            reason = f"vehicle {c.object_id} reaches the conflict {c.other_arrival_s:.1f} s out (gap {c.gap_s:.1f} s)"
        else:
            reason = "clear" if go else "clear, holding for hysteresis"
        return MtcResult(free, go, tuple(conflicts), reason)
