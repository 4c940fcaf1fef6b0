from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from annieway_gym.types import Gear, Pose2D, StaticObstacle
from fsm_baseline.planning.costmap import PlanningInputError
from fsm_baseline.planning.heuristics import HolonomicHeuristic
from fsm_baseline.planning.hybrid_astar import HybridAStar, SearchGoal
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.reeds_shepp import reeds_shepp_length
from fsm_baseline.planning.zone_map import ZoneMap, port_pose
from fsm_baseline.planning.zone_planner import PlannerStatus, ZoneGoal, ZonePlan, ZonePlanner, footprints_along
from tests.fsm_baseline.planning.budgets import expansion_budget


def assert_path_clear(plan: ZonePlan, drivable: Polygon, obstacles: list, params: ZonePlannerParams) -> None:
    """Every pose of the path, exact footprint polygon, inside the area and off every obstacle."""
    for fp in footprints_along(plan.poses, params.vehicle):
        assert drivable.contains(fp)
        assert not any(fp.intersects(o) for o in obstacles)


def test_park_and_leave_in_sample_zone(sample_zone: ZoneMap, params: ZonePlannerParams) -> None:
    spot = sample_zone.spot("14.3")
    zone = sample_zone.with_parked_cars(sample_zone.neighbour_spots("14.3"), params.vehicle)
    assert len(zone.obstacles) == 2
    planner = ZonePlanner.from_zone_map(zone, params)
    start = port_pose(zone.entries[0], planner.base_checker, params.vehicle, entering=True)
    assert start is not None
    park = planner.plan(start, ZoneGoal.park(spot, params.vehicle))
    assert park.found, park.reason
    assert park.trajectories[-1].gear == Gear.DRIVE  # forward in
    end = park.poses[-1]
    goal = spot.parked_pose(params.vehicle)
    assert math.hypot(end[0] - goal.x_m, end[1] - goal.y_m) < params.search.goal_position_tolerance_m
    assert_path_clear(park, zone.perimeter, list(zone.obstacles), params)

    exit_pose = port_pose(zone.exits[0], planner.base_checker, params.vehicle, entering=False)
    assert exit_pose is not None
    leave = planner.plan(goal, ZoneGoal.leave_spot(exit_pose))
    assert leave.found, leave.reason
    assert leave.trajectories[0].gear == Gear.REVERSE
    assert leave.direction_changes >= 1
    assert_path_clear(leave, zone.perimeter, list(zone.obstacles), params)


def test_trajectories_stop_at_cusps_and_have_gears(open_lot: Polygon, params: ZonePlannerParams) -> None:
    planner = ZonePlanner(open_lot, [], params)
    # the goal is straight behind: a reverse segment is the cheap way
    plan = planner.plan(Pose2D(20, 12, 0.0), ZoneGoal.to_pose(Pose2D(12, 14, 0.0)))
    assert plan.found
    gears = [t.gear for t in plan.trajectories]
    assert Gear.REVERSE in gears
    for a, b in zip(plan.trajectories, plan.trajectories[1:], strict=False):
        assert a.gear != b.gear
        assert a.v_mps[-1] == 0.0 and b.v_mps[0] == 0.0
        assert b.start_time_s > a.start_time_s + a.t_s[-1]
        assert (a.x_m[-1], a.y_m[-1]) == pytest.approx((b.x_m[0], b.y_m[0]))
    for t in plan.trajectories:
        assert np.all(np.diff(t.t_s) > 0)
        assert t.v_mps.max() > 0.0
        limit = params.speed.max_forward_speed_mps if t.gear == Gear.DRIVE else params.speed.max_reverse_speed_mps
        assert t.v_mps.max() <= limit + 1e-9
        assert np.max(np.abs(t.curvature_1pm)) <= 1.05 * params.vehicle.max_curvature_1pm


def test_obstacle_cost_keeps_clearance(params: ZonePlannerParams) -> None:
    """A corridor with a wide gap and a narrow one: the narrow one is not shorter enough to win."""
    lot = box(0, 0, 40, 20)
    wall = [box(18, 0, 22, 8.6), box(18, 11.4, 22, 20)]  # a 2.8 m gap the car barely fits
    planner = ZonePlanner(lot, wall, params)
    plan = planner.plan(Pose2D(5, 10, 0.0), ZoneGoal.to_pose(Pose2D(35, 10, 0.0)))
    assert plan.found
    clear = planner.base_checker.clearance_m(plan.poses)
    assert clear.min() > 0.0


