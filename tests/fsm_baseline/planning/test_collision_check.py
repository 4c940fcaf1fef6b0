from __future__ import annotations

import numpy as np
from shapely.geometry import box

from annieway_gym.types import Pose2D, TrackedObject, Trajectory
from fsm_baseline.planning.collision_check import LowLevelCollisionCheck, predict_objects
from fsm_baseline.planning.free_navigation import FreeNavigator, predicted_sweep
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.zone_planner import footprints_along
from tests.fsm_baseline.planning.budgets import expansion_budget


def _straight(speed_mps: float = 5.0, length_m: float = 60.0) -> Trajectory:
    x = np.arange(0.0, length_m, 0.5)
    t = x / speed_mps
    n = x.size
    return Trajectory(t, x, np.zeros(n), np.zeros(n), np.full(n, speed_mps), np.zeros(n), np.zeros(n))


ROAD = box(-10, -3.5, 100, 3.5)
LANE = box(-10, -1.75 - 0.25, 100, 1.75)


def test_clear_trajectory_is_kept() -> None:
    check = LowLevelCollisionCheck(drivable=ROAD)
    result = check.check(_straight(), [TrackedObject(1, Pose2D(40, 0, 0), 6.0)])
    assert result.safe and result.action == "keep"


def test_stopped_car_ahead_gives_a_stop_profile_short_of_it() -> None:
    check = LowLevelCollisionCheck(drivable=ROAD, lane_area=box(-10, -1.75, 100, 1.75))
    blocker = TrackedObject(2, Pose2D(20, 0, 0), 0.0)
    result = check.check(_straight(), [blocker])
    assert result.action == "stop" and result.safe
    assert result.conflict_object_id == 2
    traj = result.trajectory
    assert traj.v_mps[-1] == 0.0
    front = traj.x_m[-1] + check.vehicle.rear_axle_to_front_m
    assert front < 20 - 2.4  # stops short of the blocker's rear bumper


def test_small_overlap_is_avoided_by_a_lateral_shift_within_the_lane() -> None:
    check = LowLevelCollisionCheck(drivable=ROAD, lane_area=LANE)
    parked = TrackedObject(3, Pose2D(25, -1.9, 0), 0.0)  # its side is 0.1 m inside our 0.3 m margin
    result = check.check(_straight(), [parked])
    assert result.action == "shift"
    assert result.trajectory.y_m[0] > 0
    for fp in footprints_along(np.column_stack([result.trajectory.x_m, result.trajectory.y_m,
                                                result.trajectory.yaw_rad]), check.vehicle, every=4):
        assert LANE.contains(fp)


def test_never_leaves_the_drivable_area() -> None:
    check = LowLevelCollisionCheck(drivable=box(-10, -3.5, 30, 3.5))
    result = check.check(_straight(), [])
    assert result.action == "stop_drivable"
    corners_x = result.trajectory.x_m.max() + check.vehicle.rear_axle_to_front_m
    assert corners_x <= 30.0


def test_prediction_along_lane_follows_the_curve() -> None:
    lane = np.array([[0, 0], [10, 0], [10, 10]], dtype=float)
    obj = TrackedObject(4, Pose2D(5, 0, 0), 2.0)
    pred = predict_objects([obj], np.array([0.0, 5.0]), {4: lane})
    assert np.allclose(pred[1, 0, :2], [10.0, 5.0])
    straight = predict_objects([obj], np.array([5.0]))
    assert np.allclose(straight[0, 0, :2], [15.0, 0.0])


def test_free_navigation_goes_around_a_static_obstacle_and_a_moving_object() -> None:
    road = box(-5, -3.5, 60, 3.5)
    nav = FreeNavigator(road, expansion_budget(ZonePlannerParams(), 20_000))  # not timed: see budgets.py
    blockade = box(18, -3.5, 22, 0.2)
    oncoming = TrackedObject(5, Pose2D(45, 2.0, np.pi), 0.0)
    plan = nav.plan(Pose2D(2, -1.75, 0), Pose2D(38, -1.75, 0), [blockade], [oncoming])
    assert plan.found, plan.reason
    sweep = predicted_sweep(oncoming, 3.0)
    for fp in footprints_along(plan.poses, nav.planner.params.vehicle, every=3):
        assert road.contains(fp) and not fp.intersects(blockade) and not fp.intersects(sweep)
