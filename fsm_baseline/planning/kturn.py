"""K-turns with the zone planner (paper §IV-B3).

The zone planner is parameterised as in the paper: only the circle/tangent/circle (Reeds-Shepp)
heuristic, and a B-shaped configuration space made of the current lane and the oncoming lane
(the union of the two lane strips near the car). The goal is any pose on the oncoming lane's
centre line near the car, heading along that lane. Lanes need not be parallel, and obstacles
between or on the lanes are respected.

In a narrow road the search alone needs many expansions (the Reeds-Shepp heuristic knows no
walls), so the planner first tries the manoeuvre a driver makes: full-lock arcs, alternately
forward and in reverse, each driven as far as the road allows, with an analytic Reeds-Shepp
connection to the goal tried after every arc. That gives a three-point turn where the road
allows one and more points where it is narrow. If it fails (an obstacle in the way), the
weighted search in the same configuration space takes over.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from shapely.geometry import LineString, Point
from shapely.geometry.base import BaseGeometry

from annieway_gym.types import FloatArray, Pose2D
from fsm_baseline.planning.costmap import PlanningInputError
from fsm_baseline.planning.footprint import FootprintChecker
from fsm_baseline.planning.hybrid_astar import HybridAStar, SearchGoal, SearchResult
from fsm_baseline.planning.params import CollisionParams, HeuristicMode, SearchParams, VehicleParams, ZonePlannerParams
from fsm_baseline.planning.reeds_shepp import arc_poses, reeds_shepp_path, sample_path
from fsm_baseline.planning.zone_planner import ObstacleInput, ZonePlan, ZonePlanner

KTURN_SEARCH = SearchParams(xy_resolution_m=0.25, heading_bins=72, step_m=0.5, steering_samples=3,
                            sample_spacing_m=0.05, reverse_cost_factor=1.0, direction_change_cost_m=3.0,
                            obstacle_cost_factor=0.0, heuristic_mode=HeuristicMode.NONHOLONOMIC_ONLY,
                            heuristic_weight=3.0, analytic_expansion_interval=3, timeout_s=math.inf,
                            max_expansions=20_000)
# the K-turn search is bounded by its expansions, not the wall clock: the car stands while it plans, and a
# clock guard made the outcome depend on the machine's load (NQE area A: 14 500 expansions, 13-15 s CPU)
KTURN_COLLISION = CollisionParams(grid_resolution_m=0.05, footprint_heading_bins=720, safety_margin_m=0.02)
MAX_KTURN_MOVES = 16
KTURN_STEP_BINS = 1.1  # a full-lock search step turns the car by this many heading bins at least


def kturn_params(base: ZonePlannerParams | None = None) -> ZonePlannerParams:
    """Zone planner parameters for a K-turn: Reeds-Shepp heuristic only, fine grid and closed set.

    A full-lock step must turn the car by more than one heading bin: otherwise it ends in the same
    closed-set cell as the straight step (0.5 m at 8 m radius is 3.6 degrees, less than a 5 degree
    bin, and the lateral difference is 1.6 cm), so the search can hardly turn at all. The step grows
    with the turning radius (no change below 5.7 m).
    """
    base = base or ZonePlannerParams()
    bin_rad = 2.0 * math.pi / KTURN_SEARCH.heading_bins
    step_m = max(KTURN_SEARCH.step_m, KTURN_STEP_BINS * base.vehicle.turning_radius_m * bin_rad)
    return replace(base, search=replace(KTURN_SEARCH, step_m=step_m), collision=KTURN_COLLISION)


def b_shaped_space(current_lane_xy_m: FloatArray, current_width_m: float, oncoming_lane_xy_m: FloatArray,
                   oncoming_width_m: float, around: Pose2D, reach_m: float = 25.0) -> BaseGeometry:
    """The union of the two lane strips within ``reach_m`` of the car (the paper's B-shaped space)."""
    cur = LineString(np.asarray(current_lane_xy_m, dtype=np.float64))
    onc = LineString(np.asarray(oncoming_lane_xy_m, dtype=np.float64))
    if cur.length <= 0 or onc.length <= 0:
        raise PlanningInputError("a K-turn needs two lane centre lines of positive length")
    space = cur.buffer(0.5 * current_width_m, cap_style="flat").union(
        onc.buffer(0.5 * oncoming_width_m, cap_style="flat"))
    window = Point(around.x_m, around.y_m).buffer(reach_m)
    # close hairline gaps between two strips that share a boundary line
    return space.intersection(window).buffer(1e-3).buffer(-1e-3)


def kturn_goal(oncoming_lane_xy_m: FloatArray, start: Pose2D, ahead_m: float = 0.0) -> Pose2D:
    """Pose on the oncoming lane's centre line beside the car, heading along that lane."""
    onc = LineString(np.asarray(oncoming_lane_xy_m, dtype=np.float64))
    s = onc.project(Point(start.x_m, start.y_m)) + ahead_m
    s = min(max(s, 0.0), onc.length)
    p = onc.interpolate(s)
    a = onc.interpolate(max(0.0, s - 0.5))
    b = onc.interpolate(min(onc.length, s + 0.5))
    return Pose2D(float(p.x), float(p.y), math.atan2(b.y - a.y, b.x - a.x))


def _connect(checker: FootprintChecker, vehicle: VehicleParams, pose: FloatArray, goal: SearchGoal,
             spacing_m: float) -> tuple[FloatArray, FloatArray] | None:
    """The shortest collision-free Reeds-Shepp curve with at most one cusp to a pose of the goal line."""
    gp = goal.pose
    c, s = math.cos(gp.yaw_rad), math.sin(gp.yaw_rad)
    offsets = np.arange(-goal.along_tolerance_m, goal.along_tolerance_m + 1e-9, 1.0)
    start = (float(pose[0]), float(pose[1]), float(pose[2]))
    paths = [reeds_shepp_path(start, (gp.x_m + o * c, gp.y_m + o * s, gp.yaw_rad), vehicle.turning_radius_m)
             for o in offsets]
    for path in sorted(paths, key=lambda q: q.length_m):
        if not path.segments or path.direction_changes > 1:
            continue
        poses, dirs = sample_path(start, path, spacing_m)
        if checker.all_free(poses[1:]):
            return poses[1:], dirs[1:]
    return None


def driver_kturn(checker: FootprintChecker, vehicle: VehicleParams, start: Pose2D, goal: SearchGoal,
                 spacing_m: float = 0.05, max_moves: int = MAX_KTURN_MOVES) -> SearchResult:
    """Alternate full-lock arcs (forward, reverse, ...) to the road's limits until a Reeds-Shepp
    curve with at most one cusp connects to the goal line."""
    t0 = time.perf_counter()
    pose = np.array([start.x_m, start.y_m, start.yaw_rad])
    gp = goal.pose
    # turn towards the side the oncoming lane is on
    side = math.copysign(1.0, -math.sin(start.yaw_rad) * (gp.x_m - start.x_m)
                         + math.cos(start.yaw_rad) * (gp.y_m - start.y_m))
    parts: list[FloatArray] = [pose[None, :]]
    dirs: list[FloatArray] = [np.zeros(1)]
    kmax = vehicle.max_curvature_1pm
    for move in range(max_moves):
        tail = _connect(checker, vehicle, pose, goal, spacing_m)
        if tail is not None:
            parts.append(tail[0])
            dirs.append(tail[1])
            return _as_result(parts, dirs, move, time.perf_counter() - t0)
        direction = 1.0 if move % 2 == 0 else -1.0
        s = direction * np.arange(spacing_m, math.pi * vehicle.turning_radius_m, spacing_m)
        arc = arc_poses(float(pose[0]), float(pose[1]), float(pose[2]), side * direction * kmax, s)
        # never turn past the goal heading
        remaining = np.mod(side * (gp.yaw_rad - arc[:, 2]), 2 * math.pi)
        passed = np.flatnonzero(np.diff(remaining) > math.pi)
        limit = int(passed[0]) + 1 if passed.size else arc.shape[0]
        free = checker.free(arc[:limit])
        n = int(np.argmin(free)) if not np.all(free) else limit
        if n == 0:
            break
        parts.append(arc[:n])
        dirs.append(np.full(n, direction))
        pose = arc[n - 1]
    return SearchResult(False, "no path (K-turn manoeuvre did not reach the oncoming lane)",
                        planning_time_s=time.perf_counter() - t0)


def _as_result(parts: list[FloatArray], dirs: list[FloatArray], moves: int, time_s: float) -> SearchResult:
    poses = np.concatenate(parts)
    directions = np.concatenate(dirs)
    directions[0] = directions[1] if directions.size > 1 else 1.0
    length = float(np.sum(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))))
    return SearchResult(True, "found", poses, directions, length, moves, time_s, analytic=True)


