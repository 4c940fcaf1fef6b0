"""The low-level check in the free-space manoeuvres: moving objects only, and only the stop.

Scene on the NQE map (area A's U-turn spot): the ego stands on lane 41.2 (eastbound) and its
manoeuvre crosses lane 41.1 (westbound) northwards, while a car comes along 41.1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import EgoState, Pose2D, TrackedObject, Trajectory, WorldSnapshot
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.context import PlannerContext
from fsm_baseline.planner import AnnieWayPlanner
from fsm_baseline.safety import CollisionCheckStage
from tests.conftest import NQE_MDFS, NQE_RNDF

K_TURN = ("AnnieWay", "Active", "Replan", "GetBackOnTrack")


@pytest.fixture(scope="module")
def graph() -> RoadGraph:
    return RoadGraph.from_files(NQE_RNDF, NQE_MDFS["a"])


def _northwards(x: float, y0: float, speed_mps: float = 2.0, horizon_s: float = 6.0) -> Trajectory:
    t = np.arange(0.0, horizon_s + 1e-9, 0.2)
    n = len(t)
    return Trajectory(t_s=t, x_m=np.full(n, x), y_m=y0 + speed_mps * t, yaw_rad=np.full(n, math.pi / 2),
                      v_mps=np.full(n, speed_mps), a_mps2=np.zeros(n), curvature_1pm=np.zeros(n))


def _check(graph: RoadGraph, ego_y_m: float, car_speed_mps: float) -> tuple[str, Trajectory, Trajectory]:
    ctx = PlannerContext(AnnieWayPlanner().params)
    ctx.graph = graph
    ctx.extras["active_states"] = K_TURN
    stage = CollisionCheckStage()
    ego = EgoState(Pose2D(-385.0, ego_y_m, math.pi / 2), 0.5, length_m=5.0, width_m=2.0)
    car = TrackedObject(3, Pose2D(-368.0, 830.1, math.pi), car_speed_mps, length_m=5.0, width_m=2.0)
    traj = _northwards(-385.0, ego_y_m)
    out = stage(traj, WorldSnapshot(0.0, ego, (car,)), ctx)
    return stage.last_action, traj, out


def test_a_car_coming_along_the_lane_the_manoeuvre_crosses_stops_it_short(graph: RoadGraph) -> None:
    action, _traj, out = _check(graph, 825.0, 5.0)  # its front 0.8 m short of 41.1
    assert action == "stop"
    assert float(out.v_mps[-1]) == 0.0
    assert float(np.max(out.y_m)) + 2.5 < 830.1 - 1.0  # its front stands clear of the car (half width 1 m)


def test_a_standing_car_is_left_to_the_path_planner(graph: RoadGraph) -> None:
    action, traj, out = _check(graph, 825.0, 0.0)
    assert action == "keep" and out is traj


def test_already_in_the_way_it_clears_the_lane_rather_than_stop_in_it(graph: RoadGraph) -> None:
    action, traj, out = _check(graph, 830.1, 5.0)
    assert action == "keep" and out is traj
