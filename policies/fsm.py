"""The reference policy: Team AnnieWAY's behaviour planner (``fsm_baseline``) behind the policy interface.

Each ``act`` is one planner cycle (``AnnieWayPlanner.step``) that returns the cycle's
:class:`Trajectory` for the env's ``trajectory`` action type. ``info()`` exposes the state
machine: active leaf and configuration, the transitions of this cycle, every state entered so far
this episode, the planner's status and error, and the cycle's wall time (measured around
``step``; a measurement only, never an input to a decision).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, ClassVar

from annieway_gym.types import EpisodeInit, Trajectory, WorldSnapshot
from fsm_baseline.params import PlannerParams, load_preset
from fsm_baseline.planner import AnnieWayPlanner
from policies.base import ActionType, CycleTimer, Policy


class FsmPolicy(Policy):
    """The AnnieWAY hierarchical state machine; ``params`` or a ``preset`` name/path picks its parameters."""

    name: ClassVar[str] = "fsm"
    action_type: ClassVar[ActionType] = "trajectory"
    env_defaults: ClassVar[dict[str, Any]] = {"policy_frequency": 10}  # the planner's 10 Hz cycle

    def __init__(self, params: PlannerParams | None = None, preset: str | Path | None = None,
                 autostart: bool = True) -> None:
        if params is not None and preset is not None:
            raise ValueError("give either params or preset, not both")
        self.params = load_preset(preset) if preset is not None else (params or PlannerParams())
        self.planner = AnnieWayPlanner(params=self.params, autostart=autostart)
        self._visited: set[str] = set()
        self.timer = CycleTimer()

    def reset(self, init: EpisodeInit, seed: int | None = None) -> None:
        """Load the episode's map and mission; the planner is deterministic, ``seed`` is unused."""
        self.planner.reset(init)
        self._visited = set(self.planner.active_states)
        self.timer.reset()

    def act(self, observation: Any, world: WorldSnapshot) -> Trajectory:
        """One planner cycle on ``world`` (the observation is not used: the planner sees snapshots)."""
        t0 = time.perf_counter()
        trajectory = self.planner.step(world)
        self.timer.add(time.perf_counter() - t0)
        self._visited.update(self.planner.active_states)
        for record in self.planner.last.transitions:
            self._visited.update(record.entered)
        return trajectory

    @property
    def states_visited(self) -> list[str]:
        """Every state active or entered this episode, sorted by name."""
        return sorted(self._visited)

    def info(self) -> dict[str, Any]:
        last = self.planner.last
        return {
            "active_state": self.planner.active_leaf,
            "active_states": list(last.active),
            "transitions": [{"time_s": r.time_s, "event": r.event, "source": r.source, "target": r.target,
                             "reason": r.reason, "exited": list(r.exited), "entered": list(r.entered),
                             "kind": r.kind} for r in last.transitions],
            "states_visited": self.states_visited,
            "status": last.status,
            "error": last.error,
            "collision_check": last.collision_check,
            **self.timer.info(),
        }