def test_heuristics_never_exceed_true_cost(params: ZonePlannerParams) -> None:
    """Sampled problems: max(Reeds-Shepp, grid distance) at the start <= cost of the found path."""
    lot = box(0, 0, 40, 24)
    obstacles = [box(15, 8, 18, 16)]
    planner = ZonePlanner(lot, obstacles, params)
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(10):
        s = Pose2D(float(rng.uniform(3, 12)), float(rng.uniform(4, 20)), float(rng.uniform(-math.pi, math.pi)))
        g = Pose2D(float(rng.uniform(22, 37)), float(rng.uniform(4, 20)), float(rng.uniform(-math.pi, math.pi)))
        budget = replace(params.search, max_expansions=3000, timeout_s=60.0)  # deterministic, not timed
        result = HybridAStar(planner.base_checker, params.vehicle, budget).search(s, SearchGoal(g))
        if not result.found:
            continue
        hol = HolonomicHeuristic(planner.base_grid, (g.x_m, g.y_m), params.search.holonomic_resolution_m,
                                 0.5 * params.vehicle.width_m)
        radius = params.vehicle.turning_radius_m
        h = max(reeds_shepp_length((s.x_m, s.y_m, s.yaw_rad), (g.x_m, g.y_m, g.yaw_rad), radius), hol(s.x_m, s.y_m))
        # the path is sampled every 0.1 m: its polyline length is short of the arc length by < 0.1 %
        assert h <= result.cost + 1e-6
        assert h <= 1.001 * result.length_m
        assert hol(s.x_m, s.y_m) <= 1.001 * result.length_m
        checked += 1
    assert checked >= 6


def test_holonomic_heuristic_below_straight_line_when_clear(params: ZonePlannerParams) -> None:
    planner = ZonePlanner(box(0, 0, 40, 24), [], params)
    hol = HolonomicHeuristic(planner.base_grid, (30.0, 12.0), 0.5, 0.9)
    for x, y in [(5, 5), (10, 20), (29, 12), (3, 12)]:
        assert hol(x, y) <= math.hypot(30 - x, 12 - y) + 1e-9
        assert hol(x, y) >= 0.8 * math.hypot(30 - x, 12 - y) - 1.0


def test_replans_when_new_obstacle_blocks_path(open_lot: Polygon, params: ZonePlannerParams) -> None:
    planner = ZonePlanner(open_lot, [], params)
    start = Pose2D(5, 12, 0.0)
    goal = ZoneGoal.to_pose(Pose2D(35, 12, 0.0))
    progress = planner.set_goal(start, goal, now_s=0.0)
    assert progress.status is PlannerStatus.FOLLOWING
    first = progress.plan
    assert first is not None and first.found
    progress = planner.update(start, 0.1)
    assert progress.status is PlannerStatus.FOLLOWING
    blocker = StaticObstacle(1, ((18.0, 10.0), (22.0, 10.0), (22.0, 14.0), (18.0, 14.0)))
    progress = planner.update(start, 0.2, obstacles=[blocker])
    assert progress.status is PlannerStatus.REPLANNED
    assert progress.plan is not None and progress.plan.found and progress.plan is not first
    assert_path_clear(progress.plan, open_lot, [box(18, 10, 22, 14)], params)
    assert planner.update(start, 0.3, obstacles=[blocker]).status is PlannerStatus.FOLLOWING


def test_reports_reached_stuck_and_no_path(open_lot: Polygon, params: ZonePlannerParams) -> None:
    planner = ZonePlanner(open_lot, [], params)
    goal = ZoneGoal.to_pose(Pose2D(35, 12, 0.0))
    planner.set_goal(Pose2D(5, 12, 0.0), goal, now_s=0.0)
    assert planner.update(Pose2D(35.1, 12.0, 0.01), 1.0).status is PlannerStatus.REACHED
    planner.set_goal(Pose2D(5, 12, 0.0), goal, now_s=0.0)
    assert planner.update(Pose2D(5, 12, 0.0), params.replan.stuck_timeout_s + 1.0).status is PlannerStatus.STUCK
    wall = StaticObstacle(2, ((25.0, -1.0), (26.0, -1.0), (26.0, 25.0), (25.0, 25.0)))
    progress = planner.set_goal(Pose2D(5, 12, 0.0), goal, now_s=0.0, obstacles=[wall])
    assert progress.status is PlannerStatus.NO_PATH
    assert "no path" in progress.reason


@pytest.mark.parametrize(("start", "goal", "obstacles", "reason"), [
    (Pose2D(5, 12, 0), Pose2D(20, 12, 0), [box(18, 10, 22, 14)], "goal in collision"),
    (Pose2D(5, 12, 0), Pose2D(60, 12, 0), [], "goal outside zone"),
    (Pose2D(20, 12, 0), Pose2D(35, 12, 0), [box(18, 10, 22, 14)], "start in collision"),
    (Pose2D(0.5, 12, 0), Pose2D(35, 12, 0), [], "start in collision"),
    (Pose2D(math.nan, 12, 0), Pose2D(35, 12, 0), [], "start pose is not finite"),
    (Pose2D(20, 12, 0), Pose2D(20, 13, 0), [box(18, 10, 22, 14)], "goal in collision"),  # both: the goal's
])
@pytest.mark.parametrize("kind", ["pose", "leave", "exit"])
def test_bad_input_gives_reason(open_lot: Polygon, params: ZonePlannerParams, start: Pose2D, goal: Pose2D,
                                obstacles: list, reason: str, kind: str) -> None:
    """Every goal kind gives the same reasons (leaving a spot checks the two poses in the
    candidate stage's first call of the checker)."""
    planner = ZonePlanner(open_lot, obstacles, params)
    zone_goal = {"pose": ZoneGoal.to_pose, "leave": ZoneGoal.leave_spot, "exit": ZoneGoal.exit}[kind](goal)
    plan = planner.plan(start, zone_goal)
    assert not plan.found
    assert plan.reason == reason
    assert plan.poses.shape[0] == 0


