"""The traffic rules on their own: full stops at the line, 4-way-stop order, no NPC collisions."""

from __future__ import annotations

import pytest

from envs.intersection import IntersectionEnv
from envs.traffic import WAITING
from tests.envs.helpers import hold_still


def _env(**config: object) -> IntersectionEnv:
    base = {"action": {"type": "trajectory"}, "policy_frequency": 2, "simulation_frequency": 10, "duration": 60.0,
            "terminate_on_collision": False, "judge": False}
    return IntersectionEnv(config={**base, **config})


def _run(env: IntersectionEnv, seed: int, seconds: float, on_frame=None) -> None:
    env.reset(seed=seed)
    while env.sim_time_s < seconds:
        env.step(hold_still(env))
        if on_frame is not None:
            on_frame(env)


def test_npc_stops_within_a_metre_of_the_stop_line() -> None:
    env = _env(layout="all_way_stop", vehicles_count=4, traffic_density=6.0)
    gaps: dict[int, float] = {}

    def record(e: IntersectionEnv) -> None:
        tm = e.traffic
        for i, veh in enumerate(tm.vehicles):
            for cr in tm.crossings[i]:
                if cr.state == WAITING and veh.vehicle_id not in gaps:
                    gaps[veh.vehicle_id] = cr.s_entry_m - float(tm.s[i]) - veh.LENGTH / 2

    for seed in range(3):
        _run(env, seed, 30.0, record)
    assert len(gaps) >= 5
    assert all(-0.05 <= g <= 1.0 for g in gaps.values()), gaps


def test_all_way_stop_goes_in_arrival_order() -> None:
    env = _env(layout="all_way_stop", vehicles_count=6, traffic_density=10.0, max_vehicles=12)
    checked = 0
    for seed in range(4):
        _run(env, seed, 40.0)
        st = env.traffic.states[0]
        arrival = {vid: t for t, vid in st.arrivals if vid != 0}
        order = [vid for _, vid in sorted(st.entered) if vid in arrival]
        times = [arrival[v] for v in order]
        assert times == sorted(times), (seed, list(zip(order, times, strict=True)))
        checked += len(order)
    assert checked >= 10


def _collision_free(episodes: int, layout: str) -> None:
    env = _env(layout=layout, vehicles_count=6, traffic_density=12.0, max_vehicles=12, duration=30.0)
    for seed in range(episodes):
        _run(env, seed, 30.0)
        assert not env.traffic.npc_collisions, (seed, env.traffic.npc_collisions[:3])


@pytest.mark.parametrize("layout", ["all_way_stop", "priority"])
def test_npcs_never_collide(layout: str) -> None:
    _collision_free(15, layout)


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["all_way_stop", "priority"])
def test_npcs_never_collide_200_episodes(layout: str) -> None:
    _collision_free(100, layout)


def test_idm_parameters_are_per_instance() -> None:
    from highway_env.vehicle.behavior import IDMVehicle

    before = (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX, IDMVehicle.COMFORT_ACC_MIN)
    env = _env(vehicles_count=6)
    env.reset(seed=0)
    params = {v.idm for v in env.traffic.vehicles}
    assert len(params) == len(env.traffic.vehicles)  # drawn per vehicle
    assert (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX, IDMVehicle.COMFORT_ACC_MIN) == before

