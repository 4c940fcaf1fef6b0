"""The numpy forms the compiled lane match, lane search and conflict search replaced, kept as they
ran (``fsm_baseline/managers/traffic_kernels.py``'s tests check the kernels against them)."""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence

import numpy as np

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import FloatArray, wrap_angle
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.managers.traffic import (
    MATCH_HEADING_RAD,
    NEAR_SLACK_M,
    REACH_SLACK_M,
    STOP_LINE_RADIUS_M,
    _Box,
    _Branch,
    _first_conflict_of,
    _Job,
    _lane_index,
    _LaneIndex,
    _least_per_run,
    _resample_at,
    _together,
    _would_stop,
)

_NO_LENGTH = np.zeros(1)  # (before a line's first vertex)


def best_match_of(index: _LaneIndex, pose: Pose2D, max_distance_m: float, heading_weight_m_per_rad: float
                  ) -> tuple[int, float, float] | None:
    """``_LaneIndex.best_match``'s lane match from the candidates of the point's square, in numpy."""
    if index.single:  # one-point edges: leave the odd map to the graph's own search
        matches = index.graph.nearest_edges(pose, max_distance_m, heading_weight_m_per_rad)
        return (matches[0].edge, matches[0].station_m, matches[0].heading_error_rad) if matches else None
    segs = index.cell_segments(pose.x_m, pose.y_m, max_distance_m)
    if not len(segs):
        return None
    p = np.array([pose.x_m, pose.y_m])
    a, seg, seg_len2 = index.a[segs], index.seg[segs], index.seg_len2[segs]
    t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0), 1.0)  # np.clip's values
    closest = a + seg * t[:, None]
    dist = np.hypot(*(p - closest).T)
    # per edge its nearest segment, the first of equals (as the edge's own projection picks)
    first = _least_per_run(index.owner[segs], dist)
    best: tuple[float, int, float, float] | None = None
    for k in first.tolist():
        d = float(dist[k])
        if d > max_distance_m:
            continue
        err = abs(wrap_angle(pose.yaw_rad - float(index.heading[segs[k]])))
        score = d + heading_weight_m_per_rad * err
        edge = int(index.owner[segs[k]])
        if best is None or (score, edge) < (best[0], best[1]):
            best = (score, edge, float(index.cum0[segs[k]] + t[k] * math.sqrt(seg_len2[k])), err)
    return None if best is None else (best[1], best[2], best[3])


def best_matches_of(index: _LaneIndex, poses: Sequence[Pose2D], max_distance_m: float, heading_weight_m_per_rad: float
                    ) -> list[tuple[int, float, float] | None]:
    """:meth:`best_match` of each pose, the segments of all of them measured in one pass.

    The arithmetic per pose and segment is the single-pose one, element by element, so each
    answer is the one :meth:`best_match` gives for that pose alone.
    """
    out: list[tuple[int, float, float] | None] = [None] * len(poses)
    if not poses:
        return out
    if index.single:  # one-point edges: leave the odd map to the graph's own search
        for n, pose in enumerate(poses):
            matches = index.graph.nearest_edges(pose, max_distance_m, heading_weight_m_per_rad)
            out[n] = (matches[0].edge, matches[0].station_m, matches[0].heading_error_rad) if matches else None
        return out
    found = [index.cell_segments(pose.x_m, pose.y_m, max_distance_m) for pose in poses]
    counts = [len(hits) for hits in found]
    if not sum(counts):
        return out
    xy = np.array([[pose.x_m, pose.y_m] for pose in poses])
    who, segs = np.repeat(np.arange(len(poses)), counts), np.concatenate(found)
    p = xy[who]
    a, seg, seg_len2 = index.a[segs], index.seg[segs], index.seg_len2[segs]
    t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0), 1.0)  # np.clip's values
    closest = a + seg * t[:, None]
    dist = np.hypot(*(p - closest).T)
    # per pose and edge its nearest segment, the first of equals (as the edge's own projection picks)
    owner = index.owner[segs]
    first = _least_per_run(who * index.n_edges + owner, dist)
    first = first[dist[first] <= max_distance_m]
    if not len(first):
        return out
    # the score of each (pose, edge), then per pose the least (score, edge)
    yaw = np.array([pose.yaw_rad for pose in poses])
    err = np.abs((yaw[who[first]] - index.heading[segs[first]] + math.pi) % (2.0 * math.pi) - math.pi)
    score = dist[first] + heading_weight_m_per_rad * err
    pick = np.lexsort((owner[first], score, who[first]))
    w = who[first][pick]
    pick = pick[np.concatenate([[True], w[1:] != w[:-1]])]
    k = first[pick]
    station = index.cum0[segs[k]] + t[k] * np.sqrt(seg_len2[k])
    for n, e, st, er in zip(who[k].tolist(), owner[k].tolist(), station.tolist(), err[pick].tolist(), strict=True):
        out[n] = (e, st, er)
    return out


