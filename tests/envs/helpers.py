"""Shared helpers for the env tests."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import annieway_gym  # noqa: F401  (registers the envs)

ENV_IDS = ("annieway/Intersection-v0", "annieway/LaneChange-v0", "annieway/Zone-v0", "annieway/Mission-v0")
FAST_MISSION = {"vehicles_count": 4}


def make(env_id: str, **config: Any) -> gym.Env:
    return gym.make(env_id, config=config or None)


def hold_still(env: gym.Env) -> Any:
    """A trajectory action that stops the ego where it is (the planner's 'stand still')."""
    return env.unwrapped.action_space.sample()


def traffic_manager(n: int, seed: int) -> Any:
    """An Intersection-v0 traffic manager with ``n`` NPCs spawned on random routes at random stations."""
    from envs.intersection import IntersectionEnv

    env = IntersectionEnv(config={"vehicles_count": 0, "traffic_density": 0.0, "judge": False})
    env.reset(seed=seed)
    tm = env.traffic
    rng = np.random.default_rng(seed)
    for _ in range(n):
        arm = int(rng.integers(4))
        edges = env.npc_route(arm, (arm + 1 + int(rng.integers(3))) % 4)
        tm.spawn(edges, rng, station_m=float(rng.uniform(0.0, 60.0)), clearance_m=0.0)
    tm._positions()
    return tm
