"""The compiled traffic loops (``envs.traffic_kernels``) against the Python forms they replace.

``traffic_reference`` keeps those forms as they ran on Python floats; on random scenes (stations,
speeds, the ego on a route edge or on none, blockades, stalled NPCs, gaps at the IDM's floors) every
output must be the same float, bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from envs import traffic_kernels
from envs.intersection import IntersectionEnv
from envs.traffic import _COS_40, LOOKAHEAD_M, MAX_DECEL_MPS2, EgoView, TrafficManager
from tests.envs import traffic_reference as ref
from tests.envs.helpers import traffic_manager


def _manager(n: int, seed: int) -> TrafficManager:
    tm: TrafficManager = traffic_manager(n, seed)
    return tm


def _randomise(tm: TrafficManager, rng: np.random.Generator) -> None:
    """Stations along each route (ends and edge starts included), speeds from standstill to fast, stalls."""
    s, v = [], []
    for veh in tm.vehicles:
        path = veh.path
        starts = path.edge_starts
        pick = rng.integers(5)
        if pick == 0:
            s.append(float(rng.choice(starts)))
        elif pick == 1:
            s.append(float(rng.uniform(-1.0, 1.0)))
        elif pick == 2:
            s.append(float(path.length_m - rng.uniform(0.0, 1.0)))  # at the route's end
        else:
            s.append(float(rng.uniform(0.0, path.length_m)))
        v.append(float(rng.choice([0.0, 0.05, rng.uniform(0.0, 16.0)])))
    tm._set_state(s, v)
    if rng.random() < 0.2 and tm.vehicles:
        tm.stall(tm.vehicles[int(rng.integers(len(tm.vehicles)))].vehicle_id)
    tm._positions()


def _ego(tm: TrafficManager, rng: np.random.Generator) -> EgoView | None:
    pick = rng.integers(4)
    if pick == 0:
        return None
    veh = tm.vehicles[int(rng.integers(len(tm.vehicles)))]
    edge = None if pick == 1 else int(rng.choice(veh.path.edges))
    return EgoView(0.0, 0.0, 0.0, float(rng.uniform(-1.0, 12.0)), float(rng.uniform(4.0, 5.5)), 2.0, edge,
                   float(rng.uniform(-2.0, 40.0)))


def _route(tm: TrafficManager, ego: EgoView | None) -> np.ndarray:
    b = tm._kernel_bank
    return traffic_kernels.route_leaders(np.array((tm._s_list, tm._v_list)), b.npc_f, b.npc_i, b.route_f, b.route_e,
                                         tm._ego_row(ego), tm._blockade_rows(), LOOKAHEAD_M)


@pytest.mark.parametrize("seed", range(4))
def test_route_leaders_match_the_python_form(seed: int) -> None:
    tm = _manager(10, seed)
    rng = np.random.default_rng(50 + seed)
    led = capped = 0
    for trial in range(60):
        if trial == 30:  # blockades from here on (a Mission-v0 feature), two on one edge
            edge = int(tm.vehicles[0].path.edges[0])
            tm.add_blockade(edge, 10.0, 14.0)
            tm.add_blockade(edge, 3.0, 5.0)
            tm.add_blockade(int(tm.vehicles[1].path.edges[-1]), 0.0, 2.0)
        _randomise(tm, rng)
        ego = _ego(tm, rng)
        want = ref.route_leaders(tm, ego, tm._s_list, tm._v_list)
        got = _route(tm, ego).tolist()
        assert got == [list(w) for w in want]
        led += sum(1 for g in want[0] if g < 1e6)
        capped += sum(1 for c in want[4] if math.isfinite(c))
    assert led > 100 and capped > 0  # the scenes exercise leaders and the speed caps


def _capture_contacts(tm: TrafficManager) -> list[list[tuple[int, int]]]:
    calls: list[list[tuple[int, int]]] = []
    tm._record_contacts = calls.append  # type: ignore[method-assign]
    return calls


@pytest.mark.parametrize("seed", range(4))
def test_frame_update_matches_the_pair_sweep_and_idm_forms(seed: int) -> None:
    tm = _manager(12, seed)
    rng = np.random.default_rng(80 + seed)
    dt_s = 1.0 / 15.0
    held = ends = 0
    for trial in range(60):
        _randomise(tm, rng)
        if trial % 3 == 0:  # clustered poses: contacts and same-way pairs
            n = len(tm.vehicles)
            tm._x = rng.uniform(0.0, 25.0, n).round(1).tolist()
            tm._y = rng.uniform(0.0, 6.0, n).round(1).tolist()
            h = rng.choice([0.0, 0.3, math.pi / 2, math.pi], n)
            tm._h, tm._cos, tm._sin = h.tolist(), np.cos(h).tolist(), np.sin(h).tolist()
        ego = _ego(tm, rng)
        route = _route(tm, ego)
        gap, lead_v, _, v0, cap = route.tolist()
        n = len(gap)
        gap = [float(rng.choice([g, 0.05, rng.uniform(0.0, 3.0)])) for g in gap]
        stop_gap = [float(rng.choice([1e6, 0.02, 0.7, rng.uniform(0.0, 30.0)])) for _ in range(n)]
        tm._v_l = tm._v_list
        pose = np.array((tm._x, tm._y, tm._cos, tm._sin))
        calls = _capture_contacts(tm)
        b = tm._kernel_bank
        new, contacts, _, done = traffic_kernels.frame_update(
            np.array((tm._s_list, tm._v_list)), pose, np.array((gap, lead_v, stop_gap)), route, b.npc_f, b.npc_i,
            b.table, tm._pair_reach_m, _COS_40, dt_s, MAX_DECEL_MPS2, np.array((0.0, 0.0, -1.0)))
        g_ref, lv_ref = list(gap), list(lead_v)
        ref.pair_leaders(tm, g_ref, lv_ref)
        assert sorted((a, c) for a, c in contacts.tolist()) == (calls[0] if calls else [])
        s_new, v_new = ref.integrate(tm, tm._s_list, tm._v_list, g_ref, lv_ref, v0, stop_gap, cap, dt_s)
        assert new.tolist() == [s_new, v_new, tm._x, tm._y, tm._cos, tm._sin, tm._h]
        ends_m = [veh.path.length_m for veh in tm.vehicles]
        assert done.tolist() == [i for i, (si, li) in enumerate(zip(s_new, ends_m, strict=True)) if si >= li - 0.5]
        ends += len(done)
        held += sum(1 for sg, v in zip(stop_gap, tm._v_list, strict=True) if sg < 1.0 and v < 0.5)
    assert held > 0 and ends > 0  # the stop-line hold branch ran, NPCs reached their route's end


def test_kernels_compile_without_fast_math() -> None:
    """Exactness rests on IEEE semantics: no kernel may be compiled with fast-math flags."""
    kernels: list[Any] = [traffic_kernels.route_leaders, traffic_kernels.pair_sweep, traffic_kernels.idm_update,
                          traffic_kernels.frame_update]
    for k in kernels:
        assert not k.targetoptions.get("fastmath", False)


def test_empty_bank_builds() -> None:
    tm = _manager(0, 0)
    tm._rebuild_bank()
    assert tm._kernel_bank.npc_f.shape == (0, 12) and tm._kernel_bank.table.shape == (6, 0)


@pytest.mark.parametrize("seed", range(3))
def test_ego_leads_match_the_python_form(seed: int) -> None:
    """Egos on and beside the NPCs' paths ahead (straight box, round bends, across the lane) and far off."""
    tm = _manager(10, seed)
    rng = np.random.default_rng(200 + seed)
    cases = np.zeros(3, dtype=int)
    for _ in range(300):
        _randomise(tm, rng)
        tm._s_l, tm._v_l = tm._s_list, tm._v_list
        i = int(rng.integers(len(tm.vehicles)))
        path = tm.vehicles[i].path
        x, y, h = path.pose_at(min(tm._s_l[i] + float(rng.uniform(-5.0, 45.0)), path.length_m))
        off = float(rng.choice([0.0, rng.uniform(-4.0, 4.0), 30.0]))
        ego = EgoView(x - math.sin(h) * off, y + math.cos(h) * off, h + float(rng.choice([0.0, rng.normal(0, 0.5),
                      math.pi / 2])), float(rng.uniform(-1.0, 10.0)), 5.0, 2.0, None, 0.0)
        gap0 = [float(rng.choice([1e6, rng.uniform(0.0, 30.0)])) for _ in tm.vehicles]
        gap_a, lv_a, gap_b, lv_b = list(gap0), [0.0] * len(gap0), list(gap0), [0.0] * len(gap0)
        pose = np.array((tm._x, tm._y, tm._cos, tm._sin, tm._h))
        tm._ego_leads(gap_a, lv_a, ego, pose, np.array(gap0))
        ref.ego_leads(tm, gap_b, lv_b, ego)
        assert (gap_a, lv_a) == (gap_b, lv_b)
        flagged, rows = traffic_kernels.ego_lead_cases(pose, tm._kernel_bank.npc_f, np.array(
            (ego.x_m, ego.y_m, ego.yaw_rad, 5.0, 2.0)), np.array(gap0), 25.0)
        assert flagged.tolist() == np.flatnonzero(rows[0]).tolist()
        cases += np.bincount(rows[0].astype(int), minlength=3)
    assert (cases > 20).all()  # every case of the box tests occurred


