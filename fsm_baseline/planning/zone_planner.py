"""The zone planner facade: goals, planning, per-cycle path check, replanning, progress.

This is the "special path finding component" of the paper (§IV-E): the ``Zone`` states of the
state machine give it a goal (a parking spot, leaving a spot, a zone exit or any pose), call
:meth:`ZonePlanner.update` every cycle with the current pose and obstacles, and read back a
:class:`ZoneProgress` (following, replanned, reached, no path, stuck). The planner checks the
rest of its path against the current obstacles every cycle and replans from the current pose
when the path is blocked. It holds no state-machine logic.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from annieway_gym.types import FloatArray, Gear, Pose2D, StaticObstacle, TrackedObject, Trajectory
from fsm_baseline.planning.costmap import ObstacleGrid, PlanningInputError, build_grid, obstacle_polygons
from fsm_baseline.planning.footprint import FootprintChecker, footprint_polygon
from fsm_baseline.planning.heuristics import HeuristicCache
from fsm_baseline.planning.hybrid_astar import HybridAStar, SearchGoal, SearchResult
from fsm_baseline.planning.params import VehicleParams, ZonePlannerParams
from fsm_baseline.planning.reeds_shepp import reeds_shepp_length
from fsm_baseline.planning.shortcut import shortcut_path
from fsm_baseline.planning.trajectory import (
    PathSegment,
    segments_to_trajectories,
    smooth_path,
    split_at_cusps,
)
from fsm_baseline.planning.zone_map import SpotGeometry, ZoneMap

Clock = Callable[[], float]
ObstacleInput: TypeAlias = BaseGeometry | StaticObstacle | TrackedObject


class ZoneGoalKind(enum.Enum):
    SPOT = "spot"
    LEAVE_SPOT = "leave_spot"
    EXIT = "exit"
    POSE = "pose"


@dataclass(frozen=True, slots=True)
class ZoneGoal:
    """Where the zone planner should bring the car, and the gear rules on the way."""

    kind: ZoneGoalKind
    pose: Pose2D
    final_direction: int | None = None
    start_direction: int | None = None
    label: str = ""
    along_tolerance_m: float = 0.0

    @classmethod
    def park(cls, spot: SpotGeometry, vehicle: VehicleParams) -> ZoneGoal:
        """Park forward in (DARPA rule), front bumper at the spot's checkpoint."""
        return cls(ZoneGoalKind.SPOT, spot.parked_pose(vehicle), final_direction=1, label=spot.spot_id)

    @classmethod
    def leave_spot(cls, target: Pose2D, label: str = "") -> ZoneGoal:
        """Leave a spot in reverse, then drive to ``target`` (e.g. the exit pose)."""
        return cls(ZoneGoalKind.LEAVE_SPOT, target, start_direction=-1, label=label)

    @classmethod
    def exit(cls, pose: Pose2D, label: str = "") -> ZoneGoal:
        """Drive to a zone exit, arriving forward."""
        return cls(ZoneGoalKind.EXIT, pose, final_direction=1, label=label)

    @classmethod
    def to_pose(cls, pose: Pose2D, label: str = "") -> ZoneGoal:
        return cls(ZoneGoalKind.POSE, pose, label=label)


@dataclass(frozen=True)
class ZonePlan:
    """A planned path and its trajectories (one per gear); ``found=False`` carries the reason."""

    found: bool
    reason: str
    poses: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    directions: FloatArray = field(default_factory=lambda: np.zeros(0))
    trajectories: tuple[Trajectory, ...] = ()
    planning_time_s: float = 0.0
    expansions: int = 0
    # from the start of planning (the planner's clock) to the moment the planner held its first
    # complete collision-free path from start to goal that keeps the goal's gear rules: the
    # search's (or candidate stage's) answer, before shortcut, smoothing and trajectories
    time_to_first_solution_s: float = 0.0
    # the planning time by stage, in order: "search" (obstacle input, problem checks, candidates /
    # search: ends at the first solution), "shortcut", "smoothing", "trajectories"; they sum to
    # ``planning_time_s`` up to the few clock reads between them
    stage_times_s: tuple[tuple[str, float], ...] = ()

    @property
    def length_m(self) -> float:
        if self.poses.shape[0] < 2:
            return 0.0
        return float(np.sum(np.hypot(np.diff(self.poses[:, 0]), np.diff(self.poses[:, 1]))))

    @property
    def direction_changes(self) -> int:
        return max(0, len(self.trajectories) - 1)

    def summary(self) -> dict[str, object]:
        return {"found": self.found, "reason": self.reason, "length_m": round(self.length_m, 3),
                "planning_time_s": round(self.planning_time_s, 4),
                "time_to_first_solution_s": round(self.time_to_first_solution_s, 4),
                "direction_changes": self.direction_changes}


