"""The policy interface, the registry, the FSM policy on a real env episode, the IDM and random baselines."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import annieway_gym  # noqa: F401  (registers the envs)
from annieway_gym.types import EpisodeInit, Trajectory, WorldSnapshot
from fsm_baseline.params import PlannerParams, load_preset
from policies.base import ACTION_TYPES, Policy
from policies.fsm import FsmPolicy
from policies.idm import IdmPolicy
from policies.random_policy import META_ACTION_NAMES, RandomPolicy
from policies.registry import (
    UnknownPolicyError,
    make_policy,
    policy_action_type,
    policy_names,
    register_policy,
)


def episode(env_id: str, policy: Policy, seed: int = 0, max_steps: int | None = None,
            **config: Any) -> tuple[list[dict[str, Any]], dict[str, Any], EpisodeInit]:
    """Run one episode; the policy infos of every step, the last env info and the episode's init."""
    env = gym.make(env_id, config={**policy.env_config(), **config})
    try:
        policy.attach(env.action_space)
        obs, info = env.reset(seed=seed)
        init = info["episode"]
        policy.reset(init, seed=seed)
        world = info["world"]
        infos: list[dict[str, Any]] = []
        steps = 0
        while True:
            action = policy.act(obs, world)
            infos.append(policy.info())
            obs, _, terminated, truncated, info = env.step(action)
            world = info["world"]
            steps += 1
            if terminated or truncated or (max_steps is not None and steps >= max_steps):
                return infos, info, init
    finally:
        env.close()


# --- interface and registry ------------------------------------------------------------------------
def test_registry_lists_and_builds_the_builtin_policies() -> None:
    assert {"fsm", "idm", "random"} <= set(policy_names())
    for name in ("fsm", "idm", "random"):
        policy = make_policy(name)
        assert isinstance(policy, Policy)
        assert policy.name == name
        assert policy.action_type in ACTION_TYPES
        assert policy.action_type == policy_action_type(name)
        assert policy.env_config()["action"]["type"] == policy.action_type
    assert make_policy("fsm").action_type == "trajectory"
    assert make_policy("random").action_type == "meta"


def test_unknown_policy_names_the_known_ones() -> None:
    with pytest.raises(UnknownPolicyError, match=r"unknown policy 'nope' \(known: .*fsm.*idm.*random"):
        make_policy("nope")


def test_register_policy() -> None:
    class Still(RandomPolicy):
        name = "still-test"

    register_policy("still-test", Still)
    assert "still-test" in policy_names()
    assert isinstance(make_policy("still-test", n_actions=3), Still)
    with pytest.raises(ValueError, match="alphanumeric"):
        register_policy("bad name", Still)


def test_policy_is_abstract() -> None:
    with pytest.raises(TypeError):
        Policy()  # type: ignore[abstract]


def test_fsm_kwargs() -> None:
    p = PlannerParams().replace(max_accel_mps2=1.0)
    built = make_policy("fsm", params=p)
    assert isinstance(built, FsmPolicy) and built.params.max_accel_mps2 == 1.0
    preset = make_policy("fsm", preset="cautious")
    assert isinstance(preset, FsmPolicy) and preset.params == load_preset("cautious")
    with pytest.raises(ValueError, match="either params or preset"):
        FsmPolicy(params=p, preset="default")


# --- the FSM policy on a real episode --------------------------------------------------------------
def test_fsm_policy_drives_an_intersection_episode() -> None:
    policy = FsmPolicy()
    infos, last, init = episode("annieway/Intersection-v0", policy, seed=0, max_steps=40)
    assert len(infos) == 40
    info = infos[-1]
    assert set(info) >= {"active_state", "active_states", "transitions", "states_visited", "cycle_time_s",
                         "error", "status", "cycles", "mean_cycle_time_s", "max_cycle_time_s"}
    assert info["error"] is None
    assert info["cycles"] == 40
    assert info["active_state"] in info["active_states"]
    assert "Active" in info["states_visited"]
    assert set(info["states_visited"]) >= set(info["active_states"])
    assert info["states_visited"] == sorted(info["states_visited"])
    # the chart's trace: some cycle took transitions, each with source, target and the entered states
    trace = [t for i in infos for t in i["transitions"]]
    assert trace and all({"source", "target", "reason", "entered", "exited"} <= set(t) for t in trace)
    assert all(set(t["entered"]) <= set(info["states_visited"]) for t in trace)
    assert all(i["cycle_time_s"] > 0 for i in infos)
    assert last["world"].ego.pose.is_finite()
    assert last["world"].ego.pose.distance_to(init.start_pose) > 5.0  # it drove towards the intersection


