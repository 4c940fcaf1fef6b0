"""The policy interface every evaluated driver speaks: the FSM reference policy, baselines, learned policies.

A policy is reset once per episode with the env's :class:`EpisodeInit` and a seed, then asked
for one action per env step from the observation and the cycle's :class:`WorldSnapshot`. The
action's form is the policy's ``action_type``: ``"trajectory"`` (a :class:`Trajectory` in the
map frame), ``"meta"`` (an integer maneuver index) or ``"continuous"`` ([acceleration, steering]
in [-1, 1]). ``info()`` describes the last decision (active state, cycle trace, timing) for
evaluations and logs; it never influences the env.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, Literal

from annieway_gym.types import EpisodeInit, WorldSnapshot

ActionType = Literal["trajectory", "meta", "continuous"]
ACTION_TYPES: tuple[ActionType, ...] = ("trajectory", "meta", "continuous")


class Policy(abc.ABC):
    """A driver behind one interface (see the module docstring)."""

    name: ClassVar[str] = ""
    action_type: ClassVar[ActionType] = "trajectory"
    # env config the policy is designed for (overridable per evaluation), e.g. its cycle rate
    env_defaults: ClassVar[dict[str, Any]] = {}

    def env_config(self) -> dict[str, Any]:
        """Env config entries this policy needs (at least the action type)."""
        return {"action": {"type": self.action_type}, **self.env_defaults}

    def attach(self, action_space: object) -> None:  # noqa: B027 - optional hook, default does nothing
        """Called once with the env's action space after the env is made (e.g. to learn its size)."""

    @abc.abstractmethod
    def reset(self, init: EpisodeInit, seed: int | None = None) -> None:
        """Start an episode: map, mission and start pose; ``seed`` seeds any randomness."""

    @abc.abstractmethod
    def act(self, observation: Any, world: WorldSnapshot) -> Any:
        """The action for this env step."""

    def info(self) -> dict[str, Any]:
        """What the last ``act`` did: ``states_visited``, ``active_state``, ``cycle_time_s``, ``error``..."""
        return {}


class CycleTimer:
    """Wall time of each ``act`` (``time.perf_counter``): last, mean and max over the episode."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.last_s = 0.0
        self.total_s = 0.0
        self.max_s = 0.0
        self.cycles = 0

    def add(self, seconds: float) -> None:
        self.last_s = seconds
        self.total_s += seconds
        self.max_s = max(self.max_s, seconds)
        self.cycles += 1

    def info(self) -> dict[str, Any]:
        """Last, mean and max cycle time (s; mean and max None before the first cycle) and the count."""
        return {"cycle_time_s": self.last_s, "cycles": self.cycles,
                "mean_cycle_time_s": self.total_s / self.cycles if self.cycles else None,
                "max_cycle_time_s": self.max_s if self.cycles else None}
