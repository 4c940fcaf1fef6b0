"""Closed loop for planner tests: the AnnieWAY planner, the kernel's controller, a kinematic bicycle.

Objects and operator signals come from a callback of time, so a test states its scene as data
and reads back the visited states and the ego's motion.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from annieway_gym.control import TrajectoryController
from annieway_gym.types import (
    EpisodeInit,
    Mission,
    OperatorSignal,
    Pose2D,
    StaticObstacle,
    TrackedObject,
    WorldSnapshot,
)
from annieway_gym.vehicle_model import KinematicBicycle
from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from fsm_baseline.planner import AnnieWayPlanner

World = Callable[[float], tuple[Sequence[TrackedObject], Sequence[StaticObstacle], OperatorSignal | None]]


def no_world(_t: float) -> tuple[Sequence[TrackedObject], Sequence[StaticObstacle], OperatorSignal | None]:
    return (), (), None


def collapse_repeats(states: Sequence[str]) -> list[str]:
    """``[a, a, b, a]`` -> ``[a, b, a]``: the order in which states were visited."""
    out: list[str] = []
    for s in states:
        if not out or out[-1] != s:
            out.append(s)
    return out


@dataclass
class Run:
    """What a closed-loop run produced, one entry per planner cycle."""

    t_s: list[float] = field(default_factory=list)
    leaf: list[str] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    speed_mps: list[float] = field(default_factory=list)
    planner: AnnieWayPlanner | None = None

    def sequence(self) -> list[str]:
        """Leaf states in the order visited, consecutive repeats collapsed."""
        return collapse_repeats(self.leaf)

    def first_time_in(self, state: str) -> float:
        return next(t for t, s in zip(self.t_s, self.leaf, strict=True) if s == state)

    def entered_at(self, state: str) -> float:
        """When ``state`` was first entered (also transient states that never were a cycle's leaf)."""
        assert self.planner is not None
        return next(rec.time_s for rec in self.planner.machine.trace if state in rec.entered)

    def times_in(self, state: str) -> list[float]:
        return [t for t, s in zip(self.t_s, self.leaf, strict=True) if s == state]


def pose_on_lane(graph: RoadGraph, lane: tuple[int, int], station_m: float) -> Pose2D:
    """A pose on a lane's centre line, heading along it."""
    line = graph.lane_polyline(lane)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    x = float(np.interp(station_m, s, line[:, 0]))
    y = float(np.interp(station_m, s, line[:, 1]))
    x2 = float(np.interp(station_m + 0.5, s, line[:, 0]))
    y2 = float(np.interp(station_m + 0.5, s, line[:, 1]))
    return Pose2D(x, y, math.atan2(y2 - y, x2 - x))


def lane_traffic(graph: RoadGraph, start: Pose2D, seed: int, count: int, radius_m: float) -> World:
    """Up to ``count`` vehicles at 1-7 m/s, each going round one lane or connector longer than 10 m
    within ``radius_m`` of ``start`` (chosen from ``seed``), heading along it."""
    rng = np.random.default_rng(seed)
    lanes = [m.edge for m in graph.nearest_edges(start, max_distance_m=radius_m, heading_weight_m_per_rad=0.0)
             if graph.edges[m.edge].kind in (EdgeKind.LANE, EdgeKind.VIRTUAL) and graph.edges[m.edge].length_m > 10]
    picks = [(int(e), float(rng.uniform(0, graph.edges[e].length_m)), float(rng.uniform(1, 7)))
             for e in rng.choice(lanes, size=min(count, len(lanes)), replace=False)]

    def world(t: float) -> tuple[list[TrackedObject], list[StaticObstacle], None]:
        out = []
        for k, (edge, s0, v) in enumerate(picks):
            line = graph.edges[edge].polyline
            st = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
            s = (s0 + v * t) % float(st[-1])
            x, y = float(np.interp(s, st, line[:, 0])), float(np.interp(s, st, line[:, 1]))
            x2, y2 = float(np.interp(s + 0.5, st, line[:, 0])), float(np.interp(s + 0.5, st, line[:, 1]))
            out.append(TrackedObject(k + 1, Pose2D(x, y, math.atan2(y2 - y, x2 - x)), v))
        return out, [], None

    return world


def lane_length(graph: RoadGraph, lane: tuple[int, int]) -> float:
    line = graph.lane_polyline(lane)
    return float(np.sum(np.hypot(*np.diff(line, axis=0).T)))


def run(graph: RoadGraph, mission: Mission, start: Pose2D, world: World = no_world, duration_s: float = 60.0,
        planner: AnnieWayPlanner | None = None, stop_when: Callable[[Run], bool] | None = None,
        start_speed_mps: float = 0.0, cycle_s: float = 0.1) -> Run:
    """Drive ``mission`` from ``start`` for up to ``duration_s`` (stops early in Goal or Error)."""
    planner = planner or AnnieWayPlanner()
    planner.reset(EpisodeInit(graph, mission, start))
    car = KinematicBicycle(pose=start, speed_mps=start_speed_mps)
    controller = TrajectoryController()
    out = Run(planner=planner)
    t = 0.0
    while t < duration_s:
        objects, obstacles, operator = world(t)
        traj = planner.step(WorldSnapshot(t, car.ego_state(), tuple(objects), tuple(obstacles), operator))
        out.t_s.append(t)
        out.leaf.append(planner.active_leaf)
        out.x_m.append(car.pose.x_m)
        out.y_m.append(car.pose.y_m)
        out.speed_mps.append(car.speed_mps)
        if planner.active_leaf in ("Goal", "Error") or (stop_when is not None and stop_when(out)):
            break
        for _ in range(2):
            car.step(controller.command(car.ego_state(), traj, t), cycle_s / 2)
            t += cycle_s / 2
    return out