class PlannerStatus(enum.Enum):
    IDLE = "idle"
    FOLLOWING = "following"
    REPLANNED = "replanned"
    REACHED = "reached"
    NO_PATH = "no path"
    STUCK = "stuck"


@dataclass(frozen=True)
class ZoneProgress:
    """What the planner reports to its caller every cycle."""

    status: PlannerStatus
    reason: str
    plan: ZonePlan | None
    distance_to_goal_m: float
    remaining_path_m: float
    replans: int


def object_polygons(obstacles: Sequence[ObstacleInput]) -> list[BaseGeometry]:
    """Shapely polygons of mixed obstacle inputs (geometries, static obstacles, tracked objects)."""
    out: list[BaseGeometry] = []
    for o in obstacles:
        if isinstance(o, StaticObstacle):
            out.extend(obstacle_polygons([o]))
        elif isinstance(o, TrackedObject):
            out.append(_object_box(o))
        else:
            out.append(o)
    return out


def _object_box(o: TrackedObject) -> Polygon:
    c, s = math.cos(o.pose.yaw_rad), math.sin(o.pose.yaw_rad)
    hl, hw = 0.5 * o.length_m, 0.5 * o.width_m
    local = ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw))
    pts = [(o.pose.x_m + c * a - s * b, o.pose.y_m + s * a + c * b) for a, b in local]
    return Polygon(pts)


