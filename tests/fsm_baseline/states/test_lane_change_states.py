"""LaneChange states on the DARPA sample: overtaking on the oncoming lane of Indiana Rd (3.1/3.2),
waiting for oncoming traffic, aborting when a car appears out of a sight shadow, and a change to the
same-direction neighbour lane on Michigan Ave (1.1/1.2, broken white between them) that the mission asks for."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest

from annieway_gym.types import Mission, OperatorSignal, StaticObstacle, TrackedObject
from annieway_gym.world.geometry import project_on_polyline
from annieway_gym.world.road_graph import RoadGraph
from tests.conftest import SAMPLE_MDF, SAMPLE_RNDF
from tests.fsm_baseline.planner_loop import Run, lane_length, pose_on_lane, run

Scene = tuple[Sequence[TrackedObject], Sequence[StaticObstacle], OperatorSignal | None]


@pytest.fixture(scope="module")
def graph() -> RoadGraph:
    return RoadGraph.from_files(SAMPLE_RNDF, SAMPLE_MDF)


def blockade_at(graph: RoadGraph, lane: tuple[int, int], station_m: float) -> StaticObstacle:
    p = pose_on_lane(graph, lane, station_m)
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    corners = ((-1.0, -1.4), (1.0, -1.4), (1.0, 1.4), (-1.0, 1.4))
    return StaticObstacle(1, tuple((p.x_m + dx * c - dy * s, p.y_m + dx * s + dy * c) for dx, dy in corners))


def oncoming(graph: RoadGraph, station_on_31_m: Callable[[float], float], speed_mps: float
             ) -> Callable[[float], TrackedObject]:
    """A car on lane 3.2 (the oncoming lane of 3.1) at the place that is ``station_on_31_m(t)`` on 3.1."""
    total = lane_length(graph, (3, 2))
    line32 = graph.lane_polyline((3, 2))

    def at(t: float) -> TrackedObject:
        p = pose_on_lane(graph, (3, 1), station_on_31_m(t))
        _, s32, _, _ = project_on_polyline(line32, p.x_m, p.y_m)
        q = pose_on_lane(graph, (3, 2), min(max(s32, 0.0), total))
        return TrackedObject(9, q, speed_mps)

    return at


def lateral_m(graph: RoadGraph, r: Run, i: int) -> float:
    return project_on_polyline(graph.lane_polyline((3, 1)), r.x_m[i], r.y_m[i])[0]


MISSION = Mission((4,))  # checkpoint 4 (3.1.6) lies beyond the blockade on lane 3.1


def test_blockade_is_passed_on_the_oncoming_lane_within_40_m(graph: RoadGraph) -> None:
    block = blockade_at(graph, (3, 1), 70.0)

    def world(t: float) -> Scene:
        return [], [block], None

    r = run(graph, MISSION, pose_on_lane(graph, (3, 1), 20.0), world, duration_s=40.0,
            stop_when=lambda run_: run_.leaf[-1] == "DriveOnLane" and "ChangeBackFromOppositeLane" in run_.leaf)
    seq = r.sequence()
    order = ["ChangeToLeftOppositeLane", "DriveOnOppositeLane", "ChangeBackFromOppositeLane", "DriveOnLane"]
    assert [s for s in seq if s in order][-4:] == order
    off = [i for i in range(len(r.t_s)) if lateral_m(graph, r, i) > 0.5]
    line = graph.lane_polyline((3, 1))
    s_leave = project_on_polyline(line, r.x_m[off[0]], r.y_m[off[0]])[1]
    s_back = project_on_polyline(line, r.x_m[off[-1]], r.y_m[off[-1]])[1]
    assert s_back - s_leave <= 40.0  # DARPA: the complete manoeuvre within 40 m
    gap_ok = [math.dist((r.x_m[i], r.y_m[i]), np.mean(block.polygon_m, axis=0)) for i in range(len(r.t_s))]
    assert min(gap_ok) > 3.0  # never touched the blockade


def test_backs_up_behind_a_stopped_car_to_pass_it_with_8_m_fore_separation(graph: RoadGraph) -> None:
    """Stopped 5-10 m behind a standing car (DARPA), the ego reverses before it leaves the lane."""
    car = TrackedObject(7, pose_on_lane(graph, (3, 1), 70.0), 0.0)

    def world(t: float) -> Scene:
        return [car], [], None

    r = run(graph, MISSION, pose_on_lane(graph, (3, 1), 30.0), world, duration_s=60.0,
            stop_when=lambda run_: "DriveOnOppositeLane" in run_.leaf)
    assert "DriveOnOppositeLane" in r.leaf
    line = graph.lane_polyline((3, 1))
    station = [project_on_polyline(line, x, y)[1] for x, y in zip(r.x_m, r.y_m, strict=True)]
    car_rear = 70.0 - car.length_m / 2
    ego_half = 2.5
    i_lc = r.leaf.index("LaneChangePrepare")
    stood = station[i_lc]
    assert 5.0 <= car_rear - (stood + ego_half) <= 10.0  # the approach stop
    assert min(station[i_lc:]) < stood - 4.0  # backed up
    half_width = graph.edges[graph.lane_edges[(3, 1)][0]].width_m / 2
    i_out = next(i for i in range(i_lc, len(r.t_s)) if lateral_m(graph, r, i) > half_width)
    assert car_rear - (station[i_out] + ego_half) >= 8.0  # DARPA: 8 m fore separation when leaving the lane


def test_waits_at_the_change_point_for_oncoming_traffic(graph: RoadGraph) -> None:
    block = blockade_at(graph, (3, 1), 70.0)
    car = oncoming(graph, lambda t: 160.0 - 8.0 * t, 8.0)

    def world(t: float) -> Scene:
        c = car(t)
        return ([c] if 160.0 - 8.0 * t > -20.0 else []), [block], None

    free = run(graph, MISSION, pose_on_lane(graph, (3, 1), 20.0), lambda t: ([], [block], None), duration_s=30.0,
               stop_when=lambda run_: run_.leaf[-1] == "ChangeToLeftOppositeLane")
    r = run(graph, MISSION, pose_on_lane(graph, (3, 1), 20.0), world, duration_s=40.0,
            stop_when=lambda run_: run_.leaf[-1] == "ChangeToLeftOppositeLane")
    assert r.leaf[-1] == "ChangeToLeftOppositeLane"
    t_go = r.first_time_in("ChangeToLeftOppositeLane")
    assert t_go > free.first_time_in("ChangeToLeftOppositeLane") + 2.0
    passed_s = (160.0 - 40.0) / 8.0  # the oncoming car is behind the ego's start by then
    assert t_go >= passed_s - 3.0
    assert "LaneChangeAbort" not in r.sequence()


def test_car_out_of_a_sight_shadow_aborts_the_overtake(graph: RoadGraph) -> None:
    block = blockade_at(graph, (3, 1), 70.0)
    appear: dict[str, float] = {}
    car = oncoming(graph, lambda t: 110.0 - 8.0 * (t - appear["t"]), 8.0)

    def world(t: float) -> Scene:
        if "t" in appear and t - appear["t"] < 16.0:
            return [car(t)], [block], None
        return [], [block], None

    def trigger(r: Run) -> bool:
        if "t" not in appear and r.leaf[-1] == "ChangeToLeftOppositeLane":
            appear["t"] = r.t_s[-1] + 0.5  # appears 40 m ahead on the oncoming lane
        return "LaneChangeRecover" in r.leaf and r.leaf[-1] == "ChangeToLeftOppositeLane" \
            and r.t_s[-1] > appear.get("t", 1e9) + 16.0

    r = run(graph, MISSION, pose_on_lane(graph, (3, 1), 20.0), world, duration_s=60.0, stop_when=trigger)
    seq = r.sequence()
    assert "LaneChangeRecover" in seq
    i_abort = seq.index("LaneChangeRecover")
    assert "ChangeToLeftOppositeLane" in seq[:i_abort]
    assert "ChangeToLeftOppositeLane" in seq[i_abort:]  # retried once the lane was free
    assert r.entered_at("LaneChangeAbort") < appear["t"] + 2.0


def test_mission_lane_change_to_the_right_neighbour(graph: RoadGraph) -> None:
    """Michigan Ave: lane 1.1 has no exits, so the route changes to 1.2 (broken white between them)
    before the blockade in 1.1; afterwards the car drives on 1.2's centre line."""
    p = pose_on_lane(graph, (1, 1), 130.0)
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    corners = ((-1, -1.4), (1, -1.4), (1, 1.4), (-1, 1.4))
    box = tuple((p.x_m + dx * c - dy * s, p.y_m + dx * s + dy * c) for dx, dy in corners)
    block = StaticObstacle(2, box)
    target = graph.rndf.checkpoints  # any checkpoint reachable from lane 1.2's end
    mission = Mission((next(c for c, w in target.items() if w[:2] == (3, 1)),))
    def settled(run_: Run) -> bool:
        return "ChangeToRightLane" in run_.leaf and run_.t_s[-1] > run_.times_in("ChangeToRightLane")[-1] + 5.0

    r = run(graph, mission, pose_on_lane(graph, (1, 1), 40.0), lambda t: ([], [block], None), duration_s=40.0,
            stop_when=settled)
    assert "ChangeToRightLane" in r.sequence()
    end = len(r.t_s) - 1
    lane12 = graph.lane_polyline((1, 2))
    assert project_on_polyline(lane12, r.x_m[end], r.y_m[end])[0] < 0.6  # on lane 1.2's centre line
