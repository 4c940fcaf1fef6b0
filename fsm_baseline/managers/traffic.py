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
        self.single = {e.index for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) < 2}
        self.graph = graph

    def best_match(self, pose: Pose2D, max_distance_m: float, heading_weight_m_per_rad: float
                   ) -> tuple[int, float, float] | None:
        """(edge, station, |heading error|) of the best-scoring edge, or None if none is near."""
        if self.single:  # one-point edges: leave the odd map to the graph's own search
            matches = self.graph.nearest_edges(pose, max_distance_m, heading_weight_m_per_rad)
            return (matches[0].edge, matches[0].station_m, matches[0].heading_error_rad) if matches else None
        idx = self.tree.query_ball_point([pose.x_m, pose.y_m], r=max_distance_m + 0.5 + 1e-6)
        if not idx:
            return None
        segs = np.unique(self.tree_seg[idx])
        p = np.array([pose.x_m, pose.y_m])
        a, seg, seg_len2 = self.a[segs], self.seg[segs], self.seg_len2[segs]
        t = np.clip(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0, 1.0)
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
            heading = math.atan2(seg[k, 1], seg[k, 0])
            err = abs(wrap_angle(pose.yaw_rad - heading))
            score = d + heading_weight_m_per_rad * err
            edge = int(self.owner[segs[k]])
            if best is None or (score, edge) < (best[0], best[1]):
                best = (score, edge, float(self.cum0[segs[k]] + t[k] * math.sqrt(seg_len2[k])), err)
        return None if best is None else (best[1], best[2], best[3])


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


def _predicted_lines(graph: RoadGraph, obj: TrackedObject, horizon_m: float, step_m: float,
                     max_branches: int, first_only: bool) -> list[FloatArray]:
    index = _lane_index(graph)
    match = index.best_match(obj.pose, 4.0, 4.0)
    if match is None or match[2] > math.radians(60):
        d = np.array([math.cos(obj.pose.yaw_rad), math.sin(obj.pose.yaw_rad)])
        p0 = np.array([obj.pose.x_m, obj.pose.y_m])
        return [np.vstack([p0, p0 + d * max(horizon_m, step_m)])]  # off the map: its last motion
    edge_id, station, _ = match
    start = graph.edges[edge_id]
    s0 = index.stations.get(edge_id)
    s0 = cumulative_length(start.polyline) if s0 is None else s0
    head = np.vstack([[obj.pose.x_m, obj.pose.y_m], start.polyline[s0 >= station]])
    paths: list[FloatArray] = []
    stack: list[tuple[list[FloatArray], int, float]] = [([head], start.dst, float(start.length_m - station))]
    while stack and len(paths) < max_branches:
        parts, node, length = stack.pop()
        successors = [e for e in graph.out_edges[node]
                      if graph.edges[e].kind in (EdgeKind.LANE, EdgeKind.VIRTUAL)]
        if length >= horizon_m or not successors:
            paths.append(resample_polyline(np.vstack(parts), step_m))
            if first_only:
                return paths
            continue
        for e in successors:
            edge = graph.edges[e]
            stack.append(([*parts, edge.polyline[1:]], edge.dst, length + edge.length_m))
    for parts, _, _ in stack:
        paths.append(resample_polyline(np.vstack(parts), step_m))
    return paths


def predicted_paths(graph: RoadGraph, obj: TrackedObject, horizon_m: float, step_m: float = 2.0,
                    max_branches: int = 8) -> list[FloatArray]:
    """Polylines the object may follow from where it is, along its lane and all successors."""
    return _predicted_lines(graph, obj, horizon_m, step_m, max_branches, first_only=False)


def predicted_path(graph: RoadGraph, obj: TrackedObject, horizon_m: float, step_m: float = 2.0) -> FloatArray:
    """The first of :func:`predicted_paths` (the last-listed successor at every node), alone."""
    return _predicted_lines(graph, obj, horizon_m, step_m, 1, first_only=True)[0]


def conflicts_with(ego_path: FloatArray, ego_clear_time: FloatArray, graph: RoadGraph,
                   objects: Sequence[TrackedObject], horizon_s: float, conflict_radius_m: float,
                   exclude: set[int] | None = None, stop_lines_xy_m: FloatArray | None = None) -> list[Conflict]:
    """Conflict points between the ego path and every object's predicted paths.

    ``ego_clear_time[i]`` is when the ego's rear will have passed path vertex ``i``. A predicted
    path that reaches one of ``stop_lines_xy_m`` before the conflict is not a conflict: that
    vehicle must stop there first (who goes first then is the precedence rule's business).
    """
    out: list[Conflict] = []
    stops = np.zeros((0, 2)) if stop_lines_xy_m is None else np.asarray(stop_lines_xy_m, dtype=float).reshape(-1, 2)
    ego_s = cumulative_length(ego_path)
    for obj in objects:
        if exclude and obj.object_id in exclude:
            continue
        speed = max(obj.speed_mps, 0.0)
        reach = max(speed * horizon_s, 2.0 * conflict_radius_m)
        for path in predicted_paths(graph, obj, reach):
            d = np.hypot(ego_path[:, None, 0] - path[None, :, 0], ego_path[:, None, 1] - path[None, :, 1])
            close = d < conflict_radius_m + 0.5 * obj.width_m
            if not close.any():
                continue
            i, j = np.argwhere(close)[0]  # the first conflict along the ego path
            if len(stops) and _stops_first(path, j, stops, obj):
                continue
            other_s = cumulative_length(path)[j]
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


def _stops_first(path: FloatArray, conflict_index: int, stops: FloatArray, obj: TrackedObject) -> bool:
    """Will this vehicle stop at a stop line before reaching the conflict?

    Yes if it stands at a line now, or a line lies more than a metre ahead of it on the way to
    the conflict and it can still stop there comfortably. A vehicle that has just pulled away
    from its line is crossing: a conflict.
    """
    near = np.hypot(path[:, None, 0] - stops[None, :, 0], path[:, None, 1] - stops[None, :, 1]).min(axis=1)
    k = np.flatnonzero(near[: conflict_index + 1] < STOP_LINE_RADIUS_M)
    if not len(k):
        return False
    closest = int(k[np.argmin(near[k])])  # where the path crosses the line
    ahead_m = float(cumulative_length(path)[closest]) - 0.5 * obj.length_m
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
