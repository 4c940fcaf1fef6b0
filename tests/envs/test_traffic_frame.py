"""The traffic frame's parts against their all-pairs array definitions.

The frame runs on Python floats and compiled loops (see ``envs.traffic.TrafficManager.step``); these
tests pin it to the straightforward array formulation: the same leaders, gaps and contacts, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs import traffic_kernels
from envs.intersection import IntersectionEnv
from envs.road_builder import RoutePath
from envs.traffic import _COS_40, EgoView, TrafficManager, _box, boxes_overlap
from tests.envs.helpers import traffic_manager


def _manager(n: int, seed: int) -> TrafficManager:
    tm: TrafficManager = traffic_manager(n, seed)
    return tm


def _scatter(tm: TrafficManager, rng: np.random.Generator, spread_m: float) -> None:
    """Random poses, clustered so that leaders, ties of direction and contacts all occur."""
    n = len(tm.vehicles)
    tm._x = rng.uniform(0.0, spread_m, n).round(1).tolist()
    tm._y = rng.uniform(0.0, spread_m / 4, n).round(1).tolist()
    tm._h = rng.choice([0.0, 0.3, math.pi / 2, math.pi, -0.2], n).tolist()
    tm._cos, tm._sin = np.cos(tm._h).tolist(), np.sin(tm._h).tolist()
    tm._v_l = rng.uniform(0.0, 10.0, n).tolist()


def _reference(tm: TrafficManager, gap: np.ndarray, lead_v: np.ndarray) -> list[tuple[int, int]]:
    """The all-pairs array form: leaders into ``gap``/``lead_v``, and the index pairs that touch."""
    xy, h = np.column_stack([tm._x, tm._y]), np.array(tm._h)
    c, s = np.cos(h), np.sin(h)
    length, width = np.array(tm._length_l), np.array(tm._width_l)
    diag = np.hypot(length, width)
    n = len(h)
    dx = xy[None, :, 0] - xy[:, None, 0]
    dy = xy[None, :, 1] - xy[:, None, 1]
    near = dx * dx + dy * dy < ((diag[:, None] + diag[None, :]) / 2) ** 2
    close = np.nonzero(np.triu(near, 1))
    touching = [(a, b) for a, b in zip(close[0].tolist(), close[1].tolist(), strict=True)
                if boxes_overlap(_box(xy[a, 0], xy[a, 1], h[a], length[a], width[a]),
                                 _box(xy[b, 0], xy[b, 1], h[b], length[b], width[b]))]
    lon = dx * c[:, None] + dy * s[:, None]
    lat = -dx * s[:, None] + dy * c[:, None]
    same_way = c[:, None] * c[None, :] + s[:, None] * s[None, :] > _COS_40
    reach = (width[:, None] + width[None, :]) / 2 + 0.3
    g = lon - (length[:, None] + length[None, :]) / 2
    hit = (lon > 0) & (lon < 40.0) & (np.abs(lat) < reach) & same_way
    g = np.where(hit, g, 1e6)
    j = np.argmin(g, axis=1)
    gj = g[np.arange(n), j]
    better = gj < gap
    gap[better] = gj[better]
    lead_v[better] = np.array(tm._v_l)[j[better]]
    return touching


@pytest.mark.parametrize("seed", range(6))
def test_pair_leaders_and_contacts_match_the_all_pairs_form(seed: int) -> None:
    tm = _manager(12, seed)
    rng = np.random.default_rng(100 + seed)
    for trial in range(40):
        _scatter(tm, rng, spread_m=30.0 if trial % 2 else 120.0)
        n = len(tm._x)
        gap0 = rng.choice([1e6, 5.0, 20.0], n)
        ref_gap, ref_v = gap0.copy(), np.zeros(n)
        touching = _reference(tm, ref_gap, ref_v)
        gap, lead_v = gap0.copy(), np.zeros(n)
        tm.npc_collisions.clear()
        pose = np.array((tm._x, tm._y, tm._cos, tm._sin))
        contacts = traffic_kernels.pair_sweep(pose, np.array(tm._v_l), tm._kernel_bank.npc_f, tm._pair_reach_m,
                                              _COS_40, gap, lead_v)
        tm._record_contacts(sorted((a, b) for a, b in contacts.tolist()))
        assert gap.tolist() == ref_gap.tolist()
        assert lead_v.tolist() == ref_v.tolist()
        ids = [(tm.vehicles[a].vehicle_id, tm.vehicles[b].vehicle_id) for a, b in touching]
        assert [(p.a, p.b) for p in tm.npc_collisions] == ids


@pytest.mark.parametrize("seed", range(3))
def test_positions_match_the_path_pose(seed: int) -> None:
    """The per-NPC pose lookup gives the path's own pose at the station (to rounding of the shifted axis)."""
    tm = _manager(8, seed)
    tm.s = np.array([float(s) + 7.3 * k for k, s in enumerate(tm.s.tolist())])
    tm._dirty = True
    tm._positions()
    for i, veh in enumerate(tm.vehicles):
        path: RoutePath = veh.path
        x, y, h = path.pose_at(float(tm.s[i]))
        assert tm.xy[i].tolist() == pytest.approx([x, y], abs=1e-6)
        assert tm.heading[i] == pytest.approx(h)