def test_empty_perimeter_is_a_clear_error(params: ZonePlannerParams) -> None:
    with pytest.raises(PlanningInputError):
        ZonePlanner(Polygon(), [], params)
    from fsm_baseline.planning.costmap import polygon_from_points

    with pytest.raises(PlanningInputError, match="at least 3"):
        polygon_from_points([(0.0, 0.0), (1.0, 1.0)], "perimeter")


_FAST = expansion_budget(ZonePlannerParams(), 5_000)  # not timed: see budgets.py


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(8, 30), st.floats(2, 20), st.floats(0.3, 4), st.floats(0.3, 4)),
                min_size=1, max_size=6),
       st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi))
def test_property_every_returned_path_is_clear(boxes: list[tuple[float, float, float, float]], yaw0: float,
                                               yaw1: float) -> None:
    lot = box(0, 0, 40, 24)
    obstacles = [box(x, y, x + w, y + h) for x, y, w, h in boxes]
    planner = ZonePlanner(lot, obstacles, _FAST)
    plan = planner.plan(Pose2D(4.5, 12, yaw0), ZoneGoal.to_pose(Pose2D(35.5, 12, yaw1)))
    if plan.found:
        assert_path_clear(plan, lot, obstacles, _FAST)
    else:
        assert plan.reason


def test_the_wall_clock_budget_still_ends_a_live_search() -> None:
    """With the default parameters the search stops after ``timeout_s`` of (injected) clock time."""
    ticks = iter(range(1_000_000))
    planner = ZonePlanner(box(0, 0, 40, 24), [box(15, 0, 18, 20)], ZonePlannerParams(),
                          clock=lambda: float(next(ticks)))  # one second per reading
    plan = planner.plan(Pose2D(5, 12, 0.0), ZoneGoal.to_pose(Pose2D(30, 12, math.pi)))
    assert not plan.found and plan.reason == "no path (search budget exhausted)"
    assert plan.expansions <= ZonePlannerParams().search.timeout_s + 1


def test_time_to_first_solution_ends_before_the_shortcut(sample_zone: ZoneMap, params: ZonePlannerParams,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """The first solution is timed on the planner's (injected) clock up to the search's answer; the
    shortcut, smoothing and trajectories are stages after it, and the stages add up to the plan's time."""
    import fsm_baseline.planning.zone_planner as zp

    now = [0.0]

    def clock() -> float:
        now[0] += 0.001  # every reading advances the clock a little
        return now[0]

    def slow(fn, seconds):  # type: ignore[no-untyped-def]
        def run(*args, **kwargs):  # type: ignore[no-untyped-def]
            now[0] += seconds
            return fn(*args, **kwargs)
        return run

    monkeypatch.setattr(zp, "shortcut_path", slow(zp.shortcut_path, 10.0))
    monkeypatch.setattr(zp, "smooth_path", slow(zp.smooth_path, 100.0))
    monkeypatch.setattr(zp, "segments_to_trajectories", slow(zp.segments_to_trajectories, 1000.0))
    zone = sample_zone.with_parked_cars(sample_zone.neighbour_spots("14.3"), params.vehicle)
    planner = ZonePlanner.from_zone_map(zone, params, clock=clock)
    exit_pose = port_pose(zone.exits[0], planner.base_checker, params.vehicle, entering=False)
    assert exit_pose is not None
    plan = planner.plan(zone.spot("14.3").parked_pose(params.vehicle), ZoneGoal.leave_spot(exit_pose))
    assert plan.found
    stages = dict(plan.stage_times_s)
    assert [name for name, _t in plan.stage_times_s] == ["search", "shortcut", "smoothing", "trajectories"]
    assert 0.0 < plan.time_to_first_solution_s == stages["search"] < 1.0  # the shortcut ran (10 s) after it
    assert 10.0 <= stages["shortcut"] < 11.0
    assert 100.0 <= stages["smoothing"] < 101.0
    assert 1000.0 <= stages["trajectories"] < 1001.0
    assert sum(stages.values()) == pytest.approx(plan.planning_time_s)
    assert plan.summary()["time_to_first_solution_s"] == round(plan.time_to_first_solution_s, 4)
