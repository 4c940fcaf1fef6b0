"""The naive baseline: keep the lane along the mission route and follow the lead with IDM.

It plans the route once (``annieway_gym.routing``), locates the ego on it every step with the
planner's :class:`RouteTracker` and scene analysis, and emits a :class:`Trajectory` along the
route ahead whose speed profile cruises at the lane's limit, slows for curves, follows the
nearest vehicle (or static obstacle) in the lane with the IDM interaction term and stops at the
end of the route (just past the goal). It has no stop lines, no intersection precedence, no
merging checks, no lane changes, no zones or recovery: what the state machine adds is measured
against it.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from annieway_gym.routing import MissionPlanner, RouteError
from annieway_gym.types import EpisodeInit, Gear, Trajectory, TurnSignal, WorldSnapshot
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.context import controlled_stop
from fsm_baseline.motion.paths import path_curvature, trajectory_along
from fsm_baseline.motion.profile import ProfileLimits, SpeedPlan, curve_speed_limits, integrate_profile
from fsm_baseline.params import PlannerParams
from fsm_baseline.scene.route_tracker import EventKind, RouteTracker
from fsm_baseline.scene.scene import build_scene
from policies.base import ActionType, CycleTimer, Policy

MAX_CURVATURE_1PM = 1.0  # the trajectory action's limit; sharper vertices are clipped
STOP_DECEL_MPS2 = 2.5  # braking to a standstill when there is no route to follow


class IdmPolicy(Policy):
    """Route following with IDM car following (see the module docstring)."""

    name: ClassVar[str] = "idm"
    action_type: ClassVar[ActionType] = "trajectory"
    env_defaults: ClassVar[dict[str, Any]] = {"policy_frequency": 10}  # the planner's 10 Hz cycle

    def __init__(self, params: PlannerParams | None = None) -> None:
        self.params = params or PlannerParams()
        p = self.params
        self.limits = ProfileLimits(p.max_accel_mps2, p.comfort_decel_mps2, p.max_decel_mps2, p.standstill_gap_m,
                                    p.time_gap_s, p.curve_lateral_accel_mps2)
        self.graph: RoadGraph | None = None
        self.tracker: RouteTracker | None = None
        self.error: str | None = None
        self.timer = CycleTimer()
        self._mode = ""

    def reset(self, init: EpisodeInit, seed: int | None = None) -> None:
        """Plan the route from the start pose; a mission that cannot be planned leaves the car standing."""
        self.graph = init.road_graph
        self.tracker = None
        self.error = None
        self.timer.reset()
        self._mode = ""
        try:
            init.road_graph.apply_speed_limits(init.mission)
            route = MissionPlanner(init.road_graph).plan(init.mission, init.start_pose)
            self.tracker = RouteTracker(init.road_graph, route)
        except (RouteError, ValueError) as exc:
            self.error = f"mission cannot be planned: {exc}"

    def act(self, observation: Any, world: WorldSnapshot) -> Trajectory:
        """Follow the route ahead at the limit behind the lead; stand still without a route."""
        t0 = time.perf_counter()
        try:
            trajectory = self._follow(world)
        except Exception as exc:  # a baseline that fails stops; the failure is reported in info()
            self.error = f"{type(exc).__name__}: {exc}"
            trajectory = None
        if trajectory is None:
            self._mode = "stop"
            trajectory = controlled_stop(world.ego, world.time_s, STOP_DECEL_MPS2, self.params.trajectory_dt_s)
        self.timer.add(time.perf_counter() - t0)
        return trajectory

    def _follow(self, world: WorldSnapshot) -> Trajectory | None:
        if self.tracker is None or self.graph is None:
            return None
        p = self.params
        scene = build_scene(world, self.graph, self.tracker, p)
        line = scene.ahead.polyline
        start = scene.ahead.ego_station_m
        stations = cumulative_length(line)
        curvature = np.clip(path_curvature(line), -MAX_CURVATURE_1PM, MAX_CURVATURE_1PM)
        target = scene.speed_limit_mps
        curve_v = curve_speed_limits(curvature, stations, p.curve_lateral_accel_mps2, p.comfort_decel_mps2,
                                     max(target, 0.1))
        stop_at: float | None = None
        goal = scene.next_event(EventKind.GOAL)
        if goal is not None:  # the front bumper must cross the last checkpoint
            stop_at = goal.distance_m + p.goal_overrun_m
        lead_gap = lead_speed = None
        if scene.lead is not None and scene.lead.gap_m < p.lead_search_distance_m:
            lead_gap, lead_speed = scene.lead.gap_m, max(scene.lead.along_speed_mps, 0.0)
        blocking = next((o for o in scene.obstacles if o.in_lane and o.gap_m > -1.0), None)
        if blocking is not None and blocking.gap_m < p.lead_search_distance_m and (lead_gap is None
                                                                                   or blocking.gap_m < lead_gap):
            lead_gap, lead_speed = blocking.gap_m, 0.0
        self._mode = "follow" if lead_gap is not None else "cruise"
        path_end = float(stations[-1] - start - 0.5 * world.ego.length_m)
        plan = SpeedPlan(target, stop_at, lead_gap, lead_speed or 0.0,
                         path_end_m=path_end if path_end < p.lead_search_distance_m else None)
        profile = integrate_profile(abs(world.ego.speed_mps), plan, self.limits, p.trajectory_horizon_s,
                                    p.trajectory_dt_s, stations - start, curve_v)
        trajectory = trajectory_along(line, start, profile, world.time_s, Gear.DRIVE, TurnSignal.NONE)
        if float(np.max(np.abs(trajectory.curvature_1pm))) > MAX_CURVATURE_1PM:
            trajectory = Trajectory(t_s=trajectory.t_s, x_m=trajectory.x_m, y_m=trajectory.y_m,
                                    yaw_rad=trajectory.yaw_rad, v_mps=trajectory.v_mps, a_mps2=trajectory.a_mps2,
                                    curvature_1pm=np.clip(trajectory.curvature_1pm, -MAX_CURVATURE_1PM,
                                                          MAX_CURVATURE_1PM),
                                    gear=trajectory.gear, turn_signal=trajectory.turn_signal,
                                    start_time_s=trajectory.start_time_s)
        return trajectory

    def info(self) -> dict[str, Any]:
        return {"active_state": self._mode, "states_visited": [], "error": self.error, **self.timer.info()}