def test_path_projection_matches_a_global_search() -> None:
    tm = _manager(4, 0)
    rng = np.random.default_rng(0)
    for veh in tm.vehicles:
        path: RoutePath = veh.path
        for _ in range(50):
            s = float(rng.uniform(0.0, path.length_m))
            x, y, h = path.pose_at(s)
            off = float(rng.uniform(-2.0, 2.0))
            px, py = x - math.sin(h) * off, y + math.cos(h) * off
            s_hint, lat_hint = path.project(px, py, hint_m=s + float(rng.uniform(-5.0, 5.0)))
            s_all, lat_all = path.project(px, py)
            assert s_hint == pytest.approx(s_all, abs=1e-9)
            assert lat_hint == pytest.approx(lat_all, abs=1e-9)
            assert abs(lat_all) == pytest.approx(abs(off), abs=0.05)


@pytest.mark.parametrize("seed", range(2))
def test_frame_poses_are_the_positions_of_the_new_stations(seed: int) -> None:
    """``sync`` and ``object_arrays`` reuse the poses the frame's IDM pass set: they are ``_positions``'s."""
    env = IntersectionEnv(config={"vehicles_count": 6, "traffic_density": 12.0, "judge": False})
    env.reset(seed=seed)
    tm = env.traffic
    reused = 0
    for _ in range(10):
        env.step(0)
        if not (tm._dirty or tm._pose_of != tm._s_version or len(tm._x) != len(tm.vehicles)):
            reused += 1
        kept = (list(tm._x), list(tm._y), list(tm._h), list(tm._cos), list(tm._sin))
        tm._ensure_positions()
        tm._positions()
        assert (tm._x, tm._y, tm._h, tm._cos, tm._sin) == kept
    assert reused > 0


def _ego_leads_reference(tm: TrafficManager, gap: list[float], lead_v: list[float], ego: EgoView) -> None:
    """The ego-lead check with the path projection always run (the form before the distance bound)."""
    for i, (x, y, ci, si) in enumerate(zip(tm._x, tm._y, tm._cos, tm._sin, strict=True)):
        dx, dy = ego.x_m - x, ego.y_m - y
        lon = dx * ci + dy * si
        if not 0 < lon < 40.0:
            continue
        hi, wi, li = tm._h[i], tm._width_l[i], tm._length_l[i]
        lat = -dx * si + dy * ci
        rel = ego.yaw_rad - hi
        across_e = 0.5 * (abs(math.sin(rel)) * ego.length_m + abs(math.cos(rel)) * ego.width_m)
        if not abs(lat) < wi / 2 + across_e + 0.3:
            if math.hypot(lon, lat) < 25.0:  # round a bend: where the NPC's own path ahead passes the ego
                s_e, lat_path = tm.vehicles[i].path.project(ego.x_m, ego.y_m, hint_m=tm._s_l[i] + math.hypot(lon, lat))
                g = s_e - tm._s_l[i] - li / 2 - ego.length_m / 2
                if s_e > tm._s_l[i] and abs(lat_path) < wi / 2 + across_e + 0.3 and g < gap[i]:
                    gap[i] = g
                    lead_v[i] = max(ego.speed_mps * math.cos(ego.yaw_rad - hi), 0.0)
            continue
        g = lon - li / 2 - ego.length_m / 2
        if not g < gap[i]:
            continue
        s_e, lat_path = tm.vehicles[i].path.project(ego.x_m, ego.y_m, hint_m=tm._s_l[i] + lon)
        if s_e > tm._s_l[i] and abs(lat_path) >= wi / 2 + across_e + 0.3:
            continue
        gap[i] = g
        lead_v[i] = max(ego.speed_mps * math.cos(ego.yaw_rad - hi), 0.0)


