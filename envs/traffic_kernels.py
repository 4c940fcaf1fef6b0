"""Compiled per-frame loops of the traffic simulation: route leaders, NPC pairs, the IDM update.

Every frame of every env runs these loops once per NPC (the leader search once per NPC and route
edge, the pair sweep once per pair in reach). On Python floats they were about 80 µs a frame with
eight NPCs, a third of an ``Intersection-v0`` step; compiled with numba they take a few µs, most of
it the call. numba compiles without fast-math, so every operation is the IEEE operation of the
Python form it replaces, in the same order (``**`` is libm's ``pow`` in both), and the results are
the same floats: ``tests/envs/test_traffic_kernels.py`` checks each kernel against that form
(``tests/envs/traffic_reference.py``) on random scenes.

The kernels are compiled on first use and cached next to this file (``cache=True``), so only the
first process after an install pays the compile time (a few seconds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _bisect_right(a: np.ndarray, lo: int, hi: int, x: float) -> int:
    """``bisect.bisect_right(a[lo:hi], x) + lo``."""
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


# columns of the per-NPC float table ``npc_f``
LENGTH, HALF, WIDTH, DIAG, BANK_OFF, BANK_LEN, DELTA, ACCEL, DECEL, HEADWAY, MIN_GAP, ROOT = range(12)
# columns of the per-NPC integer table ``npc_i``: its slices of the route table and of the pose table
ROUTE_LO, ROUTE_HI, POSE_LO, POSE_HI, POSE_LAST = range(5)


@njit(cache=True)
def _on_routes(s: np.ndarray, v: np.ndarray, npc_f: np.ndarray, npc_i: np.ndarray, route_f: np.ndarray,
               route_e: np.ndarray, out: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Each NPC on its route: (position of its edge in the route, the edge, station on it, the lowest such
    station, 0 or below); the desired speed and the speed-cap acceleration (braking ahead of a slower next
    edge, ``inf`` for none) into ``out``'s rows 3 and 4."""
    n = len(s)
    edge_k = np.empty(n, dtype=np.int64)
    cur_edge = np.empty(n, dtype=np.int64)
    on_edge = np.empty(n)
    low = 0.0
    for i in range(n):
        lo, hi_r = npc_i[i, ROUTE_LO], npc_i[i, ROUTE_HI]
        si, vi = s[i], v[i]
        k = _bisect_right(route_f[0], lo, hi_r, si) - 1 - lo if hi_r - lo > 1 else 0
        k = 0 if 0 > k else k
        edge_k[i] = k
        oe = si - route_f[0, lo + k]
        on_edge[i] = oe
        low = oe if oe < low else low
        cur_edge[i] = route_e[lo + k]
        out[3, i] = route_f[1, lo + k]
        out[4, i] = np.inf
        if k + 1 < hi_r - lo:
            nxt = route_f[2, lo + k + 1]
            if vi > nxt:
                d = route_f[0, lo + k + 1] - si - npc_f[i, HALF]
                if d < 40.0:
                    out[4, i] = (nxt * nxt - vi * vi) / (2.0 * (0.5 if 0.5 > d else d))
    return edge_k, cur_edge, on_edge, low


@njit(cache=True)
def _nearest_on_edge(e: int, start: float, i: int, si: float, hi: float, g: float, lv: float, ls: float,
                     cur_edge: np.ndarray, on_edge: np.ndarray, v: np.ndarray, npc_f: np.ndarray, ego: np.ndarray,
                     ego_v: float, blockades: np.ndarray) -> tuple[float, float, float]:
    """NPC ``i``'s (gap, leader speed, leader rear station) after the candidates on edge ``e`` (route station
    ``start``): the NPCs on it by index, then the ego, then the blockades on it; strictly nearer wins."""
    for j in range(len(cur_edge)):
        if cur_edge[j] != e or j == i:
            continue
        st = start + on_edge[j]
        lj = npc_f[j, LENGTH]
        if st > si and st - si - hi - lj / 2 < g:
            g, lv, ls = st - si - hi - lj / 2, v[j], st - lj / 2
    if int(ego[0]) == e:
        ego_len = ego[3]
        st = start + ego[1]
        if st > si and st - si - hi - ego_len / 2 < g:
            g, lv, ls = st - si - hi - ego_len / 2, ego_v, st - ego_len / 2
    for b in range(blockades.shape[0]):
        if int(blockades[b, 0]) != e:
            continue
        st = start + blockades[b, 1]
        if st > si - hi and st - si - hi < g:
            g, lv, ls = st - si - hi, 0.0, st
    return g, lv, ls