def test_fsm_policy_reset_clears_the_episode() -> None:
    policy = FsmPolicy()
    env = gym.make("annieway/Intersection-v0", config=policy.env_config())
    try:
        _, info = env.reset(seed=1)
        policy.reset(info["episode"], seed=1)
        policy.act(None, info["world"])
        assert policy.info()["cycles"] == 1
        _, info = env.reset(seed=2)
        policy.reset(info["episode"], seed=2)
        assert policy.info()["cycles"] == 0
        assert policy.info()["mean_cycle_time_s"] is None
    finally:
        env.close()


# --- IDM --------------------------------------------------------------------------------------------
def test_idm_follows_the_route_and_emits_valid_trajectories() -> None:
    policy = IdmPolicy()
    infos, last, _ = episode("annieway/LaneChange-v0", policy, seed=0, max_steps=20)
    assert all(i["error"] is None for i in infos)
    assert {i["active_state"] for i in infos} <= {"cruise", "follow"}
    assert infos[-1]["states_visited"] == []
    assert last["world"].ego.speed_mps > 1.0  # it drives


def test_idm_trajectory_shape() -> None:
    policy = IdmPolicy()
    env = gym.make("annieway/Intersection-v0", config=policy.env_config())
    try:
        _, info = env.reset(seed=0)
        policy.reset(info["episode"])
        world: WorldSnapshot = info["world"]
        traj = policy.act(None, world)
        assert isinstance(traj, Trajectory)
        assert len(traj) > 5
        assert float(np.max(np.abs(traj.curvature_1pm))) <= 1.0
        assert traj.start_time_s == pytest.approx(world.time_s)
        assert np.hypot(traj.x_m[0] - world.ego.pose.x_m, traj.y_m[0] - world.ego.pose.y_m) < 3.0
    finally:
        env.close()


def test_idm_without_a_route_stands_still() -> None:
    policy = IdmPolicy()
    env = gym.make("annieway/Intersection-v0", config=policy.env_config())
    try:
        _, info = env.reset(seed=0)
        init: EpisodeInit = info["episode"]
        bad = EpisodeInit(init.road_graph, type(init.mission)(checkpoints=(987654,)), init.start_pose)
        policy.reset(bad)
        assert policy.info()["error"] and "cannot be planned" in policy.info()["error"]
        traj = policy.act(None, info["world"])
        assert float(traj.v_mps[-1]) == 0.0
        assert policy.info()["active_state"] == "stop"
    finally:
        env.close()


# --- random -----------------------------------------------------------------------------------------
def test_random_policy_is_seeded_by_reset() -> None:
    def draws(seed: int) -> list[int]:
        p = RandomPolicy()
        p.reset(None, seed=seed)  # type: ignore[arg-type]  # the random policy ignores the init
        return [p.act(None, None) for _ in range(50)]  # type: ignore[arg-type]

    assert draws(3) == draws(3)
    assert draws(3) != draws(4)
    assert set(draws(5)) <= set(range(len(META_ACTION_NAMES)))
    assert len(set(draws(5))) > 3


def test_random_policy_takes_its_size_from_the_action_space() -> None:
    policy = RandomPolicy()
    infos, _, _ = episode("annieway/Intersection-v0", policy, seed=0, max_steps=10)
    assert policy.n_actions == 7
    assert all(0 <= i["action"] < 7 and i["active_state"] in META_ACTION_NAMES for i in infos)
    with pytest.raises(ValueError):
        RandomPolicy(n_actions=0)
