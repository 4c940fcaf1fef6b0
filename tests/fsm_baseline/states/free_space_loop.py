"""Closed loop for the free-space state tests: planner, the kernel's controller, a kinematic bicycle.

Like ``tests/fsm_baseline/planner_loop.py``, plus what these scenes need: the gear and heading of
every cycle, a car that can be held (a stall: the wheels do not turn whatever is commanded) and
moved (placed off its route) by the scene.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from annieway_gym.control import TrajectoryController
from annieway_gym.types import EpisodeInit, Gear, Mission, Pose2D, StaticObstacle, TrackedObject, WorldSnapshot
from annieway_gym.vehicle_model import KinematicBicycle
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.params import PlannerParams
from fsm_baseline.planner import AnnieWayPlanner
from tests.fsm_baseline.planner_loop import collapse_repeats


@dataclass
class Scene:
    """What the world does: obstacles and objects, a stall window, a displacement."""

    obstacles: Sequence[StaticObstacle] = ()
    objects: Sequence[TrackedObject] = ()
    stalled: Callable[[float, str], bool] = lambda _t, _leaf: False
    move_to: Callable[[float, str, Pose2D], Pose2D | None] = lambda _t, _leaf, _pose: None


@dataclass
class Trace:
    t_s: list[float] = field(default_factory=list)
    leaf: list[str] = field(default_factory=list)
    pose: list[Pose2D] = field(default_factory=list)
    speed_mps: list[float] = field(default_factory=list)
    gear: list[Gear] = field(default_factory=list)
    planner: AnnieWayPlanner | None = None

    def sequence(self) -> list[str]:
        return collapse_repeats(self.leaf)

    def indices(self, state: str) -> list[int]:
        return [i for i, s in enumerate(self.leaf) if s == state]

    def time_in(self, state: str) -> float:
        """Duration of the first visit of ``state``."""
        idx = self.indices(state)
        if not idx:
            return 0.0
        i = idx[0]
        j = i
        while j + 1 < len(self.leaf) and self.leaf[j + 1] == state:
            j += 1
        end = self.t_s[j + 1] if j + 1 < len(self.t_s) else self.t_s[j]
        return end - self.t_s[i]

    def gear_changes(self, start: int = 0, end: int | None = None) -> int:
        g = self.gear[start:end]
        return sum(1 for a, b in itertools.pairwise(g) if a != b)


def front_xy(pose: Pose2D, length_m: float = 5.0) -> tuple[float, float]:
    return (pose.x_m + 0.5 * length_m * math.cos(pose.yaw_rad), pose.y_m + 0.5 * length_m * math.sin(pose.yaw_rad))


def drive(graph: RoadGraph, mission: Mission, start: Pose2D, scene: Scene | None = None, duration_s: float = 120.0,
          params: PlannerParams | None = None, stop_when: Callable[[Trace], bool] | None = None,
          cycle_s: float = 0.1) -> Trace:
    """Run the mission from ``start`` until Goal, Error, ``stop_when`` or ``duration_s``."""
    scene = scene or Scene()
    planner = AnnieWayPlanner(params=params or PlannerParams())
    planner.reset(EpisodeInit(graph, mission, start))
    car = KinematicBicycle(pose=start)
    controller = TrajectoryController()
    out = Trace(planner=planner)
    t = 0.0
    while t < duration_s:
        leaf = out.leaf[-1] if out.leaf else ""
        moved = scene.move_to(t, leaf, car.pose)
        if moved is not None:
            car = KinematicBicycle(pose=moved)
            controller.reset()
        traj = planner.step(WorldSnapshot(t, car.ego_state(), tuple(scene.objects), tuple(scene.obstacles)))
        out.t_s.append(t)
        out.leaf.append(planner.active_leaf)
        out.pose.append(car.pose)
        out.speed_mps.append(car.speed_mps)
        out.gear.append(car.gear)
        if planner.active_leaf in ("Goal", "Error") or (stop_when is not None and stop_when(out)):
            break
        for _ in range(2):
            cmd = controller.command(car.ego_state(), traj, t)
            if scene.stalled(t, planner.active_leaf):
                car.speed_mps = 0.0  # stuck: the wheels do not turn
            else:
                car.step(cmd, cycle_s / 2)
            t += cycle_s / 2
    return out
