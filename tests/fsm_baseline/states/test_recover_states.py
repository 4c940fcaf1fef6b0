"""DriveKTurn, DriveRecover, GetBackOnTrack, GlobalRecover in closed loop on the DARPA sample map.

Each scene states its situation as data (a mission, a start pose, a stall, a displacement) and
the state sequence the paper prescribes for it (§IV-A, §IV-B3, §IV-B5, §IV-C).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import Gear, Mission, Pose2D
from annieway_gym.world.geometry import project_on_polyline, wrap_angle
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.params import PlannerParams
from tests.conftest import SAMPLE_MDF, SAMPLE_RNDF
from tests.fsm_baseline.planner_loop import lane_length, pose_on_lane
from tests.fsm_baseline.states.free_space_loop import Scene, drive


@pytest.fixture(scope="module")
def graph() -> RoadGraph:
    return RoadGraph.from_files(SAMPLE_RNDF, SAMPLE_MDF)


def lane_fit(graph: RoadGraph, lane: tuple[int, int], pose: Pose2D) -> tuple[float, float]:
    """(distance from the lane's centre line, heading error against it) of a pose."""
    dist, _, heading, _ = project_on_polyline(graph.lane_polyline(lane), pose.x_m, pose.y_m)
    return dist, abs(wrap_angle(pose.yaw_rad - heading))


def collapse(seq: list[str], keep: tuple[str, ...]) -> list[str]:
    out: list[str] = []
    for s in seq:
        if s in keep and (not out or out[-1] != s):
            out.append(s)
    return out


def test_kturn_from_the_mission_ends_on_the_oncoming_lane(graph: RoadGraph) -> None:
    """Exit 4.2.7 -> 4.1.1 is a U-turn: approach, stop, K-turn onto lane 4.1, drive on to checkpoint 1."""
    start = pose_on_lane(graph, (4, 2), lane_length(graph, (4, 2)) - 45.0)
    tr = drive(graph, Mission((1,)), start, duration_s=90.0)
    assert collapse(tr.sequence(), ("DriveOnLane", "DriveKTurn", "Goal")) == ["DriveOnLane", "DriveKTurn",
                                                                              "DriveOnLane", "Goal"]
    k = tr.indices("DriveKTurn")
    end = tr.pose[k[-1] + 1]
    dist, yaw_err = lane_fit(graph, (4, 1), end)
    assert dist < 1.0 and yaw_err < math.radians(10.0), (dist, math.degrees(yaw_err))
    before, _ = lane_fit(graph, (4, 2), tr.pose[k[0]])
    assert before < 0.5
    assert abs(wrap_angle(end.yaw_rad - tr.pose[k[0]].yaw_rad)) > math.radians(170.0)  # heading the other way
    assert Gear.REVERSE in tr.gear[k[0]:k[-1]]
    assert 2 <= tr.gear_changes(k[0], k[-1] + 1) <= 8


def stall_once(until_state: str, after_s: float = 3.0) -> Scene:
    """The wheels stop turning after ``after_s`` until ``until_state`` is first entered."""
    released = {"done": False}

    def stalled(t: float, leaf: str) -> bool:
        if leaf == until_state:
            released["done"] = True
        return t > after_s and not released["done"]

    return Scene(stalled=stalled)


def test_stall_on_a_clear_lane_leads_to_drive_recover_and_on(graph: RoadGraph) -> None:
    params = PlannerParams(drive_progress_timeout_s=4.0)
    tr = drive(graph, Mission((4,)), pose_on_lane(graph, (3, 1), 480.0), stall_once("DriveRecover"), 60.0, params)
    seq = tr.sequence()
    assert collapse(seq, ("DriveOnLane", "DriveRecover", "Goal"))[:3] == ["DriveOnLane", "DriveRecover",
                                                                          "DriveOnLane"]
    assert seq[-1] == "Goal"
    i = tr.indices("DriveRecover")
    moved = math.hypot(tr.pose[i[-1]].x_m - tr.pose[i[0]].x_m, tr.pose[i[-1]].y_m - tr.pose[i[0]].y_m)
    assert moved >= params.recover_distance_m - 2.0  # free navigation a distance further along the mission
    assert tr.planner is not None and tr.planner.context.recover_failures == 0


def test_placed_off_the_route_gets_back_on_track(graph: RoadGraph) -> None:
    """Moved 9 m sideways off lane 3.1 while driving: Replan, Reroute, GetBackOnTrack, Drive."""
    moved = {"done": False}

    def move_to(t: float, leaf: str, pose: Pose2D) -> Pose2D | None:
        if t >= 6.0 and not moved["done"]:
            moved["done"] = True
            n = (-math.sin(pose.yaw_rad), math.cos(pose.yaw_rad))
            return Pose2D(pose.x_m - 9.0 * n[0], pose.y_m - 9.0 * n[1], pose.yaw_rad + 0.3)
        return None

    tr = drive(graph, Mission((4,)), pose_on_lane(graph, (3, 1), 480.0), Scene(move_to=move_to), 80.0)
    seq = tr.sequence()
    assert collapse(seq, ("DriveOnLane", "Reroute", "GetBackOnTrack", "Goal")) == [
        "DriveOnLane", "Reroute", "GetBackOnTrack", "DriveOnLane", "Goal"], seq
    g = tr.indices("GetBackOnTrack")
    assert tr.planner is not None
    back = tr.pose[g[-1] + 1]
    route = tr.planner.context.route
    assert route is not None
    route_xy = np.vstack([graph.edges[e].polyline for e in route.edges])
    dist, _, _, _ = project_on_polyline(route_xy, back.x_m, back.y_m)
    assert dist < 1.5  # the follower hands over abreast of the reentry point


def test_repeated_recovery_failures_escalate_to_global_recover(graph: RoadGraph) -> None:
    """Stuck until the global recovery: DriveRecover fails (no progress) until the attempts are used up,
    then GlobalRecover drives to the next checkpoint and normal driving resumes."""
    params = PlannerParams(drive_progress_timeout_s=3.0, free_space_progress_timeout_s=3.0, free_space_attempts=1,
                           recover_attempts=1)
    tr = drive(graph, Mission((4,)), pose_on_lane(graph, (3, 1), 480.0), stall_once("GlobalRecover", 2.0), 90.0,
               params)
    seq = tr.sequence()
    assert collapse(seq, ("DriveOnLane", "DriveRecover", "GlobalRecover")) == [
        "DriveOnLane", "DriveRecover", "DriveOnLane", "DriveRecover", "GlobalRecover"], seq
    assert seq[-1] == "Goal"
    node = graph.nodes[graph.checkpoint_node[4]]  # 93 m ahead: two legs of free navigation
    g = tr.indices("GlobalRecover")
    end = tr.pose[g[-1] + 1]
    assert math.hypot(end.x_m - node.x_m, end.y_m - node.y_m) <= 3.0
    assert tr.planner is not None and "global recovery reached checkpoint 1" in " ".join(tr.planner.context.log)