def stays_far(index: _LaneIndex, obj: TrackedObject, match: tuple[int, float, float] | None, horizon_m: float,
              box: _Box, far_m: float, near: set[int]) -> bool:
    """Is it sure, from its lane match alone, that ``conflicts_with`` measures no path of ``obj``?

    Yes when the object is on its lane (``_lane_chains`` gives chains), the lane search from its
    edge stops before a step that may come near (:meth:`lane_reach`, with a margin far above the
    rounding of the length sums: no chain passes :meth:`may_come_near`), and the first segment
    of its lane paths, from it to its edge's vertex, lies outside the ego path's ``box`` grown by
    ``far_m`` (``_heads_near``'s own test, which then says "not near"). Then no path of it is
    measured, and the lane search itself can be left out.
    """
    if match is None or match[2] > MATCH_HEADING_RAD:
        return False
    edge, station, _ = match
    if not index.lane_reach(near)[edge] >= horizon_m + index.station_excess_m + REACH_SLACK_M:
        return False
    line = index.graph.edges[edge].polyline
    k = index.first_vertex_at(edge, station)
    if k >= len(line):  # (no first segment on its edge: ``_heads_near`` measures every path)
        return False
    x0, y0 = obj.pose.x_m, obj.pose.y_m
    x1, y1 = line[k].tolist()
    x_lo, y_lo, x_hi, y_hi = box
    return (max(x0, x1) < x_lo - far_m or min(x0, x1) > x_hi + far_m or max(y0, y1) < y_lo - far_m
            or min(y0, y1) > y_hi + far_m)


def branch_line(self: _Branch, graph: RoadGraph, step_m: float) -> FloatArray:
    """The path resampled every ``step_m`` (``resample_polyline``'s points); the off-map line as it is."""
    if self.raw is not None:
        return self.raw
    chain = _lane_index(graph).chain(self.edges)
    points = np.concatenate((np.array([self.xy_m]), chain.xy[self.first_vertex:]))
    if len(points) < 2:
        return points.copy()
    d = points[1] - points[0]
    s = np.concatenate(((0.0, np.hypot(d[0], d[1])), chain.h[self.first_vertex:])).cumsum()
    return _resample_at(points, s, step_m)


def first_conflicts(graph: RoadGraph, ego_path: FloatArray, box: _Box, jobs: list[_Job], reach_m: float,
                     stops: FloatArray) -> list[tuple[int, float] | None]:
    """:func:`_first_conflict_of` of each job's resampled path, the paths measured in one pass.

    The paths' points are those of ``_Branch.line``, made for all paths at once
    (:class:`_Resampled`). Only the points within ``reach_m`` of the ego path's bounding box can be
    that close to an ego vertex: only those are measured. Measured alone, a path cost a dozen numpy
    calls on a few dozen points (numpy's per-call overhead, measured in bench_planner); here the
    calls serve all paths.
    """
    out: list[tuple[int, float] | None] = [None] * len(jobs)
    index = _lane_index(graph)
    fast = []
    for k, job in enumerate(jobs):
        if _together(index, job):
            fast.append(k)
        else:
            out[k] = _first_conflict_of(ego_path, branch_line(job.branch, graph, 2.0), job, stops)
    if not fast:
        return out
    chains = [index.chain(jobs[k].branch.edges) for k in fast]
    firsts_v = [jobs[k].branch.first_vertex for k in fast]
    starts = np.array([jobs[k].branch.xy_m for k in fast])
    d = np.concatenate([c.xy[v:v + 1] for c, v in zip(chains, firsts_v, strict=True)]) - starts
    head_m = np.hypot(d[:, 0], d[:, 1])  # each path's first segment, from the object to its lane
    parts: list[FloatArray] = []
    lengths: list[FloatArray] = []
    sizes = []
    for r, (c, v) in enumerate(zip(chains, firsts_v, strict=True)):
        parts += (starts[r:r + 1], c.xy[v:])
        lengths += (_NO_LENGTH, head_m[r:r + 1], c.h[v:])
        sizes.append(len(c.xy) - v + 1)
    lines = Resampled(np.concatenate(parts), np.concatenate(lengths), sizes, 2.0)
    pts = lines.points
    x_lo, y_lo, x_hi, y_hi = box
    px, py = pts[:, 0], pts[:, 1]
    cand = np.flatnonzero((px >= x_lo - reach_m) & (px <= x_hi + reach_m) & (py >= y_lo - reach_m)
                          & (py <= y_hi + reach_m))
    firsts: dict[int, tuple[int, int]] = {}  # line -> (ego vertex, path point) of its first conflict
    if len(cand):
        radius = np.array([jobs[k].radius_m for k in fast])
        d = np.hypot(ego_path[None, :, 0] - px[cand, None], ego_path[None, :, 1] - py[cand, None])
        rows, cols = np.nonzero(d < radius[lines.row[cand]][:, None])
        if len(rows):
            who, m = lines.row[cand[rows]], lines.m[cand[rows]]
            order = np.lexsort((m, cols, who))  # per line the least (ego vertex, point)
            w = who[order]
            first = order[np.concatenate(([True], w[1:] != w[:-1]))]
            firsts = {r: (i, j) for r, i, j in zip(who[first].tolist(), cols[first].tolist(), m[first].tolist(),
                                                   strict=True)}
    if firsts:
        d = pts[1:] - pts[:-1]
        h = np.hypot(d[:, 0], d[:, 1]).tolist()  # (between two lines: unused)
        near_stop = np.hypot(px[:, None] - stops[None, :, 0], py[:, None] - stops[None, :, 1]).min(axis=1).tolist() \
            if len(stops) else []
        for r, (i, j) in firsts.items():
            if lines.bad[r]:
                continue
            a = lines.start[r]
            path_s = [0.0, *itertools.accumulate(h[a:a + j])]  # cumulative_length's, up to the conflict
            if not (len(stops) and stops_first_by(path_s, near_stop[a:a + j + 1], jobs[fast[r]].obj)):
                out[fast[r]] = (i, path_s[-1])
    for r, k in enumerate(fast):
        if lines.bad[r]:
            out[k] = _first_conflict_of(ego_path, branch_line(jobs[k].branch, graph, 2.0), jobs[k], stops)
    return out


