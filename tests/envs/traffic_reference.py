"""The traffic frame's loops as they ran on Python floats, before ``envs.traffic_kernels``.

The compiled kernels must give the same floats as these forms (``test_traffic_kernels.py``); they
are kept here, unchanged but for ``self`` becoming ``tm``, as the definition the kernels are held to.
"""

from __future__ import annotations

import bisect
import math

from envs.traffic import (
    _BEND_REACH_M,
    _BESIDE_MARGIN_M,
    _COS_40,
    LOOKAHEAD_M,
    MAX_DECEL_MPS2,
    EgoView,
    TrafficManager,
    _corners,
    corners_overlap,
)


def on_routes(tm: TrafficManager, s: list[float], v: list[float]
               ) -> tuple[list[int], dict[int, list[tuple[int, float, float, float]]], float, list[float],
                          list[float]]:
    """Each NPC on its route: (position of its edge in the route, edge -> [(NPC, station on the edge, speed,
    length)], the lowest station on an edge (0 or below), desired speed, speed-cap acceleration)."""
    lengths, halves = tm._length_l, tm._half_l
    edge_k = []
    occ: dict[int, list[tuple[int, float, float, float]]] = {}
    low = 0.0  # the lowest station on its edge of any candidate, for the leaders' cut-off
    bisect_right = bisect.bisect_right
    v0: list[float] = []
    speed_cap_accel = [math.inf] * len(s)
    i = 0
    for starts, edges, si, vi, li, hi, caps, v0s in zip(tm._starts_l, tm._edges_l, s, v, lengths, halves,
                                                        tm._caps, tm._v0_l, strict=True):
        k = bisect_right(starts, si) - 1 if len(starts) > 1 else 0
        k = 0 if 0 > k else k  # max(k, 0)
        edge_k.append(k)
        on_edge = si - starts[k]
        low = on_edge if on_edge < low else low  # min(low, on_edge)
        occ.setdefault(edges[k], []).append((i, on_edge, vi, li))
        v0.append(v0s[k])
        if k + 1 < len(caps):
            nxt = caps[k + 1]
            if vi > nxt:  # braking ahead of a slower edge
                d = starts[k + 1] - si - hi
                if d < 40.0:
                    speed_cap_accel[i] = (nxt * nxt - vi * vi) / (2.0 * max(d, 0.5))
        i += 1
    return edge_k, occ, low, v0, speed_cap_accel


def route_leaders(tm: TrafficManager, ego: EgoView | None, s: list[float], v: list[float]
                   ) -> tuple[list[float], list[float], list[float], list[float], list[float]]:
    """(gap, leader speed, leader rear station, desired speed, speed-cap acceleration) of every NPC: the
    leaders from the edges it is about to drive, the speeds from the edge it is on (found in the same pass).

    Desired speed: the edge's limit, slower through turns (the caps of every route edge are fixed at
    spawn, see ``_caps``); the cap acceleration brakes ahead of a slower next edge (``inf`` for none).

    Candidates are the other NPCs and the ego on those edges, and blockades on them; the first
    strictly nearest wins. A scan over Python floats: with tens of NPCs this beats an
    all-pairs array formulation, whose per-call overhead dominates at these sizes.
    """
    lengths = tm._length_l
    halves = tm._half_l
    n = len(s)
    edge_k, occ, low, v0, speed_cap_accel = on_routes(tm, s, v)
    all_starts, all_edges = tm._starts_l, tm._edges_l
    longest = max(lengths)
    if ego is not None and ego.edge is not None:
        occ.setdefault(ego.edge, []).append((-1, ego.station_m, max(ego.speed_mps, 0.0), ego.length_m))
        low, longest = min(low, ego.station_m), max(longest, ego.length_m)
    blockades = tm.blockades
    for spans in blockades.values():
        low = min([low, *(a for a, _b in spans)])
    half_longest = longest / 2
    gap = [1e6] * n
    lead_v = [0.0] * n
    inf = math.inf
    lead_s = [inf] * n
    lookahead = LOOKAHEAD_M
    occ_get = occ.get
    i = 0
    for starts, edges, si, hi, k0 in zip(all_starts, all_edges, s, halves, edge_k, strict=True):
        g, lv, ls = 1e6, 0.0, inf
        for k in range(k0, len(edges)):
            start = starts[k]
            if start - si > lookahead:
                break
            # every candidate on this edge or a later one has a gap of at least this (floating-point
            # operations are monotonic), so none can be strictly nearer than the one found
            if start + low - si - hi - half_longest >= g:
                break
            e = edges[k]
            cands = occ_get(e)
            if cands is not None:
                for j, sj, vj, lj in cands:
                    if j == i:
                        continue
                    st = start + sj
                    if st > si and st - si - hi - lj / 2 < g:
                        g, lv, ls = st - si - hi - lj / 2, vj, st - lj / 2
            if blockades:
                for a, _b in blockades.get(e, ()):
                    st = start + a
                    if st > si - hi and st - si - hi < g:
                        g, lv, ls = st - si - hi, 0.0, st
        gap[i], lead_v[i], lead_s[i] = g, lv, ls
        i += 1
    return gap, lead_v, lead_s, v0, speed_cap_accel


