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

import itertools
import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import FloatArray, cumulative_length, resample_polyline, wrap_angle
from annieway_gym.world.road_graph import MATCHABLE_KINDS, EdgeKind, RoadGraph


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
        self._near_memo: tuple[tuple[tuple[int, ...], bytes, float], set[int]] | None = None

    def best_match(self, pose: Pose2D, max_distance_m: float, heading_weight_m_per_rad: float
                   ) -> tuple[int, float, float] | None:
        """(edge, station, |heading error|) of the best-scoring edge, or None if none is near."""
        if self.single:  # one-point edges: leave the odd map to the graph's own search
            matches = self.graph.nearest_edges(pose, max_distance_m, heading_weight_m_per_rad)
            return (matches[0].edge, matches[0].station_m, matches[0].heading_error_rad) if matches else None
        idx = self.tree.query_ball_point([pose.x_m, pose.y_m], r=max_distance_m + 0.5 + 1e-6)
        if not idx:
            return None
        segs = _sorted_unique(self.tree_seg[idx])
        p = np.array([pose.x_m, pose.y_m])
        a, seg, seg_len2 = self.a[segs], self.seg[segs], self.seg_len2[segs]
        t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0), 1.0)  # np.clip's values
        closest = a + seg * t[:, None]
        dist = np.hypot(*(p - closest).T)
        # per edge its nearest segment, the first of equals (as the edge's own projection picks)
        order = np.lexsort((self.local[segs], dist, self.owner[segs]))
        owners = self.owner[segs][order]
        first = order[np.concatenate([[True], owners[1:] != owners[:-1]])]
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

    def best_matches(self, poses: Sequence[Pose2D], max_distance_m: float, heading_weight_m_per_rad: float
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
        xy = np.array([[pose.x_m, pose.y_m] for pose in poses])
        found = self.tree.query_ball_point(xy, r=max_distance_m + 0.5 + 1e-6)
        counts = [len(hits) for hits in found]
        if not sum(counts):
            return out
        n_seg = len(self.a)
        hit_who = np.repeat(np.arange(len(poses)), counts)
        hits = np.fromiter(itertools.chain.from_iterable(found), dtype=np.intp, count=sum(counts))
        keys = _sorted_unique(hit_who * n_seg + self.tree_seg[hits])
        who, segs = keys // n_seg, keys % n_seg
        p = xy[who]
        a, seg, seg_len2 = self.a[segs], self.seg[segs], self.seg_len2[segs]
        t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0), 1.0)  # np.clip's values
        closest = a + seg * t[:, None]
        dist = np.hypot(*(p - closest).T)
        # per pose and edge its nearest segment, the first of equals (as the edge's own projection picks)
        owner = self.owner[segs]
        order = np.lexsort((self.local[segs], dist, owner, who))
        pair = who[order] * self.n_edges + owner[order]
        first = order[np.concatenate([[True], pair[1:] != pair[:-1]])]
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

    def successors(self, node: int) -> list[int]:
        """The lane and connector edges out of ``node``, in the graph's order."""
        out = self._successors.get(node)
        if out is None:
            out = self._successors[node] = [e for e in self.graph.out_edges[node]
                                            if self.graph.edges[e].kind in (EdgeKind.LANE, EdgeKind.VIRTUAL)]
        return out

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
        joining segment is no edge's, and the answer is yes.
        """
        for k, e in enumerate(edges):
            if e in near or (k and not self._seamless(edges[k - 1], e)):
                return True
        return False

    def _seamless(self, prev: int, nxt: int) -> bool:
        key = (prev, nxt)
        same = self._joins.get(key)
        if same is None:
            a, b = self.graph.edges[prev].polyline, self.graph.edges[nxt].polyline
            same = self._joins[key] = bool(len(a) and len(b) and np.array_equal(a[-1], b[0]) and nxt in self.stations)
        return same


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    """``np.unique`` of a 1-d integer array (sorted, each value once)."""
    v = np.sort(values)
    return v[np.concatenate([[True], v[1:] != v[:-1]])] if len(v) else v


_INDEX: dict[int, tuple[weakref.ref[RoadGraph], _LaneIndex]] = {}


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

    Its vertices: the object's position ``xy``, the vertices of its edge ``edges[0]`` from index
    ``first_vertex`` on, then each further edge's polyline without its first vertex. ``raw`` marks
    the off-map line (``xy`` and a point along the object's heading), which is used as it is.
    """

    xy: FloatArray
    edges: tuple[int, ...]
    first_vertex: int = 0
    raw: FloatArray | None = None

    def line(self, graph: RoadGraph, step_m: float) -> FloatArray:
        if self.raw is not None:
            return self.raw
        polylines = [graph.edges[e].polyline for e in self.edges]
        parts = [self.xy[None, :], polylines[0][self.first_vertex:], *(line[1:] for line in polylines[1:])]
        return resample_polyline(np.vstack(parts), step_m)