class Resampled:
    """The resampled points (:func:`resample`'s) of unresampled lines laid end to end.

    Line ``r`` has ``sizes[r]`` vertices from ``offset[r]`` in ``xy``. Its arc lengths ``s`` are
    ``cumulative_length``'s (the sequential sums of ``np.hypot`` of the vertex differences, one
    cumsum per line). Its resampled points are at the stations
    ``m * (length / n)``, the last one the length (``linspace``'s), from ``start[r]`` in ``points``;
    point ``p`` is number ``m[p]`` of line ``row[p]``. The coordinates are np.interp's:
    ``slope * (x - s[j]) + f[j]`` with ``j`` the last vertex at or before the station, or ``f[j]``
    at a vertex and at the line's end. ``bad[r]``: the line has no length (resample keeps its
    vertices; not made here).
    """

    def __init__(self, xy: FloatArray, h: FloatArray, sizes: list[int], step_m: float) -> None:
        """``h[v]``: the length of the segment that ends at vertex ``v`` (``np.hypot`` of the
        difference), 0 at each line's first vertex."""
        n_lines = len(sizes)
        offset = [0, *itertools.accumulate(sizes)][:-1]
        lines_s = [h[o:o + k].cumsum() for o, k in zip(offset, sizes, strict=True)]  # (sequential sums)
        s = np.concatenate(lines_s)
        last = np.array(offset) + np.array(sizes) - 1
        length = s[last]
        n = np.maximum(np.ceil(length / step_m), 1.0).astype(np.intp)
        step = length / n
        self.bad = (~(step > 0.0)).tolist()
        counts = (n + 1).tolist()
        self.start = [0, *itertools.accumulate(counts)][:-1]
        row = self.row = np.repeat(np.arange(n_lines), counts)
        m = self.m = np.arange(len(row)) - np.repeat(self.start, counts)
        x = m * step[row]
        ends = np.array(self.start) + n
        x[ends] = length
        # np.interp's search, per line: the last vertex at or before each station
        j = np.concatenate([line_s.searchsorted(x[a:a + c], "right") + (o - 1) for line_s, o, a, c in
                            zip(lines_s, offset, self.start, counts, strict=True)])
        j[ends] = last  # (the end: np.interp's last vertex, duplicates or not)
        at_vertex = s[j] == x
        at_vertex[ends] = True
        j0 = np.minimum(j, last[row] - 1)
        ds = np.where(at_vertex, 1.0, s[j0 + 1] - s[j0])  # (at a vertex the slope is not used)
        f0 = xy[j0]
        slope = (xy[j0 + 1] - f0) / ds[:, None]
        self.points = np.where(at_vertex[:, None], xy[j], slope * (x - s[j0])[:, None] + f0)


