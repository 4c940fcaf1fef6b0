"""Free navigation for the recovery states (DriveRecover, GetBackOnTrack, GlobalRecover).

The zone planner is run in the road itself: traffic rules are ignored and only the outermost
lane boundaries of the road limit the car. Static obstacles are circumnavigated; moving objects
are evaded by treating the area they sweep over a short prediction horizon (constant velocity
along their heading) as occupied, and by replanning each cycle as their predictions move.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

from annieway_gym.types import FloatArray, Pose2D, StaticObstacle, TrackedObject
from fsm_baseline.planning.costmap import PlanningInputError, obstacle_polygons, polygon_from_points
from fsm_baseline.planning.footprint import FootprintChecker
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.zone_planner import ZoneGoal, ZonePlan, ZonePlanner


def road_area(left_boundary_xy_m: FloatArray, right_boundary_xy_m: FloatArray) -> Polygon:
    """The drivable area between the road's outermost left and right boundaries (same direction)."""
    left = np.asarray(left_boundary_xy_m, dtype=np.float64).reshape(-1, 2)
    right = np.asarray(right_boundary_xy_m, dtype=np.float64).reshape(-1, 2)
    return polygon_from_points(np.vstack([right, left[::-1]]), "road area")


def predicted_sweep(obj: TrackedObject, horizon_s: float, step_s: float = 0.5) -> BaseGeometry:
    """The area an object covers over ``horizon_s`` at constant velocity along its heading."""
    c, s = math.cos(obj.pose.yaw_rad), math.sin(obj.pose.yaw_rad)
    hl, hw = 0.5 * obj.length_m, 0.5 * obj.width_m
    boxes = []
    for t in np.arange(0.0, horizon_s + 1e-9, step_s):
        dx = obj.speed_mps * t
        cx, cy = obj.pose.x_m + c * dx, obj.pose.y_m + s * dx
        corners = [(cx + c * a - s * b, cy + s * a + c * b) for a, b in ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw))]
        boxes.append(Polygon(corners))
    return shapely.union_all(boxes).convex_hull if len(boxes) > 1 else boxes[0]


def reentry_pose(lane_xy_m: FloatArray, start: Pose2D, checker: FootprintChecker, min_ahead_m: float = 10.0,
                 max_ahead_m: float = 60.0, step_m: float = 1.0) -> Pose2D | None:
    """The first collision-free pose on a lane centre line at least ``min_ahead_m`` past the car."""
    lane = LineString(np.asarray(lane_xy_m, dtype=np.float64))
    s0 = lane.project(Point(start.x_m, start.y_m))
    for s in np.arange(s0 + min_ahead_m, min(lane.length, s0 + max_ahead_m), step_m):
        p = lane.interpolate(float(s))
        q = lane.interpolate(min(lane.length, float(s) + 0.5))
        r = lane.interpolate(max(0.0, float(s) - 0.5))
        pose = Pose2D(float(p.x), float(p.y), math.atan2(q.y - r.y, q.x - r.x))
        if checker.all_free(np.array([[pose.x_m, pose.y_m, pose.yaw_rad]])):
            return pose
    return None


class FreeNavigator:
    """Plans from the current pose to a reentry pose or checkpoint within a road area."""

    def __init__(self, drivable: BaseGeometry, params: ZonePlannerParams | None = None,
                 prediction_horizon_s: float = 3.0) -> None:
        self.planner = ZonePlanner(drivable, (), params)
        self.prediction_horizon_s = prediction_horizon_s

    def obstacles(self, static: Sequence[StaticObstacle | BaseGeometry] = (),
                  objects: Sequence[TrackedObject] = ()) -> list[BaseGeometry]:
        """Static obstacles as they are, moving objects as their predicted sweep."""
        out: list[BaseGeometry] = []
        for o in static:
            out.extend(obstacle_polygons([o]) if isinstance(o, StaticObstacle) else [o])
        for obj in objects:
            horizon = self.prediction_horizon_s if abs(obj.speed_mps) > 0.1 else 0.0
            out.append(predicted_sweep(obj, horizon))
        return out

    def plan(self, start: Pose2D, goal: Pose2D, static: Sequence[StaticObstacle | BaseGeometry] = (),
             objects: Sequence[TrackedObject] = ()) -> ZonePlan:
        try:
            obstacles = self.obstacles(static, objects)
        except PlanningInputError as exc:
            return ZonePlan(False, f"bad obstacle: {exc}")
        return self.planner.plan(start, ZoneGoal.to_pose(goal, "reentry"), obstacles)

    def plan_to_lane(self, start: Pose2D, lane_xy_m: FloatArray, static: Sequence[StaticObstacle | BaseGeometry] = (),
                     objects: Sequence[TrackedObject] = (), min_ahead_m: float = 10.0) -> ZonePlan:
        """Plan back onto a lane: to the first free pose on it ``min_ahead_m`` past the car."""
        obstacles = self.obstacles(static, objects)
        goal = reentry_pose(lane_xy_m, start, self.planner.checker_for(obstacles), min_ahead_m)
        if goal is None:
            return ZonePlan(False, "no free reentry point on the lane")
        return self.planner.plan(start, ZoneGoal.to_pose(goal, "reentry"), obstacles)
