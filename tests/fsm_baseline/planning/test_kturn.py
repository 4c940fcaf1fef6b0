from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from shapely.geometry import box

from annieway_gym.types import Gear, Pose2D
from fsm_baseline.planning.footprint import footprint_polygon
from fsm_baseline.planning.kturn import b_shaped_space, kturn_params, plan_kturn
from fsm_baseline.planning.params import VehicleParams, ZonePlannerParams
from tests.fsm_baseline.planning.budgets import expansion_budget

PARAMS = expansion_budget(kturn_params())  # the search's expansions bound it, not the wall clock


def _road(total_width_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    lane = total_width_m / 2
    return np.array([[-40, -lane / 2], [40, -lane / 2]]), np.array([[40, lane / 2], [-40, lane / 2]]), lane


def _check(plan, space, obstacles=()) -> None:  # type: ignore[no-untyped-def]
    v = kturn_params().vehicle
    for p in plan.poses:
        fp = footprint_polygon(tuple(p), v)
        assert space.contains(fp)
        assert not any(fp.intersects(o) for o in obstacles)


def test_three_point_turn_on_a_wide_road() -> None:
    cur, onc, lane = _road(10.0)
    start = Pose2D(0, -lane / 2, 0.0)
    plan = plan_kturn(start, cur, onc, lane, params=PARAMS)
    assert plan.found, plan.reason
    assert plan.direction_changes == 2
    assert [t.gear for t in plan.trajectories] == [Gear.DRIVE, Gear.REVERSE, Gear.DRIVE]
    end = plan.poses[-1]
    assert abs(math.remainder(end[2] - math.pi, 2 * math.pi)) < math.radians(6)
    assert abs(end[1] - lane / 2) < 0.5
    _check(plan, b_shaped_space(cur, lane, onc, lane, start))


def test_kturn_on_a_7m_road_needs_more_points() -> None:
    cur, onc, lane = _road(7.0)
    start = Pose2D(0, -lane / 2, 0.0)
    plan = plan_kturn(start, cur, onc, lane, params=PARAMS)
    assert plan.found, plan.reason
    assert plan.direction_changes >= 2
    _check(plan, b_shaped_space(cur, lane, onc, lane, start))


def test_kturn_with_non_parallel_lanes_and_an_obstacle() -> None:
    cur = np.array([[-40, -2.5], [40, -2.5]])
    onc = np.array([[40, 3.5], [-40, 1.5]])  # converging slightly
    start = Pose2D(0, -2.5, 0.0)
    obstacles = [box(-9.0, 1.0, -7.0, 3.0)]
    plan = plan_kturn(start, cur, onc, 5.0, obstacles=obstacles, params=PARAMS)
    assert plan.found, plan.reason
    assert plan.direction_changes >= 2
    _check(plan, b_shaped_space(cur, 5.0, onc, 5.0, start), obstacles)


def test_kturn_blocked_reports_no_path() -> None:
    cur, onc, lane = _road(10.0)
    plan = plan_kturn(Pose2D(0, -lane / 2, 0.0), cur, onc, lane, obstacles=[box(-30, 0.2, 30, 5)], params=PARAMS)
    assert not plan.found
    assert plan.reason


def test_kturn_with_a_large_turning_radius_turns_in_few_expansions() -> None:
    """The simulated car (highway-env's bicycle: 5 m wheelbase, 0.6 rad lock, planned with an 8 m
    radius) on NQE's 7.3 m two-lane road: the search step grows with the radius, so a full-lock step
    changes the heading bin and the search turns the car (with 0.5 m steps it needed 25 000
    expansions and 30 s)."""
    car = VehicleParams(length_m=5.0, width_m=2.0, wheelbase_m=5.0, rear_overhang_m=0.0, turning_radius_m=8.0)
    params = expansion_budget(kturn_params(replace(ZonePlannerParams(), vehicle=car)), max_expansions=2_000)
    assert params.search.step_m * car.max_curvature_1pm > 2 * math.pi / params.search.heading_bins
    cur, onc, lane = _road(2 * 3.6576)
    start = Pose2D(0, -lane / 2 + 1.4, -0.21)  # where the car stood in NQE area A: angled, off centre
    plan = plan_kturn(start, cur, onc, lane, params=params, goal_ahead_m=2.5)
    assert plan.found, plan.reason
    assert plan.direction_changes >= 2
    end = plan.poses[-1]
    assert abs(math.remainder(end[2] - math.pi, 2 * math.pi)) < math.radians(6)
    assert abs(end[1] - lane / 2) < 0.5
    space = b_shaped_space(cur, lane, onc, lane, start)
    for p in plan.poses:
        assert space.contains(footprint_polygon(tuple(p), car))