@pytest.mark.parametrize("seed", range(3))
def test_ego_contacts_match_the_python_form(seed: int) -> None:
    """The circumcircle pre-test in ``frame_update`` and the box test after it find the contacts the Python
    form found: egos on, beside and between NPCs, at every yaw."""
    tm = _manager(10, seed)
    rng = np.random.default_rng(300 + seed)
    b = tm._kernel_bank
    hits = 0
    for _ in range(200):
        _randomise(tm, rng)
        k = int(rng.integers(len(tm.vehicles)))
        ego = EgoView(tm._x[k] + float(rng.normal(0.0, 3.0)), tm._y[k] + float(rng.normal(0.0, 3.0)),
                      float(rng.uniform(-math.pi, math.pi)), 5.0, float(rng.uniform(4.0, 5.5)), 2.0, None, 0.0)
        # a standstill frame (no gaps, no speeds): the poses after the update are the poses now
        tm._set_state(tm._s_list, [0.0] * len(tm.vehicles))
        n = len(tm.vehicles)
        route = _route(tm, None)
        pose = np.array((tm._x, tm._y, tm._cos, tm._sin, tm._h))
        new, _, near, _ = traffic_kernels.frame_update(
            np.array((tm._s_list, tm._v_list)), pose, np.array(([1e6] * n, [0.0] * n, [1e6] * n)), route, b.npc_f,
            b.npc_i, b.table, tm._pair_reach_m, _COS_40, 1.0 / 15.0, MAX_DECEL_MPS2,
            np.array((ego.x_m, ego.y_m, math.hypot(ego.length_m, ego.width_m))))
        tm._x, tm._y, tm._cos, tm._sin, tm._h = new[2:].tolist()
        got = tm._collisions(ego, near.tolist())
        assert got == ref.collisions(tm, ego)
        hits += len(got)
    assert hits > 20


def test_frame_rows_are_reused_only_while_the_lists_are_theirs() -> None:
    env = IntersectionEnv(config={"vehicles_count": 6, "traffic_density": 12.0, "judge": False})
    env.reset(seed=3)
    tm = env.traffic
    reused = 0
    for k in range(40):
        env.step(0)
        sv, pose = tm._frame_arrays()
        assert sv.tolist() == [tm._s_list, tm._v_list]
        assert pose.tolist() == [tm._x, tm._y, tm._cos, tm._sin, tm._h]
        if tm._frame is not None and sv.base is tm._frame[0]:
            reused += 1
        if k == 20:  # lists replaced from outside: the rows must not be reused
            tm.v = np.array(tm._v_list) * 0.5
            sv, _ = tm._frame_arrays()
            assert sv.base is not tm._frame[0] and sv[1].tolist() == tm._v_list
    assert reused > 20