def pair_leaders(tm: TrafficManager, gap: list[float], lead_v: list[float]) -> None:
    """The nearest NPC in the box 40 m ahead of each NPC heading within 40 degrees of it (the first
    by index on a tie, as an argmin over all pairs), if nearer than its leader; and the contacts."""
    xs, ys, cs, sns = tm._x, tm._y, tm._cos, tm._sin
    widths, lengths = tm._width_l, tm._length_l
    n = len(xs)
    # pairs by a sweep along x: NPCs further apart than ``_pair_reach_m`` in x cannot matter
    diag = tm._diag_l
    cut = tm._pair_reach_m
    cut2 = cut * cut
    order = sorted(range(n), key=xs.__getitem__)
    rows = [(j, xs[j], ys[j], cs[j], sns[j], diag[j], widths[j], lengths[j]) for j in order]
    xs_sorted = [xs[j] for j in order]
    ys_sorted = [ys[j] for j in order]
    best_g = [1e6] * n
    best_j = [-1] * n
    contacts: list[tuple[int, int]] = []
    for a in range(n - 1):
        i, xi, yi, ci, si, diag_i, width_i, length_i = rows[a]
        for b in range(a + 1, n):
            dx = xs_sorted[b] - xi
            if dx > cut:
                break
            dy = ys_sorted[b] - yi
            if not -cut < dy < cut:
                continue
            d2 = dx * dx + dy * dy
            if d2 > cut2:
                continue
            j, xj, yj, cj, sj, diag_j, width_j, length_j = rows[b]  # only pairs within reach unpack a row
            dd = (diag_i + diag_j) / 2
            if d2 < dd * dd:
                contacts.append((i, j) if i < j else (j, i))
            if not ci * cj + si * sj > _COS_40:
                continue  # not heading the same way: neither leads the other
            reach = (width_i + width_j) / 2 + 0.3
            # j ahead of i
            lon = dx * ci + dy * si
            if 0 < lon < 40.0 and abs(-dx * si + dy * ci) < reach:
                g = lon - (length_i + length_j) / 2
                if g < best_g[i] or (g == best_g[i] and j < best_j[i]):
                    best_g[i], best_j[i] = g, j
            # i ahead of j
            rdx, rdy = xi - xj, yi - yj
            lon = rdx * cj + rdy * sj
            if 0 < lon < 40.0 and abs(-rdx * sj + rdy * cj) < reach:
                g = lon - (length_j + length_i) / 2
                if g < best_g[j] or (g == best_g[j] and i < best_j[j]):
                    best_g[j], best_j[j] = g, i
    v = tm._v_l
    for i in range(n):
        j = best_j[i]
        if j >= 0 and best_g[i] < gap[i]:
            gap[i] = best_g[i]
            lead_v[i] = v[j]
    if contacts:
        tm._record_contacts(sorted(contacts))