def stops_first_by(path_s_m: list[float], near_stop_m: list[float], obj: TrackedObject) -> bool:
    """:func:`_stops_first` from the path's arc lengths and each point's distance to the nearest
    stop line, for the points up to the conflict."""
    k = [t for t, d in enumerate(near_stop_m) if d < STOP_LINE_RADIUS_M]
    if not k:
        return False
    closest = min(k, key=near_stop_m.__getitem__)  # the first of equals, as np.argmin
    return _would_stop(path_s_m[closest] - 0.5 * obj.length_m, obj)


def heads_near(graph: RoadGraph, ego_path: FloatArray, box: _Box, objects: list[TrackedObject],
                chains: list[tuple[int, list[tuple[int, ...]]] | None], reach_m: float) -> dict[int, bool]:
    """Per object (its index in ``objects``): does the first segment of its lane paths, from it to
    its lane (shared by all of them), come within ``reach_m`` of an ego vertex? Absent: no such segment.

    A segment farther than ``reach_m`` from the ego path's bounding box along x or y is not near
    (no distance measured); the others are measured exactly.
    """
    x_lo, y_lo, x_hi, y_hi = box
    far_m = reach_m + NEAR_SLACK_M  # (a margin far above the rounding of the box sums)
    out: dict[int, bool] = {}
    heads, starts, ends = [], [], []
    for n, lane in enumerate(chains):
        if lane is None:
            continue
        k, edge_chains = lane
        line = graph.edges[edge_chains[0][0]].polyline
        if k < len(line):
            x0, y0 = objects[n].pose.x_m, objects[n].pose.y_m
            x1, y1 = line[k].tolist()
            if (max(x0, x1) < x_lo - far_m or min(x0, x1) > x_hi + far_m or max(y0, y1) < y_lo - far_m
                    or min(y0, y1) > y_hi + far_m):
                out[n] = False
                continue
            heads.append(n)
            starts.append((x0, y0))
            ends.append((x1, y1))
    if heads:
        gap = segment_distances(np.array(starts), np.array(ends), ego_path).min(axis=1)
        out.update(zip(heads, (gap < reach_m).tolist(), strict=True))
    return out


def segment_distances(a: FloatArray, b: FloatArray, points: FloatArray) -> FloatArray:
    """Distance of each of ``points`` (M, 2) to each segment ``a[n]``-``b[n]`` (N, 2): (N, M)."""
    ab = b - a
    len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    rel = points[None, :, :] - a[:, None, :]
    t = np.clip(np.einsum("nmj,nj->nm", rel, ab) / len2[:, None], 0.0, 1.0)
    return np.hypot(rel[..., 0] - t * ab[:, None, 0], rel[..., 1] - t * ab[:, None, 1])


def lane_reach(index: _LaneIndex, near: set[int]) -> list[float]:
    """Per edge ``e``: the least summed length of the edges a lane path from ``e`` passes (after
    ``e``, before the step) on its way to a step :meth:`may_come_near` counts (an edge of ``near``,
    or a joining segment that is no edge's); -1.0 for an edge of ``near``, inf where there is none.

    A lane search (:func:`_lane_chains`) adds an edge only while the lengths before it sum to less
    than its horizon, ``e``'s own length left counted (not below ``-station_excess_m``): a search
    from ``e`` with a horizon at most this value less that excess finds no chain that may come
    near. One reverse Dijkstra per ``near`` set (the ego path waiting at its line keeps it).
    """
    edge_length, edge_dst = index.edge_length, index.edge_dst
    preds: list[list[int]] = [[] for _ in range(index.n_edges)]
    for p in range(index.n_edges):
        for e in index.successors(edge_dst[p]):
            preds[e].append(p)
    need = [math.inf] * index.n_edges
    if min(edge_length, default=0.0) < 0.0:  # (no bound from negative lengths)
        need = [-1.0] * index.n_edges
    else:
        heap: list[tuple[float, int]] = []
        for p in range(index.n_edges):
            if p in near:
                need[p] = -1.0
            elif any(e in near or not index._seamless(p, e) for e in index.successors(edge_dst[p])):
                need[p] = 0.0
                heap.append((0.0, p))
        heapq.heapify(heap)
        while heap:
            d, e = heapq.heappop(heap)
            if d > need[e]:
                continue
            for p in preds[e]:
                via = edge_length[e] + d
                if via < need[p]:
                    need[p] = via
                    heapq.heappush(heap, (via, p))
    return need