@pytest.mark.parametrize("seed", range(3))
def test_ego_lead_distance_bound_decides_as_the_projection(seed: int) -> None:
    """Skipping the projection where the ego is near the path at the hint gives the same leads, on and off
    the paths (beside them by about the bound too), through turns and at path ends."""
    tm = _manager(10, seed)
    tm._s_l, tm._v_l = tm.s.tolist(), tm.v.tolist()
    rng = np.random.default_rng(seed)
    led = 0
    for _ in range(400):
        i = int(rng.integers(len(tm.vehicles)))
        path: RoutePath = tm.vehicles[i].path
        s = min(tm._s_l[i] + float(rng.uniform(-5.0, 45.0)), path.length_m + 3.0)
        x, y, h = path.pose_at(s)
        off = float(rng.choice([rng.uniform(-0.5, 0.5), rng.uniform(-3.0, 3.0), 2.25, -2.25]))
        yaw = h + float(rng.normal(0.0, 0.3))
        ego = EgoView(x - math.sin(h) * off, y + math.cos(h) * off, yaw, float(rng.uniform(0, 10)), 5.0, 2.0,
                      None, 0.0)
        gap0 = [float(rng.choice([1e6, rng.uniform(0.0, 30.0)])) for _ in tm.vehicles]
        lv0 = [0.0] * len(tm.vehicles)
        gap_a, lv_a, gap_b, lv_b = list(gap0), list(lv0), list(gap0), list(lv0)
        tm._ego_leads(gap_a, lv_a, ego)
        _ego_leads_reference(tm, gap_b, lv_b, ego)
        assert (gap_a, lv_a) == (gap_b, lv_b)
        led += sum(1 for a, b in zip(gap_a, gap0, strict=True) if a != b)
    assert led > 50


def _project_array(path: RoutePath, x: float, y: float, hint: float | None) -> tuple[float, float]:
    """``RoutePath.project``'s array form (before the branch and bound over runs of segments)."""
    from bisect import bisect_left

    n = len(path.points)
    if hint is not None and n > 2:
        lo = max(bisect_left(path.cum_list, hint - 30.0) - 1, 0)
        hi = min(bisect_left(path.cum_list, hint + 30.0) + 1, n - 1)
    else:
        lo, hi = 0, n - 1
    if hi <= lo:
        return 0.0, 0.0
    sx, sy, l2 = path._sx[lo:hi], path._sy[lo:hi], path._l2[lo:hi]
    rx, ry = x - path._ax[lo:hi], y - path._ay[lo:hi]
    t = np.minimum(np.maximum((rx * sx + ry * sy) / l2, 0.0), 1.0)
    ex, ey = rx - sx * t, ry - sy * t
    i = int((ex * ex + ey * ey).argmin())
    ln = math.sqrt(path._l2_list[lo + i])
    lat = (float(sx[i]) * float(ry[i]) - float(sy[i]) * float(rx[i])) / ln
    return path.cum_list[lo + i] + float(t[i]) * ln, lat


@pytest.mark.parametrize("seed", range(3))
def test_path_projection_is_the_array_form(seed: int) -> None:
    """The branch and bound over runs of segments gives the array scan's projection: on and off the routes,
    at vertices (ties), hinted and global, and on a route that doubles back on itself (exact ties)."""
    paths = _synthetic_paths(seed)
    rng = np.random.default_rng(seed)
    for path in paths:
        for _ in range(150):
            s = float(rng.uniform(-5.0, path.length_m + 5.0))
            x, y, h = path.pose_at(s)
            off = float(rng.choice([0.0, rng.uniform(-4.0, 4.0), rng.uniform(-40.0, 40.0)]))
            px, py = x - math.sin(h) * off, y + math.cos(h) * off
            if rng.random() < 0.2:
                k = int(rng.integers(len(path.points)))
                px, py = float(path.points[k, 0]), float(path.points[k, 1])
            hint = None if rng.random() < 0.3 else s + float(rng.uniform(-40.0, 40.0))
            assert path.project(px, py, hint_m=hint) == _project_array(path, px, py, hint)