def _branches(graph: RoadGraph, index: _LaneIndex, obj: TrackedObject, match: tuple[int, float, float] | None,
              horizon_m: float, step_m: float, max_branches: int, first_only: bool) -> list[_Branch]:
    """The paths of :func:`predicted_paths`, in its order, not yet resampled (``match``: the object's
    :meth:`_LaneIndex.best_match` with 4 m and 4 m/rad)."""
    p0 = np.array([obj.pose.x_m, obj.pose.y_m])
    if match is None or match[2] > math.radians(60):
        d = np.array([math.cos(obj.pose.yaw_rad), math.sin(obj.pose.yaw_rad)])
        return [_Branch(p0, (), raw=np.vstack([p0, p0 + d * max(horizon_m, step_m)]))]  # its last motion
    edge_id, station, _ = match
    start = graph.edges[edge_id]
    s0 = index.stations.get(edge_id)
    s0 = cumulative_length(start.polyline) if s0 is None else s0
    k = int(np.searchsorted(s0, station, side="left"))  # the vertices at or past the station (s0 ascends)
    edge_length = index.edge_length
    out: list[_Branch] = []
    stack: list[tuple[tuple[int, ...], float]] = [((edge_id,), float(start.length_m - station))]
    while stack and len(out) < max_branches:
        edges, length = stack.pop()
        successors = index.successors(index.edge_dst[edges[-1]])
        if length >= horizon_m or not successors:
            out.append(_Branch(p0, edges, k))
            if first_only:
                return out
            continue
        for e in successors:
            stack.append(((*edges, e), length + edge_length[e]))
    out.extend(_Branch(p0, edges, k) for edges, _ in stack)
    return out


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


def _segment_distances(a: FloatArray, b: FloatArray, points: FloatArray) -> FloatArray:
    """Distance of each of ``points`` (M, 2) to each segment ``a[n]``-``b[n]`` (N, 2): (N, M)."""
    ab = b - a
    len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    rel = points[None, :, :] - a[:, None, :]
    t = np.clip(np.einsum("nmj,nj->nm", rel, ab) / len2[:, None], 0.0, 1.0)
    return np.hypot(rel[..., 0] - t * ab[:, None, 0], rel[..., 1] - t * ab[:, None, 1])


NEAR_SLACK_M = 1e-6  # what the prefilter adds to every radius (resampled points lie on the lines to 1e-12 m)


def conflicts_with(ego_path: FloatArray, ego_clear_time: FloatArray, graph: RoadGraph,
                   objects: Sequence[TrackedObject], horizon_s: float, conflict_radius_m: float,
                   exclude: set[int] | None = None, stop_lines_xy_m: FloatArray | None = None) -> list[Conflict]:
    """Conflict points between the ego path and every object's predicted paths.

    ``ego_clear_time[i]`` is when the ego's rear will have passed path vertex ``i``. A predicted
    path that reaches one of ``stop_lines_xy_m`` before the conflict is not a conflict: that
    vehicle must stop there first (who goes first then is the precedence rule's business).

    The result is that of measuring every predicted path (:func:`predicted_paths`) against the
    ego path. Only a path that can come within the conflict radius is resampled and measured: one
    whose edges all lie farther from every ego vertex (by the lane index's samples) and whose
    first segment, from the object to its lane, does too, has no point that close.
    """
    out: list[Conflict] = []
    stops = np.zeros((0, 2)) if stop_lines_xy_m is None else np.asarray(stop_lines_xy_m, dtype=float).reshape(-1, 2)
    todo = [obj for obj in objects if not (exclude and obj.object_id in exclude)]
    if not todo or not len(ego_path):
        return out  # (no ego vertex: no distance under any radius)
    ego_s = cumulative_length(ego_path)
    index = _lane_index(graph)
    matches = index.best_matches([obj.pose for obj in todo], 4.0, 4.0)
    reach_m = conflict_radius_m + 0.5 * max(obj.width_m for obj in todo) + NEAR_SLACK_M
    near_edges = index.edges_near(ego_path, reach_m)
    branches = []
    for obj, match in zip(todo, matches, strict=True):
        speed = max(obj.speed_mps, 0.0)
        reach = max(speed * horizon_s, 2.0 * conflict_radius_m)
        branches.append(_branches(graph, index, obj, match, reach, 2.0, 8, False))
    # the first segment of each object's paths (shared by all of them): exactly how near it comes
    heads, ends = [], []
    for n, bs in enumerate(branches):
        b = bs[0]
        line = graph.edges[b.edges[0]].polyline if b.edges else None
        if b.raw is None and line is not None and b.first_vertex < len(line):
            heads.append(n)
            ends.append(line[b.first_vertex])
    head_near: dict[int, bool] = {}
    if heads:
        starts = np.array([branches[n][0].xy for n in heads])
        gap = _segment_distances(starts, np.array(ends), ego_path).min(axis=1)
        head_near = dict(zip(heads, (gap < reach_m).tolist(), strict=True))
    for n, obj in enumerate(todo):
        speed = max(obj.speed_mps, 0.0)
        for branch in branches[n]:
            if not (branch.raw is not None or head_near.get(n, True) or index.may_come_near(branch.edges, near_edges)):
                continue
            path = branch.line(graph, 2.0)
            d = np.hypot(ego_path[:, None, 0] - path[None, :, 0], ego_path[:, None, 1] - path[None, :, 1])
            close = d < conflict_radius_m + 0.5 * obj.width_m
            if not close.any():
                continue
            i, j = np.argwhere(close)[0]  # the first conflict along the ego path
            path_s = cumulative_length(path)
            if len(stops) and _stops_first(path, j, stops, obj, path_s):
                continue
            other_s = path_s[j]
            dist = max(float(other_s) - 0.5 * obj.length_m, 0.0)
            arrival = dist / speed if speed > 0.1 else (0.0 if dist <= conflict_radius_m else math.inf)
            out.append(Conflict(obj.object_id, float(ego_s[i]), dist, arrival, float(ego_clear_time[i])))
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
