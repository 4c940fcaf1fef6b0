"""The random baseline: a uniformly drawn meta action every step, seeded through ``reset(seed)``."""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from annieway_gym.types import EpisodeInit, WorldSnapshot
from policies.base import ActionType, CycleTimer, Policy

# the env's meta actions, in index order (what ``n_actions`` = 7 draws from)
META_ACTION_NAMES = ("KEEP_LANE", "FASTER", "SLOWER", "LANE_LEFT", "LANE_RIGHT", "STOP", "GO")


class RandomPolicy(Policy):
    """Uniform over ``n_actions`` meta actions; ``attach`` takes the size from a discrete action space."""

    name: ClassVar[str] = "random"
    action_type: ClassVar[ActionType] = "meta"

    def __init__(self, n_actions: int = len(META_ACTION_NAMES)) -> None:
        if int(n_actions) < 1:
            raise ValueError(f"n_actions must be >= 1, got {n_actions}")
        self.n_actions = int(n_actions)
        self.rng = np.random.default_rng()
        self.last_action: int | None = None
        self.timer = CycleTimer()

    def attach(self, action_space: object) -> None:
        n = getattr(action_space, "n", None)
        if n is not None:
            self.n_actions = int(n)

    def reset(self, init: EpisodeInit, seed: int | None = None) -> None:
        """A fresh generator from ``seed`` (the same seed gives the same action sequence)."""
        self.rng = np.random.default_rng(seed)
        self.last_action = None
        self.timer.reset()

    def act(self, observation: Any, world: WorldSnapshot) -> int:
        t0 = time.perf_counter()
        self.last_action = int(self.rng.integers(self.n_actions))
        self.timer.add(time.perf_counter() - t0)
        return self.last_action

    def info(self) -> dict[str, Any]:
        name = META_ACTION_NAMES[self.last_action] if self.last_action is not None and \
            self.n_actions == len(META_ACTION_NAMES) else None
        return {"active_state": name, "action": self.last_action, "states_visited": [], "error": None,
                **self.timer.info()}