def test_a_contact_in_the_frame_an_npc_ends_its_route_is_registered() -> None:
    """An NPC that reaches the end of its route in the very frame it touches the ego is removed in that
    frame; the env still records the contact (with the NPC's speed and place as the step saw them)."""
    env = IntersectionEnv(config={"vehicles_count": 0, "traffic_density": 0.0, "action": {"type": "continuous"}})
    env.reset(seed=0)
    tm = env.traffic
    edges = env.npc_route(0, 2)
    npc = tm.spawn(edges, np.random.default_rng(0), station_m=tm.index.route_path(env.graph, edges).length_m - 0.6,
                   speed_mps=3.0, clearance_m=0.0)
    assert npc is not None
    tm._positions()
    x, y, h = tm._x[0], tm._y[0], tm._h[0]
    env.vehicle.plant.pose = type(env.vehicle.plant.pose)(x - 1.0 * math.cos(h), y - 1.0 * math.sin(h), h)
    hits = tm.step(0.1, env.ego_view())
    assert hits == [npc.vehicle_id] and not tm.vehicles  # touched, and gone at its route's end
    env._register_hits(hits)
    assert npc.vehicle_id in env.collided_with
    speed, hx, hy = tm.hit_states[npc.vehicle_id]
    assert speed > 0.0 and math.hypot(hx - x, hy - y) < 1.0


def test_an_ego_standing_across_the_lane_round_a_bend_leads_the_npc() -> None:
    """The NPC's straight box ahead points off its turning path; the ego standing across that path 14 m
    further along it (outside the box) still leads it, at the path distance."""
    env = IntersectionEnv(config={"vehicles_count": 0, "traffic_density": 0.0, "judge": False})
    env.reset(seed=0)
    tm = env.traffic
    edges = env.npc_route(0, 1)  # a left turn
    path = tm.index.route_path(env.graph, edges)
    turn = env.graph.edges[edges[3]]  # the connector through the intersection
    s_turn = sum(env.graph.edges[e].length_m for e in edges[:3])
    npc = tm.spawn(edges, np.random.default_rng(0), station_m=s_turn - 2.0, speed_mps=6.0, clearance_m=0.0)
    assert npc is not None and turn.length_m > 10.0
    tm._positions()
    tm._s_l, tm._v_l = tm.s.tolist(), tm.v.tolist()
    x, y, h = path.pose_at(s_turn + 12.0)
    ego = EgoView(x, y, h + math.pi / 2, 0.0, 5.0, 2.0, None, 0.0)  # across the path
    dx, dy = x - tm._x[0], y - tm._y[0]
    lat = -dx * tm._sin[0] + dy * tm._cos[0]
    assert abs(lat) > 1.0 + 2.5 + 0.3  # outside the straight box ahead
    gap, lead_v = [1e6], [0.0]
    tm._ego_leads(gap, lead_v, ego)
    assert gap[0] == pytest.approx(14.0 - 2.4 - 2.5, abs=0.5) and lead_v[0] == 0.0


def _synthetic_paths(seed: int) -> list[RoutePath]:
    """Intersection routes, plus a route that doubles back on itself (sharp turns at its vertices)."""
    tm = _manager(6, seed)
    paths = [veh.path for veh in tm.vehicles]
    env = IntersectionEnv(config={"vehicles_count": 0, "judge": False})
    env.reset(seed=seed)
    g = env.graph
    out_and_back = [e.index for e in g.edges if e.kind.name == "LANE"][:1]
    rev = [e.index for e in g.edges if e.kind.name == "LANE" and e.src == g.edges[out_and_back[0]].dst]
    if rev:
        paths.append(RoutePath(g, out_and_back + rev[:1]))
    return paths


def _distance_to_path(path: RoutePath, x: float, y: float) -> float:
    rx, ry = x - path._ax, y - path._ay
    t = np.clip((rx * path._sx + ry * path._sy) / path._l2, 0.0, 1.0)
    return float(np.sqrt(((rx - path._sx * t) ** 2 + (ry - path._sy * t) ** 2).min()))


