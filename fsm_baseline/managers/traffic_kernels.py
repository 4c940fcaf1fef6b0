"""Compiled loops of the moving traffic check and the lane search.

Every cycle matches each tracked object to its lane (tens of candidate segments each), screens out
the objects whose lane search cannot reach the ego path, searches the lanes of the others and
resamples and measures their predicted paths (a few dozen vertices each). In numpy and Python these
cost a dozen calls or a loop each on small arrays, mostly per-call overhead (about 0.15 ms per lane
search, most of a moving traffic check's 0.9 ms, measured in bench_planner's closed loop); compiled
with numba, each stage is one call of a few µs for all objects, most of it the call. The lane
reach's reverse Dijkstra (once per ego path) is compiled too.

numba compiles without fast-math, so every operation is the IEEE operation of the numpy form it
replaces, in the same order: the projection ``min(max(((p - a) . s) / |s|^2, 0), 1)``, ``hypot``
(numba's ``math.hypot`` is libm's ``hypot``, as numpy's ``np.hypot``; Python's own ``math.hypot``
rounds differently), the angle wrap (float ``%`` with Python's and numpy's sign rule), and
``np.interp``'s ``slope * (x - xp[j]) + fp[j]``. Ties go to the element the numpy form picks (the
first nearest segment of an edge, the lower edge of equal scores). The results are the same floats:
``tests/fsm_baseline/managers/test_traffic_kernels.py`` checks each kernel against that form
(``tests/fsm_baseline/managers/traffic_reference.py``). Poses that are not finite never reach the
kernels (the numpy form's NaN rules stay with the numpy form).

The kernels are compiled on first use and cached next to this file (``cache=True``); :func:`warm_up`
compiles or loads them all, for a runtime to call before it engages.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit

from fsm_baseline.geometry_kernels import surely_farther

# rows of the per-segment float table ``seg_f`` (:class:`~fsm_baseline.managers.traffic._LaneIndex`)
AX, AY, SX, SY, LEN2, HEADING, CUM0 = range(7)


@njit(cache=True)
def _match_one(x_m: float, y_m: float, yaw_rad: float, seg_f: np.ndarray, owner: np.ndarray,
               segs: np.ndarray, lo: int, hi: int, max_distance_m: float, heading_weight_m_per_rad: float
               ) -> tuple[int, float, float]:
    """(edge, station, |heading error|) of the best-scoring edge among candidate segments
    ``segs[lo:hi]`` (ascending), edge -1 if none is within ``max_distance_m``.

    Per edge (a run of equal owners) its first nearest segment; among the edges within the distance
    the least ``distance + weight * |heading error|``, the lower edge of equals (the runs ascend).
    """
    best_score = np.inf
    best_edge = -1
    best_station = 0.0
    best_err = 0.0
    within_sq = max_distance_m * max_distance_m
    k = lo
    while k < hi:
        edge = owner[segs[k]]
        run_d = run_sq = np.inf
        run_seg = -1
        run_t = 0.0
        while k < hi and owner[segs[k]] == edge:
            j = segs[k]
            sx = seg_f[SX, j]
            sy = seg_f[SY, j]
            t = ((x_m - seg_f[AX, j]) * sx + (y_m - seg_f[AY, j]) * sy) / seg_f[LEN2, j]
            t = t if not t < 0.0 else 0.0  # np.maximum(t, 0.0), NaN kept
            t = t if not t > 1.0 else 1.0  # np.minimum(t, 1.0)
            ex, ey = x_m - (seg_f[AX, j] + sx * t), y_m - (seg_f[AY, j] + sy * t)
            k += 1
            # a segment surely beyond the distance, or surely farther than the run's nearest so far, is
            # neither the nearest of an edge within the distance nor tied with it: its hypot is not needed
            sq = ex * ex + ey * ey
            if surely_farther(sq, run_sq if run_sq < within_sq else within_sq):
                continue
            d = math.hypot(ex, ey)
            if d < run_d:
                run_d, run_sq, run_seg, run_t = d, sq, j, t
        if run_seg < 0 or not run_d <= max_distance_m:
            continue
        err = abs((yaw_rad - seg_f[HEADING, run_seg] + math.pi) % (2.0 * math.pi) - math.pi)
        score = run_d + heading_weight_m_per_rad * err
        if score < best_score:
            best_score = score
            best_edge = edge
            best_station = seg_f[CUM0, run_seg] + run_t * math.sqrt(seg_f[LEN2, run_seg])
            best_err = err
    return best_edge, best_station, best_err


@njit(cache=True)
def grid_cells(seg_cells: np.ndarray, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """The segments of each square of an ``nx`` by ``ny`` grid (square ``cx * ny + cy``), ascending:
    segment ``j`` lies in the squares ``seg_cells[j, 0] <= cx <= seg_cells[j, 1]``,
    ``seg_cells[j, 2] <= cy <= seg_cells[j, 3]``. (start of each square's run (nx * ny + 1), segments.)"""
    count = np.zeros(nx * ny + 1, dtype=np.int64)
    for j in range(len(seg_cells)):
        for cx in range(seg_cells[j, 0], seg_cells[j, 1] + 1):
            for cy in range(seg_cells[j, 2], seg_cells[j, 3] + 1):
                count[cx * ny + cy + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    segs = np.empty(start[-1], dtype=np.int64)
    for j in range(len(seg_cells)):
        for cx in range(seg_cells[j, 0], seg_cells[j, 1] + 1):
            for cy in range(seg_cells[j, 2], seg_cells[j, 3] + 1):
                c = cx * ny + cy
                segs[fill[c]] = j
                fill[c] += 1
    return start, segs


@njit(cache=True)
def _cell_of(x_m: float, y_m: float, grid_f: np.ndarray) -> int:
    """The square of the point in the grid (``grid_f``: x0, y0, square size, nx, ny), -1 outside it."""
    fx = (x_m - grid_f[0]) / grid_f[2]
    fy = (y_m - grid_f[1]) / grid_f[2]
    if not (fx >= 0.0 and fx < grid_f[3] and fy >= 0.0 and fy < grid_f[4]):
        return -1
    return int(fx) * int(grid_f[4]) + int(fy)


@njit(cache=True)
def grid_matches(poses: np.ndarray, seg_f: np.ndarray, owner: np.ndarray, grid_f: np.ndarray,
                 grid_start: np.ndarray, grid_segs: np.ndarray, max_distance_m: float,
                 heading_weight_m_per_rad: float) -> np.ndarray:
    """:func:`_match_one` of each pose (rows x, y, yaw; finite) over the segments of its grid square
    (every segment within the grid's reach of the point, and more): rows (edge or -1, station,
    |heading error|). The same answer as over any other candidates that hold every segment within
    ``max_distance_m``: the first nearest segment of an edge within the distance is among them."""
    out = np.empty((len(poses), 3))
    for n in range(len(poses)):
        c = _cell_of(poses[n, 0], poses[n, 1], grid_f)
        e, s, err = -1, 0.0, 0.0
        if c >= 0:
            e, s, err = _match_one(poses[n, 0], poses[n, 1], poses[n, 2], seg_f, owner, grid_segs, grid_start[c],
                                   grid_start[c + 1], max_distance_m, heading_weight_m_per_rad)
        out[n, 0] = e
        out[n, 1] = s
        out[n, 2] = err
    return out


@njit(cache=True)
def grid_match(x_m: float, y_m: float, yaw_rad: float, seg_f: np.ndarray, owner: np.ndarray, grid_f: np.ndarray,
               grid_start: np.ndarray, grid_segs: np.ndarray, max_distance_m: float,
               heading_weight_m_per_rad: float) -> tuple[int, float, float]:
    """:func:`grid_matches` of one pose."""
    c = _cell_of(x_m, y_m, grid_f)
    if c < 0:
        return -1, 0.0, 0.0
    return _match_one(x_m, y_m, yaw_rad, seg_f, owner, grid_segs, grid_start[c], grid_start[c + 1],
                      max_distance_m, heading_weight_m_per_rad)


@njit(cache=True)
def best_match(x_m: float, y_m: float, yaw_rad: float, seg_f: np.ndarray, owner: np.ndarray, segs: np.ndarray,
               max_distance_m: float, heading_weight_m_per_rad: float) -> tuple[int, float, float]:
    """:func:`_match_one` of one pose over all of ``segs``."""
    return _match_one(x_m, y_m, yaw_rad, seg_f, owner, segs, 0, len(segs), max_distance_m,
                      heading_weight_m_per_rad)


@njit(cache=True)
def best_matches(poses: np.ndarray, seg_f: np.ndarray, owner: np.ndarray, segs: np.ndarray, bounds: np.ndarray,
                 max_distance_m: float, heading_weight_m_per_rad: float) -> np.ndarray:
    """:func:`_match_one` of each pose (rows x, y, yaw) over its candidates ``segs[bounds[n]:bounds[n + 1]]``:
    rows (edge or -1, station, |heading error|)."""
    out = np.empty((len(poses), 3))
    for n in range(len(poses)):
        e, s, err = _match_one(poses[n, 0], poses[n, 1], poses[n, 2], seg_f, owner, segs, bounds[n], bounds[n + 1],
                               max_distance_m, heading_weight_m_per_rad)
        out[n, 0] = e
        out[n, 1] = s
        out[n, 2] = err
    return out


# columns of the per-job tables of :func:`first_conflicts`
JOB_LO, JOB_HI, JOB_FIRST_VERTEX = range(3)  # ``job_i``: its edges ``job_edges[lo:hi]``, its first vertex
JOB_X, JOB_Y, JOB_RADIUS = range(3)  # ``job_f``: the object's position, the conflict radius
# columns of its answer: the kind of answer, the ego vertex, the other's distance along its path to the
# conflict, its distance along its path to the stop line it passes first (NaN: none)
HIT_KIND, HIT_EGO_VERTEX, HIT_OTHER_M, HIT_STOP_M = range(4)
NO_HIT, HIT, NO_LENGTH, NO_STEP = 0.0, 1.0, 2.0, 3.0  # (first_conflicts leaves a path without length to the caller)
STOP_LINE_RADIUS_M = 3.0  # (traffic.STOP_LINE_RADIUS_M)
FAR_MARGIN = 1e-9  # a squared distance this much above a squared radius is surely beyond it (rounding ~1e-16)


@njit(cache=True)
def _interp_at(x: float, s: np.ndarray, f: np.ndarray, j: int) -> float:
    """``np.interp(x, s, f)`` with ``j`` the last index of ``s`` at or before ``x`` (``x`` in ``s``'s range)."""
    if j >= len(s) - 1 or s[j] == x:
        return f[j]
    slope = (f[j + 1] - f[j]) / (s[j + 1] - s[j])
    v = slope * (x - s[j]) + f[j]
    if np.isnan(v):  # (numpy's second try, from the right end of the segment)
        v = slope * (x - s[j + 1]) + f[j + 1]
        if np.isnan(v) and f[j] == f[j + 1]:
            v = f[j]
    return v


@njit(cache=True)
def lane_line(x_m: float, y_m: float, chain_xy: np.ndarray, first_vertex: int, step_m: float) -> np.ndarray:
    """``_Branch.line``'s resampled path: the object's position, then ``chain_xy[first_vertex:]``
    (at least one vertex), resampled every ``step_m`` as ``_resample_at`` does.

    Its vertices as they are where the path has no length; an empty (0, 2) array where the step
    vanishes (``resample_polyline``'s other arithmetic, left to the caller).
    """
    nv = len(chain_xy) - first_vertex + 1
    px = np.empty(nv)
    py = np.empty(nv)
    px[0] = x_m
    py[0] = y_m
    px[1:] = chain_xy[first_vertex:, 0]
    py[1:] = chain_xy[first_vertex:, 1]
    qx, qy, kind = _resampled(px, py, step_m)
    if kind == NO_LENGTH:
        qx, qy = px, py
    out = np.empty((len(qx), 2))
    out[:, 0] = qx
    out[:, 1] = qy
    return out




@njit(cache=True)
def _job_vertices(r: int, poly_xy: np.ndarray, poly_off: np.ndarray, job_edges: np.ndarray, job_i: np.ndarray,
                  job_f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The vertices (x, y) of job ``r``'s path, as ``_LaneIndex.chain`` and ``_Branch`` join them."""
    lo, hi, fv = job_i[r, JOB_LO], job_i[r, JOB_HI], job_i[r, JOB_FIRST_VERTEX]
    e0 = job_edges[lo]
    nv = 1 + (poly_off[e0 + 1] - poly_off[e0] - fv)
    for k in range(lo + 1, hi):
        e = job_edges[k]
        nv += max(poly_off[e + 1] - poly_off[e] - 1, 0)
    px = np.empty(nv)
    py = np.empty(nv)
    px[0] = job_f[r, JOB_X]
    py[0] = job_f[r, JOB_Y]
    v = 1
    for k in range(lo, hi):
        e = job_edges[k]
        for q in range(poly_off[e] + (fv if k == lo else 1), poly_off[e + 1]):
            px[v] = poly_xy[q, 0]
            py[v] = poly_xy[q, 1]
            v += 1
    return px, py


@njit(cache=True)
def _resampled(px: np.ndarray, py: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(x, y, HIT) of the points of ``_resample_at`` of vertices ``px, py`` (two or more), their arc
    lengths the sequential sums of the segments' ``hypot``; (empty, empty, NO_LENGTH) where the path
    has no length, (empty, empty, NO_STEP) where the step vanishes."""
    nv = len(px)
    s = np.empty(nv)
    s[0] = 0.0
    for v in range(1, nv):
        s[v] = s[v - 1] + math.hypot(px[v] - px[v - 1], py[v] - py[v - 1])
    total = s[nv - 1]
    if total <= 0:
        return np.empty(0), np.empty(0), NO_LENGTH
    n = max(math.ceil(total / step_m), 1)
    step = total / n
    if not step > 0.0:
        return np.empty(0), np.empty(0), NO_STEP
    qx = np.empty(n + 1)
    qy = np.empty(n + 1)
    j = 0
    for m in range(n + 1):
        x = m * step if m < n else total
        while j + 1 < nv and s[j + 1] <= x:
            j += 1
        qx[m] = _interp_at(x, s, px, j)
        qy[m] = _interp_at(x, s, py, j)
    return qx, qy, HIT


@njit(cache=True)
def _first_hit(qx: np.ndarray, qy: np.ndarray, ego_xy: np.ndarray, x_lo: float, y_lo: float, x_hi: float,
               y_hi: float, reach_m: float, radius_m: float) -> tuple[int, int]:
    """(ego vertex, point) of the least ego vertex, then the least point, closer than ``radius_m``
    (at most ``reach_m``); point -1 if none. Points outside the box grown by ``reach_m`` are farther."""
    best_i = len(ego_xy)
    best_m = -1
    far2 = radius_m * radius_m * (1.0 + FAR_MARGIN)
    for m in range(len(qx)):
        x, y = qx[m], qy[m]
        if not (x >= x_lo - reach_m and x <= x_hi + reach_m and y >= y_lo - reach_m and y <= y_hi + reach_m):
            continue
        for i in range(best_i):
            dx = ego_xy[i, 0] - x
            dy = ego_xy[i, 1] - y
            if dx * dx + dy * dy > far2:
                continue  # (surely not closer: hypot is faithful, never below the true distance's float)
            if math.hypot(dx, dy) < radius_m:
                best_i, best_m = i, m
                break
    return best_i, best_m


@njit(cache=True)
def _arc_to(qx: np.ndarray, qy: np.ndarray, last: int, stops_xy: np.ndarray) -> tuple[float, float]:
    """(arc length to point ``last``, arc length to the first nearest of the points up to it within
    ``STOP_LINE_RADIUS_M`` of a stop line, NaN if none): the sequential sums of the points' ``hypot``."""
    path_s = 0.0
    stop_s = np.nan
    near_best = np.inf
    for m in range(last + 1):
        if m:
            path_s = path_s + math.hypot(qx[m] - qx[m - 1], qy[m] - qy[m - 1])
        if len(stops_xy):
            near = np.inf
            for t in range(len(stops_xy)):
                d = math.hypot(qx[m] - stops_xy[t, 0], qy[m] - stops_xy[t, 1])
                near = d if d < near else near
            if near < STOP_LINE_RADIUS_M and near < near_best:
                near_best, stop_s = near, path_s
    return path_s, stop_s


@njit(cache=True)
def first_conflicts(ego_xy: np.ndarray, x_lo: float, y_lo: float, x_hi: float, y_hi: float, reach_m: float,
                    stops_xy: np.ndarray, poly_xy: np.ndarray, poly_off: np.ndarray, job_edges: np.ndarray,
                    job_i: np.ndarray, job_f: np.ndarray, step_m: float) -> np.ndarray:
    """The first conflict along the ego path of each job's lane path (``_first_conflicts``'s).

    A job's path: its object's position, the vertices of its first edge from its first vertex on,
    then each further edge's without its first vertex (edge ``e``'s polyline is
    ``poly_xy[poly_off[e]:poly_off[e + 1]]``), resampled every ``step_m`` (:func:`lane_line`'s
    points). Its first conflict: the least ego vertex, then the least path point, closer than the
    job's radius (points outside the ego path's box grown by ``reach_m``, at least the radius, are
    farther). Then the arc length to that point and, among the points up to it within
    ``STOP_LINE_RADIUS_M`` of a stop line, the arc length to the first nearest one. Rows: see
    ``HIT_KIND`` ...
    """
    out = np.zeros((len(job_i), 4))
    for r in range(len(job_i)):
        px, py = _job_vertices(r, poly_xy, poly_off, job_edges, job_i, job_f)
        qx, qy, kind = _resampled(px, py, step_m)
        if kind != HIT:
            out[r, HIT_KIND] = NO_LENGTH
            continue
        i, m = _first_hit(qx, qy, ego_xy, x_lo, y_lo, x_hi, y_hi, reach_m, job_f[r, JOB_RADIUS])
        if m < 0:
            continue
        out[r, HIT_KIND] = HIT
        out[r, HIT_EGO_VERTEX] = i
        out[r, HIT_OTHER_M], out[r, HIT_STOP_M] = _arc_to(qx, qy, m, stops_xy)
    return out


# columns of the per-object table of :func:`screen`: its position, its lane match (edge -1: none), the
# length of its lane search
OBJ_X, OBJ_Y, OBJ_EDGE, OBJ_STATION, OBJ_HEADING_ERR, OBJ_HORIZON = range(6)
# columns of its answer: is it sure that no path of it is measured; its first segment's state
# (HEAD_ABSENT: no lane paths or no first segment on its edge); the first vertex on its edge
SCREEN_FAR, SCREEN_HEAD, SCREEN_FIRST_VERTEX = range(3)
HEAD_ABSENT, HEAD_FAR, HEAD_NEAR = 0, 1, 2


@njit(cache=True)
def _bisect_left(a: np.ndarray, lo: int, hi: int, x: float) -> int:
    """``bisect.bisect_left(a[lo:hi], x)`` (an index into the slice)."""
    base = lo
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo - base


@njit(cache=True)
def _outside(x0: float, y0: float, x1: float, y1: float, x_lo: float, y_lo: float, x_hi: float, y_hi: float,
             far_m: float) -> bool:
    """Does the segment's box lie farther than ``far_m`` from the box along x or y? (Python's ``max``/``min``
    of two: the second only if strictly greater/less.)"""
    x_max = x1 if x1 > x0 else x0
    x_min = x1 if x1 < x0 else x0
    y_max = y1 if y1 > y0 else y0
    y_min = y1 if y1 < y0 else y0
    return x_max < x_lo - far_m or x_min > x_hi + far_m or y_max < y_lo - far_m or y_min > y_hi + far_m


@njit(cache=True)
def _segment_gap(x0: float, y0: float, x1: float, y1: float, ego_xy: np.ndarray) -> float:
    """The least distance of the ego vertices to the segment: the plain point-to-segment distance of
    each vertex, their ``min`` (NaN if one is NaN, as ``np.min``)."""
    abx = x1 - x0
    aby = y1 - y0
    len2 = abx * abx + aby * aby
    len2 = len2 if not len2 < 1e-12 else 1e-12  # np.maximum(len2, 1e-12)
    gap = np.inf
    for i in range(len(ego_xy)):
        rx = ego_xy[i, 0] - x0
        ry = ego_xy[i, 1] - y0
        t = (rx * abx + ry * aby) / len2
        t = t if not t < 0.0 else 0.0  # np.clip(t, 0.0, 1.0), NaN kept
        t = t if not t > 1.0 else 1.0
        d = math.hypot(rx - t * abx, ry - t * aby)
        if d < gap or np.isnan(d):
            gap = d
            if np.isnan(d):
                break
    return gap


@njit(cache=True)
def screen(obj_f: np.ndarray, reach_need_m: np.ndarray, excess_m: float, slack_m: float, max_heading_err_rad: float,
           stations: np.ndarray, station_off: np.ndarray, poly_xy: np.ndarray, poly_off: np.ndarray,
           ego_xy: np.ndarray, x_lo: float, y_lo: float, x_hi: float, y_hi: float, far_m: float, reach_m: float
           ) -> np.ndarray:
    """Per object (rows of ``obj_f``): is it sure that no path of it is measured, and its first segment's state.

    Far: on its lane (a match within ``max_heading_err_rad``), the lane reach of its edge at least its
    horizon plus ``excess_m`` plus ``slack_m`` (summed in that order), and its first segment (from it to
    the first vertex of its edge at or past its station, edge ``e``'s stations
    ``stations[station_off[e]:station_off[e + 1]]``) outside the ego path's box grown by ``far_m``.
    Head: that segment outside the box (far), or within ``reach_m`` of an ego vertex (near) or not.
    Rows: see ``SCREEN_FAR`` ...
    """
    out = np.zeros((len(obj_f), 3), dtype=np.int64)
    for n in range(len(obj_f)):
        edge = int(obj_f[n, OBJ_EDGE])
        if edge < 0 or obj_f[n, OBJ_HEADING_ERR] > max_heading_err_rad:
            continue  # (off the map: its straight line, always measured)
        lo, hi = station_off[edge], station_off[edge + 1]
        k = _bisect_left(stations, lo, hi, obj_f[n, OBJ_STATION])
        out[n, SCREEN_FIRST_VERTEX] = k
        if k >= poly_off[edge + 1] - poly_off[edge]:
            continue  # (no first segment on its edge)
        x0, y0 = obj_f[n, OBJ_X], obj_f[n, OBJ_Y]
        x1, y1 = poly_xy[poly_off[edge] + k, 0], poly_xy[poly_off[edge] + k, 1]
        if _outside(x0, y0, x1, y1, x_lo, y_lo, x_hi, y_hi, far_m):
            out[n, SCREEN_HEAD] = HEAD_FAR
            out[n, SCREEN_FAR] = reach_need_m[edge] >= obj_f[n, OBJ_HORIZON] + excess_m + slack_m
        else:
            out[n, SCREEN_HEAD] = HEAD_NEAR if _segment_gap(x0, y0, x1, y1, ego_xy) < reach_m else HEAD_FAR
    return out


@njit(cache=True)
def lane_reach(near: np.ndarray, edge_len_m: np.ndarray, step_lo: np.ndarray, step_hi: np.ndarray,
               step_edge: np.ndarray, step_open: np.ndarray, pred_off: np.ndarray, preds: np.ndarray) -> np.ndarray:
    """``_LaneIndex.lane_reach``'s reverse Dijkstra (non-negative lengths): per edge the least summed
    length before a step near the ego path, -1.0 for a ``near`` edge, inf where there is none.

    Edge ``p``'s steps are ``step_lo[p]:step_hi[p]`` (the successor ``step_edge``, ``step_open`` where
    the join is no edge's own segment); its predecessors ``preds[pred_off[p]:pred_off[p + 1]]``. The
    sums are ``length + d`` as the Python search added them, and the least of them does not depend on
    the order of equal pops (float addition is monotone), so the answer is the same floats.
    """
    n = len(edge_len_m)
    need = np.full(n, np.inf)
    heap = [(0.0, 0)]
    heap.pop()
    for p in range(n):
        if near[p]:
            need[p] = -1.0
            continue
        for q in range(step_lo[p], step_hi[p]):
            if near[step_edge[q]] or step_open[q]:
                need[p] = 0.0
                heap.append((0.0, p))
                break
    heapq.heapify(heap)
    while len(heap):
        d, e = heapq.heappop(heap)
        if d > need[e]:
            continue
        for k in range(pred_off[e], pred_off[e + 1]):
            p = preds[k]
            via = edge_len_m[e] + d
            if via < need[p]:
                need[p] = via
                heapq.heappush(heap, (via, p))
    return need


@njit(cache=True)
def _grown(a: np.ndarray, size: int) -> np.ndarray:
    """``a`` in a twice larger array when ``size`` more entries would not fit."""
    if size <= len(a):
        return a
    out = np.empty(max(2 * len(a), size), dtype=a.dtype)
    out[:len(a)] = a
    return out


@njit(cache=True)
def lane_searches(obj_f: np.ndarray, max_branches: int, stations: np.ndarray, station_off: np.ndarray,
                  succ: np.ndarray, succ_off: np.ndarray, edge_dst: np.ndarray, edge_len_m: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``_lane_chains`` (all chains, not only the first) of each object, rows (edge, station, horizon) of
    ``obj_f``, every one on its lane: the depth-first search from its edge.

    The lane and connector edges out of node ``v`` are ``succ[succ_off[v]:succ_off[v + 1]]`` in the
    graph's order. A chain is finished when its summed length (its first edge's length less the
    station, then each further edge's added in turn) reaches the horizon or its last node has no
    successor; the search pops the last-pushed chain first and stops at ``max_branches`` chains, then
    the chains still on the stack follow, bottom first. Returns (per object its first vertex and the
    end of its chains in ``chain_end``: rows (first vertex, chains end); per chain the end of its edges
    in ``edges``; the edges).
    """
    n_obj = len(obj_f)
    per_obj = np.empty((n_obj, 2), dtype=np.int64)
    chain_end = np.empty(16, dtype=np.int64)
    edges = np.empty(64, dtype=np.int64)
    n_chains = 0
    n_edges = 0
    parent = np.empty(64, dtype=np.int64)  # the search tree: an entry's chain is its parent's and its edge
    last = np.empty(64, dtype=np.int64)
    length = np.empty(64)
    depth = np.empty(64, dtype=np.int64)
    stack = np.empty(64, dtype=np.int64)
    found = np.empty(max(max_branches, 1) + 64, dtype=np.int64)
    for n in range(n_obj):
        edge = int(obj_f[n, 0])
        station = obj_f[n, 1]
        horizon = obj_f[n, 2]
        per_obj[n, 0] = _bisect_left(stations, station_off[edge], station_off[edge + 1], station)
        parent[0], last[0], length[0], depth[0] = -1, edge, edge_len_m[edge] - station, 1
        size, top, n_found = 1, 1, 0
        stack[0] = 0
        while top and n_found < max_branches:
            top -= 1
            node = stack[top]
            lo, hi = succ_off[edge_dst[last[node]]], succ_off[edge_dst[last[node]] + 1]
            if length[node] >= horizon or lo == hi:
                found[n_found] = node
                n_found += 1
                continue
            parent, last = _grown(parent, size + hi - lo), _grown(last, size + hi - lo)
            length, depth = _grown(length, size + hi - lo), _grown(depth, size + hi - lo)
            stack = _grown(stack, top + hi - lo)
            for q in range(lo, hi):
                parent[size], last[size] = node, succ[q]
                length[size], depth[size] = length[node] + edge_len_m[succ[q]], depth[node] + 1
                stack[top] = size
                size += 1
                top += 1
        found = _grown(found, n_found + top)
        found[n_found:n_found + top] = stack[:top]
        n_found += top
        chain_end = _grown(chain_end, n_chains + n_found)
        for f in range(n_found):
            node = found[f]
            edges = _grown(edges, n_edges + depth[node])
            v = node
            for d in range(depth[node] - 1, -1, -1):
                edges[n_edges + d] = last[v]
                v = parent[v]
            n_edges += depth[node]
            chain_end[n_chains] = n_edges
            n_chains += 1
        per_obj[n, 1] = n_chains
    return per_obj, chain_end[:n_chains].copy(), edges[:n_edges].copy()


def warm_up() -> None:
    """Compile (or load from the cache) every kernel of this module on tiny valid inputs."""
    seg_f = np.array([[0.0], [0.0], [1.0], [0.0], [1.0], [0.0], [0.0]])
    owner = np.zeros(1, dtype=np.int64)
    segs = np.zeros(1, dtype=np.int64)
    best_match(0.5, 0.1, 0.0, seg_f, owner, segs, 4.0, 4.0)
    best_matches(np.zeros((1, 3)), seg_f, owner, segs, np.array([0, 1], dtype=np.int64), 4.0, 4.0)
    grid_f = np.array([-5.0, -5.0, 4.0, 3.0, 3.0])
    start, cells = grid_cells(np.array([[0, 2, 0, 2]], dtype=np.int64), 3, 3)
    grid_matches(np.zeros((1, 3)), seg_f, owner, grid_f, start, cells, 4.0, 4.0)
    grid_match(0.5, 0.1, 0.0, seg_f, owner, grid_f, start, cells, 4.0, 4.0)
    screen(np.array([[0.5, 0.1, 0.0, 0.5, 0.0, 8.0]]), np.zeros(1), 0.0, 1e-6, 1.0, np.array([0.0, 1.0]),
           np.array([0, 2], dtype=np.int64), np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([0, 2], dtype=np.int64),
           np.array([[0.0, 5.0]]), 0.0, 5.0, 0.0, 5.0, 4.0, 4.0)
    ints = np.array([0, 1, 1], dtype=np.int64)  # (edge 0 steps onto edge 1, which is near)
    lane_reach(np.array([False, True]), np.ones(2), ints[:2].copy(), ints[1:].copy(), ints[1:2].copy(),
               np.array([False]), np.array([0, 0, 1], dtype=np.int64), ints[:1].copy())
    lane_line(0.0, 0.0, np.array([[1.0, 0.0], [3.0, 0.0]]), 0, 2.0)
    lane_searches(np.array([[0.0, 0.5, 8.0]]), 8, np.array([0.0, 1.0]), np.array([0, 2], dtype=np.int64),
                  ints[:1].copy(), np.array([0, 0, 1], dtype=np.int64), np.array([1], dtype=np.int64), np.ones(1))
    first_conflicts(np.array([[2.0, 0.0]]), 2.0, 0.0, 2.0, 0.0, 4.0, np.array([[1.0, 0.0]]),
                    np.array([[1.0, 0.0], [3.0, 0.0]]), np.array([0, 2], dtype=np.int64), np.zeros(1, dtype=np.int64),
                    np.zeros((1, 3), dtype=np.int64), np.array([[0.0, 0.0, 4.0]]), 2.0)