class ZonePlanner:
    """Plans in one drivable area with its static obstacles; extra obstacles come per call."""

    def __init__(self, drivable: BaseGeometry, static_obstacles: Sequence[BaseGeometry] = (),
                 params: ZonePlannerParams | None = None, clock: Clock = time.perf_counter) -> None:
        self.params = params or ZonePlannerParams()
        self.clock = clock
        v = self.params.vehicle
        sweep = 0.5 * self.params.search.sample_spacing_m * (1.0 + v.corner_radius_m * v.max_curvature_1pm)
        self.base_grid = build_grid(drivable, static_obstacles, self.params.collision.grid_resolution_m)
        self.base_checker = FootprintChecker(self.base_grid, v, self.params.collision, sweep)
        self._grid_cache: tuple[bytes, ObstacleGrid] | None = None
        self._heuristics = HeuristicCache()
        self._plan: ZonePlan | None = None
        self._goal: ZoneGoal | None = None
        self._progress_index = 0
        self._best_remaining_m = math.inf
        self._last_progress_s = 0.0
        self._replans = 0
        self._last_failed_s = -math.inf

    @classmethod
    def from_zone_map(cls, zone_map: ZoneMap, params: ZonePlannerParams | None = None,
                      clock: Clock = time.perf_counter) -> ZonePlanner:
        return cls(zone_map.perimeter, zone_map.obstacles, params, clock)

    def clear_caches(self) -> None:
        """Forget what earlier plans left for later ones (the holonomic heuristics, the grid with
        the last per-call obstacles), so the next plan starts as on a fresh planner."""
        self._heuristics = HeuristicCache()
        self._grid_cache = None

    # --- one-shot planning ---------------------------------------------------------------
    def checker_for(self, obstacles: Sequence[ObstacleInput] = ()) -> FootprintChecker:
        """The footprint checker on the static map plus ``obstacles`` (cached for equal inputs)."""
        polys = object_polygons(obstacles)
        if not polys:
            return self.base_checker
        key = b"".join(p.wkb for p in polys)
        if self._grid_cache is None or self._grid_cache[0] != key:
            self._grid_cache = (key, self.base_grid.with_obstacles(polys))
        return self.base_checker.with_grid(self._grid_cache[1])

    def plan(self, start: Pose2D, goal: ZoneGoal, obstacles: Sequence[ObstacleInput] = (),
             start_gear: Gear | None = None, start_speed_mps: float = 0.0, start_time_s: float = 0.0) -> ZonePlan:
        """Search, smooth and time-parameterise a path; never raises on an unsolvable problem."""
        t0 = self.clock()
        try:
            checker = self.checker_for(obstacles)
        except PlanningInputError as exc:
            return ZonePlan(False, f"bad obstacle: {exc}")
        search = HybridAStar(checker, self.params.vehicle, self.params.search, self.clock, self._heuristics)
        start_dir = None if start_gear is None else (1 if start_gear == Gear.DRIVE else -1)
        sgoal = SearchGoal(goal.pose, goal.final_direction, goal.start_direction, goal.label or goal.kind.value,
                           goal.along_tolerance_m)
        result = search.search(start, sgoal, start_direction=start_dir)
        t_first = self.clock()  # the first solution (or none) is in hand
        if not result.found:
            return ZonePlan(False, result.reason, planning_time_s=t_first - t0, expansions=result.expansions,
                            stage_times_s=(("search", t_first - t0),))
        shortened = self.shorten(result, checker, sgoal)
        t_short = self.clock()
        # every pose of the search's and the shortcut's path was checked with this checker
        return self.finish(shortened, checker, start_speed_mps, start_time_s, t0, checked=True,
                           stages=(("search", t_first - t0), ("shortcut", t_short - t_first)), stages_end=t_short)

    def shorten(self, result: SearchResult, checker: FootprintChecker, goal: SearchGoal) -> SearchResult:
        """Shortcut the path with Reeds-Shepp curves (gear rules kept), unless it already has the
        obstacle-free shortest length, which nothing can beat."""
        v = self.params.vehicle
        a, b = result.poses[0], result.poses[-1]
        if result.length_m <= reeds_shepp_length(a, b, v.turning_radius_m) + 0.1:
            return result
        poses, directions = shortcut_path(result.poses, result.directions, checker, v.turning_radius_m,
                                          self.params.search.sample_spacing_m, goal.start_direction,
                                          goal.final_direction, min_gear_run_m=self.params.search.step_m,
                                          ruled_out_to_end=result.ruled_out_to_end,
                                          shortest_span=result.shortest_span)
        return SearchResult(True, result.reason, poses, directions, result.cost, result.expansions,
                            result.planning_time_s, result.analytic)

    def finish(self, result: SearchResult, checker: FootprintChecker, start_speed_mps: float = 0.0,
               start_time_s: float = 0.0, t0: float | None = None, checked: bool = False,
               stages: tuple[tuple[str, float], ...] | None = None, stages_end: float | None = None) -> ZonePlan:
        """Smooth a found search result and turn it into one trajectory per gear. ``checked``: every
        pose of ``result`` was found free by ``checker`` (the smoothing then checks only the poses it
        moves). ``stages``: the stage times before this one, up to the clock reading ``stages_end``
        (the first being the search, up to the first solution); without them the search's own time
        is the first stage."""
        t_in = self.clock()
        t0 = t_in - result.planning_time_s if t0 is None else t0
        if stages is None:
            stages, stages_end = (("search", result.planning_time_s),), t_in
        segments = split_at_cusps(result.poses, result.directions)
        segments = smooth_path(segments, checker, self.params.smoothing_iterations, self.params.smoothing_weight,
                               self.params.vehicle.max_curvature_1pm, segments_free=checked)
        t_smooth = self.clock()
        trajectories = segments_to_trajectories(segments, self.params.speed, start_time_s, start_speed_mps)
        poses, directions = _join(segments)
        t_end = self.clock()
        end = t_in if stages_end is None else stages_end
        stage_times = (*stages, ("smoothing", t_smooth - end), ("trajectories", t_end - t_smooth))
        return ZonePlan(True, "found", poses, directions, tuple(trajectories), t_end - t0, result.expansions,
                        time_to_first_solution_s=stages[0][1], stage_times_s=stage_times)

    # --- the per-cycle loop ---------------------------------------------------------------
    def set_goal(self, start: Pose2D, goal: ZoneGoal, now_s: float, obstacles: Sequence[ObstacleInput] = (),
                 start_gear: Gear | None = None) -> ZoneProgress:
        """Start working on a new goal: plan from ``start`` and reset progress monitoring."""
        self._goal = goal
        self._replans = 0
        self._last_progress_s = now_s
        self._best_remaining_m = math.inf
        self._progress_index = 0
        self._plan = self.plan(start, goal, obstacles, start_gear, start_time_s=now_s)
        self._best_remaining_m = self._remaining_m()
        if not self._plan.found:
            self._last_failed_s = now_s
            return self._progress(PlannerStatus.NO_PATH, self._plan.reason, start)
        return self._progress(PlannerStatus.FOLLOWING, "planned", start)

    def update(self, pose: Pose2D, now_s: float, obstacles: Sequence[ObstacleInput] = (),
               gear: Gear | None = None) -> ZoneProgress:
        """One cycle: goal reached? progress made? path still free? replan if blocked."""
        goal = self._goal
        if goal is None:
            return ZoneProgress(PlannerStatus.IDLE, "no goal", None, math.inf, 0.0, 0)
        rp = self.params.replan
        if (pose.distance_to(goal.pose) <= rp.goal_reached_distance_m
                and abs(math.remainder(pose.yaw_rad - goal.pose.yaw_rad, 2 * math.pi)) <= rp.goal_reached_heading_rad):
            return self._progress(PlannerStatus.REACHED, "goal reached", pose)
        plan = self._plan
        if plan is not None and plan.found:
            self._advance(pose)
            remaining = self._remaining_m()
            if remaining < self._best_remaining_m - rp.progress_indicator_m:
                self._best_remaining_m = remaining
                self._last_progress_s = now_s
            checker = self.checker_for(obstacles)
            if checker.all_free(plan.poses[self._progress_index:]):
                if now_s - self._last_progress_s > rp.stuck_timeout_s:
                    return self._progress(PlannerStatus.STUCK, "no progress along the path", pose)
                return self._progress(PlannerStatus.FOLLOWING, "path free", pose)
            reason = "path blocked"
        else:
            reason = plan.reason if plan is not None else "no plan"
            if now_s - self._last_failed_s < 1.0:
                return self._progress(PlannerStatus.NO_PATH, reason, pose)
        return self._replan(pose, now_s, obstacles, gear, reason)

    def _replan(self, pose: Pose2D, now_s: float, obstacles: Sequence[ObstacleInput], gear: Gear | None,
                reason: str) -> ZoneProgress:
        assert self._goal is not None
        if self._replans >= self.params.replan.max_replans_per_goal:
            return self._progress(PlannerStatus.STUCK, f"{reason}; replan limit reached", pose)
        self._replans += 1
        new = self.plan(pose, self._goal, obstacles, gear, start_time_s=now_s)
        if not new.found:
            self._plan = new
            self._last_failed_s = now_s
            if now_s - self._last_progress_s > self.params.replan.stuck_timeout_s:
                return self._progress(PlannerStatus.STUCK, f"{reason}; {new.reason}", pose)
            return self._progress(PlannerStatus.NO_PATH, f"{reason}; {new.reason}", pose)
        self._plan = new
        self._progress_index = 0
        self._best_remaining_m = self._remaining_m()  # progress is measured along the new path
        return self._progress(PlannerStatus.REPLANNED, reason, pose)

    def _advance(self, pose: Pose2D) -> None:
        """Move the progress index to the closest path pose ahead (never backwards)."""
        assert self._plan is not None
        poses = self._plan.poses
        window = poses[self._progress_index: self._progress_index + 200]
        if window.shape[0] == 0:
            return
        d = np.hypot(window[:, 0] - pose.x_m, window[:, 1] - pose.y_m)
        self._progress_index += int(np.argmin(d))

    def _remaining_m(self) -> float:
        if self._plan is None or not self._plan.found:
            return math.inf
        rest = self._plan.poses[self._progress_index:]
        if rest.shape[0] < 2:
            return 0.0
        return float(np.sum(np.hypot(np.diff(rest[:, 0]), np.diff(rest[:, 1]))))

    def _progress(self, status: PlannerStatus, reason: str, pose: Pose2D) -> ZoneProgress:
        goal = self._goal
        dist = pose.distance_to(goal.pose) if goal is not None else math.inf
        remaining = self._remaining_m() if status not in (PlannerStatus.REACHED,) else 0.0
        return ZoneProgress(status, reason, self._plan, dist, remaining, self._replans)

    @property
    def current_plan(self) -> ZonePlan | None:
        return self._plan


def _join(segments: Sequence[PathSegment]) -> tuple[FloatArray, FloatArray]:
    if not segments:
        return np.zeros((0, 3)), np.zeros(0)
    poses = [segments[0].poses]
    dirs = [np.full(segments[0].poses.shape[0], float(segments[0].direction))]
    for seg in segments[1:]:
        poses.append(seg.poses[1:])
        dirs.append(np.full(seg.poses.shape[0] - 1, float(seg.direction)))
    return np.vstack(poses), np.concatenate(dirs)


def footprints_along(poses: FloatArray, vehicle: VehicleParams, every: int = 1) -> list[Polygon]:
    """Footprint polygons of every ``every``-th pose (for exact checks and plots)."""
    return [footprint_polygon((float(p[0]), float(p[1]), float(p[2])), vehicle) for p in poses[::every]]