def plan_kturn(start: Pose2D, current_lane_xy_m: FloatArray, oncoming_lane_xy_m: FloatArray,
               current_width_m: float, oncoming_width_m: float | None = None,
               obstacles: Sequence[ObstacleInput] = (), params: ZonePlannerParams | None = None,
               goal_ahead_m: float = 0.0, goal_along_tolerance_m: float = 8.0, use_search: bool = True) -> ZonePlan:
    """Plan a K-turn from ``start`` on the current lane onto the oncoming lane.

    ``*_lane_xy_m`` are centre lines in driving direction of each lane. The turn may end anywhere
    within ``goal_along_tolerance_m`` of the pose beside the car. Returns a :class:`ZonePlan`
    (one trajectory per gear; ``direction_changes`` is the number of cusps).
    """
    p = params if params is not None else kturn_params()
    width_onc = current_width_m if oncoming_width_m is None else oncoming_width_m
    try:
        space = b_shaped_space(current_lane_xy_m, current_width_m, oncoming_lane_xy_m, width_onc, start)
        goal_pose = kturn_goal(oncoming_lane_xy_m, start, goal_ahead_m)
        planner = ZonePlanner(space, (), p)
        checker = planner.checker_for(obstacles)
    except PlanningInputError as exc:
        return ZonePlan(False, str(exc))
    goal = SearchGoal(goal_pose, label="k-turn", along_tolerance_m=goal_along_tolerance_m)
    search = HybridAStar(checker, p.vehicle, p.search)
    problem = search.check_problem(start, goal)
    if problem is not None:
        return ZonePlan(False, problem)
    result = driver_kturn(checker, p.vehicle, start, goal, p.search.sample_spacing_m)
    if not result.found and use_search:
        result = search.search(start, goal)
    if not result.found:
        return ZonePlan(False, result.reason, planning_time_s=result.planning_time_s, expansions=result.expansions)
    return planner.finish(result, checker)