def integrate(tm: TrafficManager, s: list[float], v: list[float], gap: list[float], lead_v: list[float],
              v0: list[float], stop_gap: list[float], speed_cap_accel: list[float], dt_s: float
              ) -> tuple[list[float], list[float]]:
    """IDM acceleration (free road, leader, stop line as a virtual standing leader), the caps and the
    ballistic update (no negative speeds), per NPC on Python floats: (new stations, new speeds).
    The poses at the new stations are set in the same pass (what :meth:`_positions` computes).

    The same IEEE operations as the array form (the power is libm's ``pow`` either way).
    """
    s_new: list[float] = []
    v_out: list[float] = []
    xs: list[float] = []
    ys: list[float] = []
    hs: list[float] = []
    cs: list[float] = []
    sns: list[float] = []
    # bound methods and the braking limit as locals: this loop runs per NPC per frame
    s_add, v_add, x_add, y_add, h_add, c_add, sn_add = (s_new.append, v_out.append, xs.append, ys.append,
                                                        hs.append, cs.append, sns.append)
    neg_max = -MAX_DECEL_MPS2
    bisect_right = bisect.bisect_right
    for vi, v0i, gi, lvi, sgi, cap, si, row in zip(v, v0, gap, lead_v, stop_gap, speed_cap_accel, s,
                                                    _idm_rows(tm), strict=True):
        dl, a, b, t_h, s0, root, off, cum_b, hi, length, px, py, ph, pc, ps = row
        # ``y if y > x else x`` is ``max(x, y)`` and ``y if y < x else x`` is ``min(x, y)`` exactly (the
        # first argument on ties and NaN), without a call each: this loop runs per NPC per frame
        if v0i <= 0.01:
            free = -b * (1.0 if 1.0 < vi else vi) * 2.0
        else:
            ratio = vi / v0i
            free = a * (1.0 - (10.0 if 10.0 < ratio else ratio) ** dl)
        dyn = vi * t_h + vi * (vi - lvi) / root
        s_star = s0 + (dyn if dyn > 0.0 else 0.0)  # max(0.0, dyn): the first argument unless dyn is larger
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
        # hold at a stop line once (almost) stopped there, so IDM's asymptote does not creep
        if sgi < 1.0 and vi < 0.5:
            acc = -vi / dt_s
        acc = neg_max if neg_max > acc else acc
        vn = vi + acc * dt_s
        if vn < 0.0:
            ds = vi * vi / (2.0 * (1e-9 if 1e-9 > -acc else -acc))
        else:
            ds = 0.5 * (vi + vn) * dt_s
        sn = si + (0.0 if 0.0 > ds else ds)
        s_add(sn)
        v_add(0.0 if 0.0 > vn else vn)
        clamped = 0.0 if 0.0 > sn else sn
        g = off + (length if length < clamped else clamped)
        k = bisect_right(cum_b, g) - 1
        k = 0 if 0 > k else k
        k = hi if hi < k else k
        d = g - cum_b[k]
        x_add(px[k] + pc[k] * d)
        y_add(py[k] + ps[k] * d)
        h_add(ph[k])
        c_add(pc[k])
        sn_add(ps[k])
    tm._x, tm._y, tm._h, tm._cos, tm._sin = xs, ys, hs, cs, sns
    tm._xy_arr = tm._heading_arr = None
    return s_new, v_out


def _idm_rows(tm: TrafficManager) -> list[tuple]:
    """The constants the IDM pass read per NPC, one row each (as the bank built them)."""
    return [(dl, a, b, t_h, s0, root, off, cum_b, hi, length, *table)
            for dl, a, b, t_h, s0, root, (off, cum_b, hi, length, table) in zip(
                tm._delta_l, tm._a_l, tm._b_l, tm._T_l, tm._s0_l, tm._root_l, tm._bank, strict=True)]


