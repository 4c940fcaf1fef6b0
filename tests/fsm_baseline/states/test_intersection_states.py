"""Intersection states on the DARPA sample's 4-way stop (4.1.4, 4.2.4, 13.1.7, 13.2.2), closed loop."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest

from annieway_gym.types import Mission, OperatorSignal, Pose2D, StaticObstacle, TrackedObject
from annieway_gym.world.geometry import project_on_polyline
from annieway_gym.world.road_graph import RoadGraph
from tests.conftest import SAMPLE_MDF, SAMPLE_RNDF
from tests.fsm_baseline.planner_loop import Run, lane_length, pose_on_lane, run
from tests.fsm_baseline.states.test_lane_change_states import blockade_at

LENGTH_M = 4.8


@pytest.fixture(scope="module")
def graph() -> RoadGraph:
    return RoadGraph.from_files(SAMPLE_RNDF, SAMPLE_MDF)


def station_of(graph: RoadGraph, lane: tuple[int, int], wp: str) -> float:
    line = graph.lane_polyline(lane)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    n = graph.node(wp)
    return float(s[int(np.argmin(np.hypot(line[:, 0] - n.x_m, line[:, 1] - n.y_m)))])


def waiting_at(graph: RoadGraph, wp: str, object_id: int) -> TrackedObject:
    """A vehicle standing with its front bumper 0.5 m before the stop line at ``wp``."""
    n = graph.node(wp)
    back = 0.5 * LENGTH_M + 0.5
    return TrackedObject(object_id, Pose2D(n.x_m - back * math.cos(n.heading_rad),
                                           n.y_m - back * math.sin(n.heading_rad), n.heading_rad), 0.0)


def released(obj: TrackedObject, t_release_s: float, t_s: float, speed_mps: float = 5.0) -> TrackedObject | None:
    """The vehicle drives straight across from ``t_release_s``; gone once 40 m away."""
    if t_s < t_release_s:
        return obj
    d = speed_mps * (t_s - t_release_s)
    if d > 40.0:
        return None
    yaw = obj.pose.yaw_rad
    return TrackedObject(obj.object_id, Pose2D(obj.pose.x_m + d * math.cos(yaw), obj.pose.y_m + d * math.sin(yaw), yaw),
                         speed_mps)


def start_pose(graph: RoadGraph) -> Pose2D:
    return pose_on_lane(graph, (4, 1), station_of(graph, (4, 1), "4.1.4") - 45.0)


MISSION = Mission(checkpoints=(2,))  # checkpoint 2 is 4.1.6: straight on through the 4-way stop


def front_to_line_m(graph: RoadGraph, r: Run, index: int) -> float:
    n = graph.node("4.1.4")
    c, s = math.cos(n.heading_rad), math.sin(n.heading_rad)
    x, y = r.x_m[index], r.y_m[index]
    centre_along = (x - n.x_m) * c + (y - n.y_m) * s
    return -(centre_along + 0.5 * LENGTH_M)


def test_ego_waits_for_three_earlier_arrivals(graph: RoadGraph) -> None:
    others = [waiting_at(graph, "4.2.4", 1), waiting_at(graph, "13.1.7", 2), waiting_at(graph, "13.2.2", 3)]
    release = {1: 16.0, 2: 22.0, 3: 28.0}

    def world(t: float) -> tuple[Sequence[TrackedObject], Sequence[StaticObstacle], OperatorSignal | None]:
        objs = [released(o, release[o.object_id], t) for o in others]
        return [o for o in objs if o is not None], (), None

    r = run(graph, MISSION, start_pose(graph), world, duration_s=70.0)
    seq = r.sequence()
    assert seq[:4] == ["IntersectionApproach", "IntersectionStop", "IntersectionWait", "IntersectionDriveInside"]
    assert seq[-1] == "Goal"
    assert r.planner is not None
    assert any("precedence: waiting for [1, 2, 3]" in line for line in r.planner.context.log)
    departure = r.first_time_in("IntersectionDriveInside")
    assert departure > release[3]  # it let all three go first
    assert departure < release[3] + 12.0  # and did not wait for nothing afterwards


def test_stops_within_one_metre_and_goes_quickly_when_clear(graph: RoadGraph) -> None:
    r = run(graph, MISSION, start_pose(graph), duration_s=60.0)
    wait = [i for i, s in enumerate(r.leaf) if s == "IntersectionWait"]
    assert wait, r.sequence()
    gap = front_to_line_m(graph, r, wait[0])
    assert -1.0 <= gap <= 1.0  # DARPA: stop within 1 m of the stop line
    stopped_at = next(t for t, v, s in zip(r.t_s, r.speed_mps, r.leaf, strict=True)
                      if s in ("IntersectionStop", "IntersectionWait") and abs(v) < 0.15)
    assert r.first_time_in("IntersectionDriveInside") - stopped_at < 10.0  # DARPA: < 10 s at a clear intersection
    assert r.leaf[-1] == "Goal"


def test_later_arrival_does_not_delay_the_ego(graph: RoadGraph) -> None:
    late = waiting_at(graph, "13.1.7", 5)
    arrive_s = 12.0  # after the ego has stopped (it stops about 9-11 s in)

    def world(t: float) -> tuple[Sequence[TrackedObject], Sequence[StaticObstacle], OperatorSignal | None]:
        return ([late] if t >= arrive_s else []), (), None

    clear = run(graph, MISSION, start_pose(graph), duration_s=60.0)
    r = run(graph, MISSION, start_pose(graph), world, duration_s=60.0)
    stop_s = r.first_time_in("IntersectionWait")
    assert stop_s < arrive_s
    assert r.first_time_in("IntersectionDriveInside") == pytest.approx(clear.first_time_in("IntersectionDriveInside"),
                                                                      abs=0.31)


def test_crossing_traffic_holds_the_ego_at_the_line(graph: RoadGraph) -> None:
    """A vehicle crossing the intersection from the left (past its stop line) when the ego has
    stopped: the moving traffic check waits for it to clear."""
    n = graph.node("13.2.2")

    def world(t: float) -> tuple[Sequence[TrackedObject], Sequence[StaticObstacle], OperatorSignal | None]:
        if t < 11.0:
            return [], (), None
        d = 4.0 * (t - 11.0) + 1.0
        yaw = n.heading_rad
        obj = TrackedObject(8, Pose2D(n.x_m + d * math.cos(yaw), n.y_m + d * math.sin(yaw), yaw), 4.0)
        return ([obj] if d < 45.0 else []), (), None

    clear = run(graph, MISSION, start_pose(graph), duration_s=60.0)
    r = run(graph, MISSION, start_pose(graph), world, duration_s=60.0)
    assert r.first_time_in("IntersectionDriveInside") > clear.first_time_in("IntersectionDriveInside") + 1.0
    assert r.leaf[-1] == "Goal"


def _blocked_before_the_intersection(graph: RoadGraph, duration_s: float, stop_when: Callable[[Run], bool]
                                     ) -> tuple[Run, StaticObstacle]:
    """Lane 3.1 ends at an intersection; a blockade 20 m before its end; the ego starts 90 m before it."""
    length = lane_length(graph, (3, 1))
    block = blockade_at(graph, (3, 1), length - 20.0)
    first_checkpoint = next(iter(graph.checkpoint_node))
    r = run(graph, Mission((first_checkpoint,)), pose_on_lane(graph, (3, 1), length - 90.0),
            lambda t: ([], [block], None), duration_s=duration_s, stop_when=stop_when)
    return r, block


def _closest_to_m(r: Run, block: StaticObstacle) -> float:
    centre = np.mean(block.polygon_m, axis=0)
    return min(math.dist((x, y), centre) for x, y in zip(r.x_m, r.y_m, strict=True))


def test_a_blockade_before_the_intersection_entry_is_a_blocked_lane_not_a_queue(graph: RoadGraph) -> None:
    """The ego stops short of the blockade (never drives into a static obstacle) and treats it as a
    blocked lane (LaneChange), not a queue."""
    r, block = _blocked_before_the_intersection(
        graph, 30.0, lambda run_: run_.leaf[-1] not in ("DriveOnLane", "IntersectionApproach"))
    seq = r.sequence()
    assert "IntersectionApproach" in seq and "LaneChangePrepare" in seq[seq.index("IntersectionApproach"):]
    assert _closest_to_m(r, block) > 8.0


def test_a_blockade_that_leaves_no_lane_to_pass_on_is_a_u_turn_onto_the_new_route(graph: RoadGraph) -> None:
    """No room to pass before the entry, so Replan reroutes from the oncoming lane 3.2 and
    GetBackOnTrack turns the car there with the K-turn planner."""
    r, block = _blocked_before_the_intersection(
        graph, 90.0, lambda run_: "GetBackOnTrack" in run_.leaf and run_.leaf[-1] == "DriveOnLane")
    seq = r.sequence()
    assert "GetBackOnTrack" in seq and seq[-1] == "DriveOnLane", seq
    assert "GlobalRecover" not in seq
    # DARPA: it stopped behind the blockade before rerouting (a reroute while still braking leaves the
    # car wherever it stops, e.g. on a curve between the lanes, where no U-turn can be planned)
    i = r.t_s.index(r.entered_at("Reroute"))
    assert abs(r.speed_mps[i]) < 0.2
    assert 5.0 <= math.dist((r.x_m[i], r.y_m[i]), np.mean(block.polygon_m, axis=0)) - 2.5 <= 11.0
    x, y = r.x_m[-1], r.y_m[-1]
    line32 = graph.lane_polyline((3, 2))
    assert project_on_polyline(line32, x, y)[0] < 1.0  # on the oncoming lane 3.2, turned
    assert _closest_to_m(r, block) > 5.0