@njit(cache=True)
def route_leaders(sv: np.ndarray, npc_f: np.ndarray, npc_i: np.ndarray, route_f: np.ndarray,
                  route_e: np.ndarray, ego: np.ndarray, blockades: np.ndarray, lookahead_m: float) -> np.ndarray:
    """Rows (gap, leader speed, leader rear station, desired speed, speed-cap acceleration), one column per NPC.

    ``sv`` is (stations, speeds); NPC ``i``'s route is rows ``npc_i[i, ROUTE_LO]:npc_i[i, ROUTE_HI]`` of
    ``route_f`` (edge start, desired speed, speed cap) and ``route_e`` (edge). ``ego`` is (edge, station,
    speed, length), edge -1 for an ego on no edge; ``blockades`` rows are (edge, start station). The
    candidates on an edge are taken in the order of the dict the Python form built: the NPCs on it by
    index, then the ego, then the blockades on it in insertion order; the first strictly nearest wins.
    See ``TrafficManager._route_leaders`` for the model.
    """
    s, v = sv[0], sv[1]
    n = len(s)
    out = np.empty((5, n))
    edge_k, cur_edge, on_edge, low = _on_routes(s, v, npc_f, npc_i, route_f, route_e, out)
    longest = npc_f[0, LENGTH]
    for i in range(1, n):
        if npc_f[i, LENGTH] > longest:
            longest = npc_f[i, LENGTH]
    ego_edge = int(ego[0])
    ego_s, ego_len = ego[1], ego[3]
    ego_v = 0.0 if 0.0 > ego[2] else ego[2]  # max(speed, 0.0)
    if ego_edge >= 0:
        low = ego_s if ego_s < low else low
        longest = ego_len if ego_len > longest else longest
    n_blk = blockades.shape[0]
    for b in range(n_blk):
        low = blockades[b, 1] if blockades[b, 1] < low else low
    half_longest = longest / 2
    for i in range(n):
        si, hi = s[i], npc_f[i, HALF]
        g, lv, ls = 1e6, 0.0, np.inf
        for k in range(npc_i[i, ROUTE_LO] + edge_k[i], npc_i[i, ROUTE_HI]):
            start = route_f[0, k]
            if start - si > lookahead_m:
                break
            # every candidate on this edge or a later one has a gap of at least this
            if start + low - si - hi - half_longest >= g:
                break
            g, lv, ls = _nearest_on_edge(route_e[k], start, i, si, hi, g, lv, ls, cur_edge, on_edge, v, npc_f, ego,
                                         ego_v, blockades)
        out[0, i], out[1, i], out[2, i] = g, lv, ls
    return out


