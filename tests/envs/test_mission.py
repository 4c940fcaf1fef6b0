"""Mission-v0 blockades: on the route, feasible, and unknown to the planner."""

from __future__ import annotations

from annieway_gym import DARPA_DIR
from annieway_gym.routing import MissionPlanner
from tests.envs.helpers import make


def test_blockades_lie_on_the_route_leave_the_mission_feasible_and_are_not_told() -> None:
    mdf = str(DARPA_DIR / "nqe_area_c_mdf.txt")
    for seed in range(4):
        env = make("annieway/Mission-v0", mdf=mdf, blockades_count=2, vehicles_count=0, action={"type": "trajectory"})
        _, info = env.reset(seed=seed)
        base = env.unwrapped
        init = info["episode"]
        assert not init.road_graph.blocked_edges  # the planner has to find them
        assert len(base.obstacles) == 2 and len(base._blockaded) == 2
        assert base._blockaded <= set(base.route.edges)
        assert info["blockades_placed"] == [base.graph.edge_name(e) for e in sorted(base._blockaded)]
        for e in base._blockaded:
            init.road_graph.mark_blocked(e)
        try:
            MissionPlanner(init.road_graph).plan(init.mission, init.start_pose)  # raises if infeasible
        finally:
            init.road_graph.clear_blocked()
        env.close()


def test_auto_duration_allows_for_the_way_round_the_blockades() -> None:
    mdf = str(DARPA_DIR / "nqe_area_c_mdf.txt")
    plain = make("annieway/Mission-v0", mdf=mdf, vehicles_count=0)
    plain.reset(seed=0)
    blocked = make("annieway/Mission-v0", mdf=mdf, vehicles_count=0, blockades_count=1)
    blocked.reset(seed=0)
    route_s = plain.unwrapped.route.expected_time_s
    assert plain.unwrapped.episode_duration_s == max(60.0, 1.5 * route_s + 60.0)
    assert blocked.unwrapped.episode_duration_s >= plain.unwrapped.episode_duration_s + 1.5 * route_s


def test_fewer_blockades_than_asked_when_no_further_one_leaves_the_mission_feasible() -> None:
    """NQE area A drives one loop again and again: with one lane of it blocked, every other lane on the
    route is needed, so a second blockade is not placed, and the reset's info says so."""
    env = make("annieway/Mission-v0", blockades_count=2, vehicles_count=0, action={"type": "trajectory"})
    _, info = env.reset(seed=0)
    assert len(info["blockades_placed"]) == 1 == len(env.unwrapped.obstacles)
    env.close()