@pytest.mark.parametrize("seed", range(2))
def test_clearance_bound_is_below_the_distance_to_the_path(seed: int) -> None:
    """``clearance_lb_m`` never exceeds the distance to the path, and is close to it (within a cell) below the cap:
    on the path, beside it, far away, on cell borders."""
    rng = np.random.default_rng(seed)
    for path in _synthetic_paths(seed):
        for _ in range(300):
            x, y, h = path.pose_at(float(rng.uniform(-5.0, path.length_m + 5.0)))
            off = float(rng.choice([0.0, rng.uniform(-3.0, 3.0), rng.uniform(-30.0, 30.0)]))
            px, py = x - math.sin(h) * off, y + math.cos(h) * off
            if rng.random() < 0.2:
                px, py = float(np.round(px * 2.0) / 2.0), float(np.round(py * 2.0) / 2.0)  # on cell borders
            d = _distance_to_path(path, px, py)
            lb = path.clearance_lb_m(px, py)
            assert 0.0 <= lb <= d
            assert lb >= min(d, 8.0) - 0.71
        for _ in range(300):  # about the cap away, where the tiles leave distant runs of segments out
            x, y, h = path.pose_at(float(rng.uniform(0.0, path.length_m)))
            off = float(rng.choice([-1.0, 1.0]) * rng.uniform(7.0, 10.0))
            px, py = x - math.sin(h) * off, y + math.cos(h) * off
            assert path.clearance_lb_m(px, py) <= _distance_to_path(path, px, py)


@pytest.mark.parametrize("seed", range(3))
def test_surely_off_agrees_with_the_projection(seed: int) -> None:
    """Where ``surely_off`` says so, the hinted projection has a lateral offset of at least the reach or a station of
    at most ``after_m``: beside the paths, round their turns, past their ends, and where they double back."""
    rng = np.random.default_rng(seed)
    certified = 0
    for path in _synthetic_paths(seed):
        for _ in range(400):
            s = float(rng.uniform(-5.0, path.length_m + 5.0))
            x, y, h = path.pose_at(s)
            off = float(rng.choice([rng.uniform(-3.0, 3.0), rng.uniform(-8.0, 8.0), rng.uniform(-25.0, 25.0)]))
            along = float(rng.uniform(-10.0, 10.0)) if rng.random() < 0.3 else 0.0
            px, py = x - math.sin(h) * off + math.cos(h) * along, y + math.cos(h) * off + math.sin(h) * along
            after = min(max(s + float(rng.uniform(-25.0, 5.0)), 0.0), path.length_m)
            hint = after + float(rng.uniform(0.0, 25.0))
            reach = float(rng.uniform(1.5, 4.5))
            if path.surely_off(px, py, hint, after, reach):
                certified += 1
                s_e, lat = path.project(px, py, hint_m=hint)
                assert abs(lat) >= reach or s_e <= after
    assert certified > 300


@pytest.mark.parametrize("seed", range(3))
def test_ego_leads_with_the_clearance_bound_are_the_projections(seed: int) -> None:
    """The ego-lead check with egos beside the NPCs' paths (where the clearance bound passes over the projection)
    gives the leads of the form that always projects."""
    tm = _manager(10, seed)
    tm._s_l, tm._v_l = tm.s.tolist(), tm.v.tolist()
    rng = np.random.default_rng(10 + seed)
    skipped = [0]
    for veh in tm.vehicles:
        path = veh.path
        original = path.surely_off

        def counting(*args: float, _f: object = original) -> bool:
            out = _f(*args)  # type: ignore[operator]
            skipped[0] += bool(out)
            return bool(out)

        path.surely_off = counting  # type: ignore[method-assign]
    for _ in range(400):
        i = int(rng.integers(len(tm.vehicles)))
        path = tm.vehicles[i].path
        s = min(tm._s_l[i] + float(rng.uniform(-5.0, 30.0)), path.length_m + 3.0)
        x, y, h = path.pose_at(s)
        off = float(rng.choice([rng.uniform(-8.0, 8.0), rng.uniform(2.0, 5.0), -rng.uniform(2.0, 5.0)]))
        yaw = h + float(rng.choice([0.0, math.pi / 2, rng.normal(0.0, 0.5)]))
        ego = EgoView(x - math.sin(h) * off, y + math.cos(h) * off, yaw, float(rng.uniform(0, 10)), 5.0, 2.0, None, 0.0)
        gap0 = [float(rng.choice([1e6, rng.uniform(0.0, 30.0)])) for _ in tm.vehicles]
        gap_a, lv_a, gap_b, lv_b = list(gap0), [0.0] * len(gap0), list(gap0), [0.0] * len(gap0)
        tm._ego_leads(gap_a, lv_a, ego)
        _ego_leads_reference(tm, gap_b, lv_b, ego)
        assert (gap_a, lv_a) == (gap_b, lv_b)
    assert skipped[0] > 100
