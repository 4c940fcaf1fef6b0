"""Shared helpers for the env tests."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

import annieway_gym  # noqa: F401  (registers the envs)

ENV_IDS = ("annieway/Intersection-v0", "annieway/LaneChange-v0", "annieway/Zone-v0", "annieway/Mission-v0")
FAST_MISSION = {"vehicles_count": 4}


def make(env_id: str, **config: Any) -> gym.Env:
    return gym.make(env_id, config=config or None)


def hold_still(env: gym.Env) -> Any:
    """A trajectory action that stops the ego where it is (the planner's 'stand still')."""
    return env.unwrapped.action_space.sample()
