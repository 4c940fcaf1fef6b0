"""The low-level collision check stage of the planner cycle (paper Fig. 2).

Every trajectory the states emit is checked against the predicted motion of the objects around
the ego (:class:`fsm_baseline.planning.collision_check.LowLevelCollisionCheck`): along their lane
where the road graph knows it, else along their last heading. When a collision is probable within
the horizon, the cycle emits the check's alternative (a small lateral shift within the lane, or a
stop short of the conflict) instead. Zone and recovery manoeuvres already plan around obstacles
in free space and are left as they are; so is a stop.
"""

from __future__ import annotations

import math

import numpy as np

from annieway_gym.types import Trajectory, WorldSnapshot
from annieway_gym.world.geometry import FloatArray
from fsm_baseline.context import PlannerContext
from fsm_baseline.managers.traffic import predicted_paths
from fsm_baseline.planning.collision_check import LowLevelCollisionCheck
from fsm_baseline.planning.params import LowLevelCheckParams, VehicleParams

FREE_SPACE_STATES = frozenset({"Zone", "DriveKTurn", "DriveRecover", "GetBackOnTrack", "GlobalRecover", "Goal",
                               "Pause", "Error"})


STOP_LINE_RADIUS_M = 2.5


def _until_stop_line(path: FloatArray, stops: FloatArray) -> FloatArray:
    """A vehicle's predicted lane path ends at the first stop line more than a metre ahead of it."""
    if not len(stops) or len(path) < 2:
        return path
    d = np.hypot(path[:, None, 0] - stops[None, :, 0], path[:, None, 1] - stops[None, :, 1]).min(axis=1)
    station = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    hit = np.flatnonzero((d < STOP_LINE_RADIUS_M) & (station > 1.0))
    return path[: int(hit[0]) + 1] if len(hit) else path


class CollisionCheckStage:
    """Callable stage for :class:`fsm_baseline.planner.AnnieWayPlanner` (``collision_check=``)."""

    def __init__(self, params: LowLevelCheckParams | None = None) -> None:
        self.params = params or LowLevelCheckParams()
        self._checker: LowLevelCollisionCheck | None = None
        self._stops: FloatArray | None = None
        self._stops_graph: object | None = None
        self.last_action = "keep"

    def _for(self, ctx: PlannerContext) -> LowLevelCollisionCheck:
        if self._checker is None:
            p = ctx.params
            # lane trajectories are poses of the car's centre: reference point = centre
            half = 0.5 * p.ego_length_m
            vehicle = VehicleParams(length_m=p.ego_length_m, width_m=p.ego_width_m, wheelbase_m=half,
                                    rear_overhang_m=half)
            self._checker = LowLevelCollisionCheck(vehicle, self.params)
        return self._checker

    def _stop_points(self, ctx: PlannerContext) -> FloatArray:
        if self._stops is None or self._stops_graph is not ctx.graph:
            graph = ctx.graph
            assert graph is not None
            self._stops = np.array([[n.x_m, n.y_m] for n in graph.nodes if n.is_stop]).reshape(-1, 2)
            self._stops_graph = graph
        return self._stops

    def __call__(self, traj: Trajectory, snapshot: WorldSnapshot, ctx: PlannerContext) -> Trajectory:
        self.last_action = "keep"
        if float(np.max(traj.v_mps)) < 0.05 or not snapshot.objects or ctx.graph is None:
            return traj
        states = ctx.extras.get("active_states", ())
        active = set(states) if isinstance(states, tuple) else set()
        if active & FREE_SPACE_STATES:
            return traj
        ego = snapshot.ego
        reach = (abs(ego.speed_mps) + 15.0) * self.params.horizon_s + 10.0
        c, s = math.cos(ego.pose.yaw_rad), math.sin(ego.pose.yaw_rad)
        near = []
        for o in snapshot.objects:
            dx, dy = o.pose.x_m - ego.pose.x_m, o.pose.y_m - ego.pose.y_m
            if math.hypot(dx, dy) >= reach:
                continue
            behind = dx * c + dy * s < -0.5 * ego.length_m
            same_way = math.cos(o.pose.yaw_rad - ego.pose.yaw_rad) > 0.7
            if behind and same_way:
                continue  # a follower closing in is its own driver's business: braking would not help
            near.append(o)
        if not near:
            return traj
        lanes: dict[int, FloatArray] = {}
        stops = self._stop_points(ctx)
        for obj in near:
            if obj.speed_mps > 0.3:
                paths = predicted_paths(ctx.graph, obj, max(obj.speed_mps * self.params.horizon_s, 5.0),
                                        max_branches=1)
                if paths:
                    lanes[obj.object_id] = _until_stop_line(paths[0], stops)
        result = self._for(ctx).check(traj, near, lanes)
        self.last_action = result.action
        if result.action != "keep":
            ctx.say(f"collision check: {result.action} for object {result.conflict_object_id} "
                    f"in {result.conflict_time_s if result.conflict_time_s is not None else 0.0:.1f} s")
        return result.trajectory