def ego_leads(tm: TrafficManager, gap: list[float], lead_v: list[float], ego: EgoView) -> None:
    """The ego in the box 40 m ahead of an NPC (and beside its path) leads it, if nearer than its leader."""
    ex, ey, elen, ewid, eyaw = ego.x_m, ego.y_m, ego.length_m, ego.width_m, ego.yaw_rad
    s_l = tm._s_l
    hs, widths, lengths = tm._h, tm._width_l, tm._length_l
    i = -1
    for x, y, ci, si in zip(tm._x, tm._y, tm._cos, tm._sin, strict=True):
        i += 1
        dx, dy = ex - x, ey - y
        lon = dx * ci + dy * si
        if not 0 < lon < 40.0:
            continue
        hi, wi, li = hs[i], widths[i], lengths[i]
        lat = -dx * si + dy * ci
        rel = eyaw - hi  # the ego's half extent across this NPC's heading
        across_e = 0.5 * (abs(math.sin(rel)) * elen + abs(math.cos(rel)) * ewid)
        if not abs(lat) < wi / 2 + across_e + 0.3:
            # off the straight box ahead, but the NPC's path may curve to it (an ego standing across
            # the lane round a bend): a leader where its own path ahead passes the ego
            if lon * lon + lat * lat < _BEND_REACH_M * _BEND_REACH_M:
                path = tm.vehicles[i].path
                hint = s_l[i] + math.hypot(lon, lat)
                reach = wi / 2 + across_e + 0.3
                # most egos near an NPC are well off its path (a crossing road): that is certain without
                # the projection, which is then no lead either (``surely_off``)
                if path.surely_off(ex, ey, hint, s_l[i], reach):
                    continue
                s_e, lat_path = path.project(ex, ey, hint_m=hint)
                g = s_e - s_l[i] - li / 2 - elen / 2
                if s_e > s_l[i] and abs(lat_path) < reach and g < gap[i]:
                    gap[i] = g
                    lead_v[i] = max(ego.speed_mps * math.cos(eyaw - hi), 0.0)
            continue
        g = lon - li / 2 - elen / 2
        if not g < gap[i]:
            continue  # a nearer leader already: the path check below cannot matter
        # the straight box ahead points off a curving path (the end of a turn): the ego
        # only leads if it is also beside the NPC's own path ahead. The projection's lateral offset
        # is the perpendicular one to its nearest segment, never more than the distance to any
        # segment of its window: where one of them (the one at the hint) is nearer than the bound
        # (by far more than any rounding), the check cannot skip and the projection is not needed
        beside = wi / 2 + across_e + 0.3
        path = tm.vehicles[i].path
        hint = s_l[i] + lon
        if not math.sqrt(path.distance_sq_at(ex, ey, hint)) < beside - _BESIDE_MARGIN_M:
            s_e, lat_path = path.project(ex, ey, hint_m=hint)
            if s_e > s_l[i] and abs(lat_path) >= beside:
                continue
        gap[i] = g
        lead_v[i] = max(ego.speed_mps * math.cos(eyaw - hi), 0.0)


def collisions(tm: TrafficManager, ego: EgoView | None) -> list[int]:
    """Ids of the NPCs whose box overlaps the ego's (a circumcircle test first, then the boxes)."""
    hits: list[int] = []
    if ego is None or not tm._x:
        return hits
    ex, ey = ego.x_m, ego.y_m
    e_diag = math.hypot(ego.length_m, ego.width_m)
    eb = None
    for i, (x, y, d) in enumerate(zip(tm._x, tm._y, tm._diag_l, strict=True)):
        # boxes can only overlap where their circumcircles do; the margin keeps this a superset of
        # the distance test it replaces, the box test decides
        r = (d + e_diag) / 2 * (1.0 + 1e-9)
        dx, dy = x - ex, y - ey
        if dx * dx + dy * dy < r * r:
            if eb is None:
                eb = _corners(ex, ey, ego.yaw_rad, ego.length_m, ego.width_m)
            if corners_overlap(eb, _corners(x, y, tm._h[i], tm._length_l[i], tm._width_l[i])):
                hits.append(tm.vehicles[i].vehicle_id)
    return hits