@njit(cache=True)
def pair_sweep(pose: np.ndarray, v: np.ndarray, npc_f: np.ndarray, cut_m: float, cos_40: float, gap: np.ndarray,
               lead_v: np.ndarray) -> np.ndarray:
    """The NPC pair sweep along x (``pose``: x, y, cos, sin rows): shortens ``gap``/``lead_v`` in place where
    an NPC ahead in the 40 m box, heading within 40 degrees, is nearer (a stable sort by x as ``sorted``;
    ties of the gap to the lower index, as an argmin over all pairs); returns the index pairs whose
    circumcircles meet (lower first, in sweep order) for the box test.
    """
    n = pose.shape[1]
    xs, ys, cs, sns = pose[0], pose[1], pose[2], pose[3]
    contacts = np.empty((max(n * (n - 1) // 2, 1), 2), dtype=np.int64)
    m = 0
    if n > 1:
        order = np.argsort(xs, kind="mergesort")
        cut2 = cut_m * cut_m
        best_g = np.full(n, 1e6)
        best_j = np.full(n, -1, dtype=np.int64)
        for a in range(n - 1):
            i = order[a]
            xi, yi, ci, si = xs[i], ys[i], cs[i], sns[i]
            for b in range(a + 1, n):
                j = order[b]
                dx = xs[j] - xi
                if dx > cut_m:
                    break
                dy = ys[j] - yi
                if not -cut_m < dy < cut_m:
                    continue
                d2 = dx * dx + dy * dy
                if d2 > cut2:
                    continue
                cj, sj = cs[j], sns[j]
                dd = (npc_f[i, DIAG] + npc_f[j, DIAG]) / 2
                if d2 < dd * dd:
                    contacts[m, 0], contacts[m, 1] = (i, j) if i < j else (j, i)
                    m += 1
                if not ci * cj + si * sj > cos_40:
                    continue  # not heading the same way: neither leads the other
                reach = (npc_f[i, WIDTH] + npc_f[j, WIDTH]) / 2 + 0.3
                lon = dx * ci + dy * si  # j ahead of i
                if 0 < lon < 40.0 and abs(-dx * si + dy * ci) < reach:
                    g = lon - (npc_f[i, LENGTH] + npc_f[j, LENGTH]) / 2
                    if g < best_g[i] or (g == best_g[i] and j < best_j[i]):
                        best_g[i], best_j[i] = g, j
                rdx, rdy = xi - xs[j], yi - ys[j]
                lon = rdx * cj + rdy * sj  # i ahead of j
                if 0 < lon < 40.0 and abs(-rdx * sj + rdy * cj) < reach:
                    g = lon - (npc_f[j, LENGTH] + npc_f[i, LENGTH]) / 2
                    if g < best_g[j] or (g == best_g[j] and i < best_j[j]):
                        best_g[j], best_j[j] = g, i
        for i in range(n):
            j = best_j[i]
            if j >= 0 and best_g[i] < gap[i]:
                gap[i] = best_g[i]
                lead_v[i] = v[j]
    return contacts[:m]


@njit(cache=True)
def idm_update(sv: np.ndarray, gap: np.ndarray, lead_v: np.ndarray, stop_gap: np.ndarray, route: np.ndarray,
               npc_f: np.ndarray, npc_i: np.ndarray, table: np.ndarray, dt_s: float, max_decel_mps2: float
               ) -> np.ndarray:
    """Rows (new station, new speed, x, y, cos, sin, heading) per NPC: ``TrafficManager._integrate``'s IDM
    acceleration (free road, leader, stop line as a virtual standing leader), the caps and the ballistic
    step, then the pose at the new station from NPC ``i``'s columns ``npc_i[i, POSE_LO]:npc_i[i, POSE_HI]``
    of ``table`` (bank station, x, y, heading, cos, sin). ``route`` is :func:`route_leaders`'s output (its
    desired-speed and speed-cap rows are read).
    """
    s, v = sv[0], sv[1]
    n = len(s)
    out = np.empty((7, n))
    neg_max = -max_decel_mps2
    for i in range(n):
        vi, v0i, gi, lvi, sgi, cap, si = v[i], route[3, i], gap[i], lead_v[i], stop_gap[i], route[4, i], s[i]
        dl, a, b, t_h, s0, root = (npc_f[i, DELTA], npc_f[i, ACCEL], npc_f[i, DECEL], npc_f[i, HEADWAY],
                                   npc_f[i, MIN_GAP], npc_f[i, ROOT])
        if v0i <= 0.01:
            free = -b * (1.0 if 1.0 < vi else vi) * 2.0
        else:
            ratio = vi / v0i
            free = a * (1.0 - (10.0 if 10.0 < ratio else ratio) ** dl)
        dyn = vi * t_h + vi * (vi - lvi) / root
        s_star = s0 + (dyn if dyn > 0.0 else 0.0)
        q = s_star / (0.1 if 0.1 > gi else gi)
        inter = a * (q * q)
        if sgi < 1e5:
            reach = vi * 1.0 + vi * vi / root
            ql = (0.5 + (reach if reach > 0.0 else 0.0)) / (0.05 if 0.05 > sgi else sgi)
            line = a * (ql * ql)
        else:
            line = 0.0
        acc = free - inter - line
        floor = neg_max if neg_max > cap else cap
        acc = floor if floor < acc else acc
        if sgi < 1.0 and vi < 0.5:  # hold at a stop line once (almost) stopped there
            acc = -vi / dt_s
        acc = neg_max if neg_max > acc else acc
        vn = vi + acc * dt_s
        if vn < 0.0:
            ds = vi * vi / (2.0 * (1e-9 if 1e-9 > -acc else -acc))
        else:
            ds = 0.5 * (vi + vn) * dt_s
        sn = si + (0.0 if 0.0 > ds else ds)
        out[0, i] = sn
        out[1, i] = 0.0 if 0.0 > vn else vn
        clamped = 0.0 if 0.0 > sn else sn
        length = npc_f[i, BANK_LEN]
        g = npc_f[i, BANK_OFF] + (length if length < clamped else clamped)
        lo = npc_i[i, POSE_LO]
        k = _bisect_right(table[0], lo, npc_i[i, POSE_HI], g) - 1 - lo
        k = 0 if 0 > k else k
        k = npc_i[i, POSE_LAST] if npc_i[i, POSE_LAST] < k else k
        k += lo
        d = g - table[0, k]
        out[2, i] = table[1, k] + table[4, k] * d
        out[3, i] = table[2, k] + table[5, k] * d
        out[4, i] = table[4, k]
        out[5, i] = table[5, k]
        out[6, i] = table[3, k]
    return out


@njit(cache=True)
def frame_update(sv: np.ndarray, pose: np.ndarray, leaders: np.ndarray, route: np.ndarray, npc_f: np.ndarray,
                 npc_i: np.ndarray, table: np.ndarray, cut_m: float, cos_40: float, dt_s: float,
                 max_decel_mps2: float, ego: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`pair_sweep`, :func:`idm_update` and the frame's end tests in one call: (the update's rows, the
    contacts, the NPCs near the ego, the NPCs at their route's end).

    ``leaders`` is (gap, leader speed, stop-line gap) after the route and ego leaders; ``ego`` is (x, y,
    diagonal) after the step, diagonal -1 for no ego. Near the ego: the circumcircles meet (by a margin
    that keeps this a superset of the distance test; ``TrafficManager._collisions`` box-tests them).
    At the end: within 0.5 m of the path's end.
    """
    gap = leaders[0].copy()
    lead_v = leaders[1].copy()
    contacts = pair_sweep(pose, sv[1], npc_f, cut_m, cos_40, gap, lead_v)
    out = idm_update(sv, gap, lead_v, leaders[2], route, npc_f, npc_i, table, dt_s, max_decel_mps2)
    n = out.shape[1]
    near = np.zeros(n, dtype=np.bool_)
    done = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        done[i] = out[0, i] >= npc_f[i, BANK_LEN] - 0.5
        if ego[2] >= 0.0:
            r = (npc_f[i, DIAG] + ego[2]) / 2 * (1.0 + 1e-9)
            dx, dy = out[2, i] - ego[0], out[3, i] - ego[1]
            near[i] = dx * dx + dy * dy < r * r
    return out, contacts, np.flatnonzero(near), np.flatnonzero(done)


# codes of :func:`ego_lead_cases`
EGO_NO_LEAD, EGO_ROUND_BEND, EGO_IN_BOX = 0, 1, 2


@njit(cache=True)
def ego_lead_cases(pose: np.ndarray, npc_f: np.ndarray, ego: np.ndarray, gap: np.ndarray, bend_reach_m: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(the NPCs of a case other than :data:`EGO_NO_LEAD`, rows (case, lon, lat, ego half extent across) per
    NPC) of ``TrafficManager._ego_leads``'s first tests.

    ``pose`` rows are (x, y, cos, sin, heading), ``ego`` is (x, y, yaw, length, width). The case is
    :data:`EGO_NO_LEAD` where the ego cannot lead the NPC (not 0-40 m ahead; off the straight box and
    beyond ``bend_reach_m``; in the box but no nearer than ``gap``), :data:`EGO_ROUND_BEND` where it is off
    the box within the bend reach, :data:`EGO_IN_BOX` where it is in the box and nearer: the last two
    are decided on the NPC's path, in Python.
    """
    n = pose.shape[1]
    out = np.zeros((4, n))
    ex, ey, eyaw, elen, ewid = ego[0], ego[1], ego[2], ego[3], ego[4]
    for i in range(n):
        x, y, ci, si, hi = pose[0, i], pose[1, i], pose[2, i], pose[3, i], pose[4, i]
        dx, dy = ex - x, ey - y
        lon = dx * ci + dy * si
        if not 0 < lon < 40.0:
            continue
        lat = -dx * si + dy * ci
        rel = eyaw - hi  # the ego's half extent across this NPC's heading
        across_e = 0.5 * (abs(math.sin(rel)) * elen + abs(math.cos(rel)) * ewid)
        out[1, i], out[2, i], out[3, i] = lon, lat, across_e
        if not abs(lat) < npc_f[i, WIDTH] / 2 + across_e + 0.3:
            if lon * lon + lat * lat < bend_reach_m * bend_reach_m:
                out[0, i] = EGO_ROUND_BEND
            continue
        if lon - npc_f[i, LENGTH] / 2 - elen / 2 < gap[i]:
            out[0, i] = EGO_IN_BOX
    return np.flatnonzero(out[0]), out
