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

from annieway_gym.types import TrackedObject, Trajectory, WorldSnapshot
from annieway_gym.world.geometry import FloatArray, cumulative_length, project_on_polyline
from fsm_baseline.context import PlannerContext
from fsm_baseline.managers.traffic import predicted_path
from fsm_baseline.planning.collision_check import LowLevelCollisionCheck
from fsm_baseline.planning.params import LowLevelCheckParams, VehicleParams

FREE_SPACE_STATES = frozenset({"Zone", "DriveKTurn", "DriveRecover", "GetBackOnTrack", "GlobalRecover", "Goal",
                               "Pause", "Error"})


STOP_LINE_RADIUS_M = 2.5
LANE_REUSE_M = 0.5  # an object this close to its last predicted lane path is still on it
LANE_REUSE_AHEAD_M = 30.0  # predict this much further than needed, so the path lasts a few cycles
MAX_TRACKED_LANES = 64
PATH_FILTER_STEP_M = 2.0  # predicted paths are sampled at least this densely for the reach filter


def _path_points(path: FloatArray) -> tuple[FloatArray, float]:
    """Vertices of a path, densified to ``PATH_FILTER_STEP_M``, and half its longest segment."""
    if len(path) < 2:
        return path, 0.0
    seg = np.hypot(*np.diff(path, axis=0).T)
    if float(seg.max()) > PATH_FILTER_STEP_M:
        s = np.concatenate([[0.0], np.cumsum(seg)])
        q = np.linspace(0.0, float(s[-1]), max(math.ceil(float(s[-1]) / PATH_FILTER_STEP_M), 1) + 1)
        path = np.column_stack([np.interp(q, s, path[:, 0]), np.interp(q, s, path[:, 1])])
        seg = np.hypot(*np.diff(path, axis=0).T)
    return path, 0.5 * float(seg.max())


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
        self._lanes: dict[int, tuple[FloatArray, FloatArray]] = {}  # object id -> (path, stations)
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
        checker = self._for(ctx)
        near, lanes = self._in_reach(traj, near, checker, ctx)
        result = checker.check(traj, near, lanes)
        self.last_action = result.action
        if result.action != "keep":
            ctx.say(f"collision check: {result.action} for object {result.conflict_object_id} "
                    f"in {result.conflict_time_s if result.conflict_time_s is not None else 0.0:.1f} s")
        return result.trajectory

    def _lane_of(self, ctx: PlannerContext, obj: TrackedObject, reach_m: float, stops: FloatArray) -> FloatArray:
        """The object's predicted lane path, reused from an earlier cycle while it still follows it.

        A lane search per object per cycle dominated the cycle; an object that is still within
        ``LANE_REUSE_M`` of the path it was predicted on, heading along it, with enough path left,
        keeps that path (the prediction projects the object onto it each time anyway).
        """
        assert ctx.graph is not None
        cached = self._lanes.get(obj.object_id)
        if cached is not None:
            path, stations = cached
            if len(path) >= 2:
                dist, station, heading, _ = project_on_polyline(path, obj.pose.x_m, obj.pose.y_m)
                aligned = math.cos(obj.pose.yaw_rad - heading) > 0.9
                if dist <= LANE_REUSE_M and aligned and stations[-1] - station >= reach_m:
                    return path
        path = _until_stop_line(predicted_path(ctx.graph, obj, reach_m + LANE_REUSE_AHEAD_M), stops)
        self._lanes[obj.object_id] = (path, cumulative_length(path))
        if len(self._lanes) > 4 * MAX_TRACKED_LANES:
            self._lanes.clear()
        return path

    def _in_reach(self, traj: Trajectory, near: list[TrackedObject], checker: LowLevelCollisionCheck,
                  ctx: PlannerContext) -> tuple[list[TrackedObject], dict[int, FloatArray]]:
        """The objects whose predicted motion can reach the ego's footprint at all, and their lanes.

        An exact filter, so the check's answer is the one it gives for all of ``near``: the ego's
        footprint centres lie on the trajectory polyline (shifted sideways by at most the largest
        lateral shift), an object's on its predicted path, which starts at its pose and is never
        travelled further than ``|v| * horizon``. Where even the closest vertices of the two stay
        farther apart than both footprints' circumradii plus half the longest segment of each,
        no box test of the check can overlap, and the object (and its lane search) is left out.
        Survivors keep their order, so the first conflict found is the same one.
        """
        assert ctx.graph is not None
        p, v = self.params, checker.vehicle
        ego_xy = np.column_stack([traj.x_m, traj.y_m])
        ego_half_seg = 0.5 * float(np.hypot(*np.diff(ego_xy, axis=0).T).max()) if len(ego_xy) > 1 else 0.0
        ego_radius = (math.hypot(0.5 * v.length_m + p.object_margin_m, 0.5 * v.width_m + p.object_margin_m)
                      + max((abs(x) for x in p.lateral_shifts_m), default=0.0) + abs(v.rear_axle_to_centre_m)
                      + ego_half_seg + 1e-6)
        obj_xy = np.array([[o.pose.x_m, o.pose.y_m] for o in near])
        gap = np.hypot(ego_xy[None, :, 0] - obj_xy[:, None, 0], ego_xy[None, :, 1] - obj_xy[:, None, 1]).min(axis=1)
        radii = np.array([ego_radius + math.hypot(0.5 * o.length_m, 0.5 * o.width_m) for o in near])
        travel = np.array([abs(o.speed_mps) * p.horizon_s for o in near])
        lanes: dict[int, FloatArray] = {}
        stops = self._stop_points(ctx)
        kept = []
        for k, obj in enumerate(near):
            if gap[k] > radii[k] + travel[k] + 1.0:  # cannot get there within the horizon by any path
                continue
            path: FloatArray | None = None
            if obj.speed_mps > 0.3:
                path = self._lane_of(ctx, obj, max(obj.speed_mps * p.horizon_s, 5.0), stops)
                lanes[obj.object_id] = path
            if path is None or len(path) < 2:  # straight on along its heading (either way for a negative speed)
                c, s = math.cos(obj.pose.yaw_rad), math.sin(obj.pose.yaw_rad)
                path = obj_xy[k] + np.outer([0.0, obj.speed_mps * p.horizon_s], [c, s])
            pts, half_seg = _path_points(path)
            d = np.hypot(ego_xy[None, :, 0] - pts[:, None, 0], ego_xy[None, :, 1] - pts[:, None, 1]).min()
            if d <= radii[k] + half_seg:
                kept.append(obj)
        return kept, {o.object_id: lanes[o.object_id] for o in kept if o.object_id in lanes}
