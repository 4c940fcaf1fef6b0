"""Zone states in closed loop on the DARPA sample RNDF's zone 14 and the NQE zones (paper §IV-E).

Forward into the spot with the front bumper at its checkpoint, 5 s parked, out in reverse, to
the exit and on along the outbound lane; a spot the planner cannot reach is skipped. Two spots in
a row are both parked in; in the NQE zones 42 and 44 the exit lies some 22 m beyond the perimeter
(the connector to the outbound lane), and every entry, spot and exit of every zone plans.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point

from annieway_gym.routing import MissionPlanner
from annieway_gym.types import EgoState, Gear, Mission, Pose2D, StaticObstacle
from annieway_gym.vehicle_model import KinematicBicycle
from annieway_gym.world.road_graph import EdgeKind, NodeKind, RoadGraph
from fsm_baseline.params import PlannerParams
from fsm_baseline.planning.footprint import footprint_polygon
from fsm_baseline.planning.zone_planner import ZonePlan, ZonePlanner
from fsm_baseline.states.free_space import PathFollower
from fsm_baseline.states.zone import Zone, zone_planner_params, zone_problem
from tests.conftest import NQE_RNDF, SAMPLE_MDF, SAMPLE_RNDF
from tests.fsm_baseline.planner_loop import lane_length, pose_on_lane
from tests.fsm_baseline.states.free_space_loop import Scene, Trace, drive, front_xy

ZONE_STATES = ("ZoneApproach", "ZoneEntering", "ZoneParking", "ZoneParked", "ZoneDriveToExit", "ZoneRecover")


@pytest.fixture(scope="module")
def graph() -> RoadGraph:
    return RoadGraph.from_files(SAMPLE_RNDF, SAMPLE_MDF)


def zone_run(graph: RoadGraph, checkpoints: tuple[int, ...], scene: Scene | None = None,
             params: PlannerParams | None = None, duration_s: float = 150.0) -> Trace:
    """From 40 m before the entry 12.1.2 -> 14.0.2, until normal driving resumes after the zone."""
    start = pose_on_lane(graph, (12, 1), lane_length(graph, (12, 1)) - 40.0)

    def left_zone(tr: Trace) -> bool:
        return tr.leaf[-1] == "DriveOnLane" and "ZoneDriveToExit" in tr.leaf[-30:-1]

    return drive(graph, Mission(checkpoints), start, scene, duration_s, params, stop_when=left_zone)


def zone_sequence(tr: Trace) -> list[str]:
    return [s for s in tr.sequence() if s in ZONE_STATES or s.startswith("Drive")]


def check_parked(graph: RoadGraph, tr: Trace, spot: str) -> None:
    """Front bumper at the spot's checkpoint, heading along the spot (DARPA: forward in, centred)."""
    i = tr.indices("ZoneParked")[0]
    pose = tr.pose[i]
    wp1, wp2 = graph.node(f"{spot}.1"), graph.node(f"{spot}.2")
    fx, fy = front_xy(pose)
    spot_heading = math.atan2(wp2.y_m - wp1.y_m, wp2.x_m - wp1.x_m)
    assert math.hypot(fx - wp2.x_m, fy - wp2.y_m) < 0.5
    assert abs(math.remainder(pose.yaw_rad - spot_heading, 2 * math.pi)) < math.radians(5.0)


def test_parks_forward_waits_reverses_out_and_exits(graph: RoadGraph) -> None:
    tr = zone_run(graph, (14, 5))
    # 12.1.2 is a stop point just before the zone entry: DriveStop first
    assert zone_sequence(tr)[:9] == ["DriveStop", "DriveOnLane", "ZoneApproach", "ZoneEntering", "ZoneParking",
                                     "ZoneParked", "ZoneDriveToExit", "DriveStart", "DriveOnLane"]
    check_parked(graph, tr, "14.3")
    assert 4.9 <= tr.time_in("ZoneParked") <= 5.5
    park = tr.indices("ZoneParking")
    assert all(g is Gear.DRIVE for g in tr.gear[park[0]:park[-1] + 1])  # forward in
    out = tr.indices("ZoneDriveToExit")
    assert tr.gear[out[0] + 5:out[0] + 40].count(Gear.REVERSE) > 20  # reverse out
    assert tr.gear[out[-1]] is Gear.DRIVE
    assert tr.planner is not None
    reached = dict((label, err) for label, err, _ in tr.planner.context.extras["zone_reached"])  # type: ignore[attr-defined]
    assert reached["14.3.2"] < 0.5 and reached["exit 14.0.5"] < 1.5
    assert tr.planner.context.next_checkpoint >= 1  # the spot's checkpoint is done


@pytest.mark.slow
@pytest.mark.parametrize("checkpoint,spot", [(12, "14.1"), (13, "14.2"), (15, "14.4"), (16, "14.5"), (17, "14.6")])
def test_every_spot_of_zone_14(graph: RoadGraph, checkpoint: int, spot: str) -> None:
    tr = zone_run(graph, (checkpoint, 5))
    assert "ZoneParked" in tr.leaf and "ZoneRecover" not in tr.leaf
    check_parked(graph, tr, spot)
    assert tr.leaf[-1] == "DriveOnLane"


def test_blocked_spot_is_skipped_and_the_zone_left(graph: RoadGraph) -> None:
    """A car-sized obstacle stands in spot 14.3: no path, ZoneRecover skips the checkpoint, on to the exit."""
    wp2 = graph.node("14.3.2")
    block = StaticObstacle(1, ((wp2.x_m - 1.2, wp2.y_m - 0.2), (wp2.x_m + 1.2, wp2.y_m - 0.2),
                               (wp2.x_m + 1.2, wp2.y_m + 4.0), (wp2.x_m - 1.2, wp2.y_m + 4.0)))
    params = PlannerParams(zone_progress_timeout_s=6.0)
    tr = zone_run(graph, (14, 5), Scene(obstacles=(block,)), params)
    seq = zone_sequence(tr)
    assert seq[:7] == ["DriveStop", "DriveOnLane", "ZoneApproach", "ZoneEntering", "ZoneRecover", "ZoneEntering",
                       "ZoneDriveToExit"], seq
    assert "ZoneParked" not in seq and tr.leaf[-1] == "DriveOnLane"
    assert tr.planner is not None and tr.planner.context.extras["skipped_checkpoints"] == ["14.3.2"]


@pytest.mark.parametrize("checkpoints,labels,vias", [
    ((14, 5), ["14.3.2", "exit 14.0.5"], [False, True]),
    ((14, 16, 5), ["14.3.2", "14.5.2", "exit 14.0.5"], [False, True, True]),
])
def test_zone_targets_follow_the_route(graph: RoadGraph, checkpoints: tuple[int, ...], labels: list[str],
                                       vias: list[bool]) -> None:
    """The targets are the route's spots in order, then the exit; after a spot the car first backs out."""
    start = pose_on_lane(graph, (12, 1), lane_length(graph, (12, 1)) - 20.0)
    tr = drive(graph, Mission(checkpoints), start, duration_s=30.0, stop_when=lambda t: t.leaf[-1] == "ZoneApproach")
    assert tr.planner is not None and tr.leaf[-1] == "ZoneApproach"
    zone = tr.planner.machine.state(Zone)
    assert [t.label for t in zone.targets] == labels
    assert [t.via is not None for t in zone.targets] == vias
    assert [t.is_spot for t in zone.targets] == [True] * (len(labels) - 1) + [False]


def test_two_spots_in_a_row(graph: RoadGraph) -> None:
    """14.3 then 14.5: out of 14.3 in reverse, into 14.5 (not skipped), out in reverse, to the exit.

    Tracking the S-curve from 14.3 to 14.5 leaves the car some 2 m beside the end of the forward
    segment; the state plans again from there instead of holding until the planner is stuck.
    """
    tr = zone_run(graph, (14, 16, 5), duration_s=200.0)
    seq = zone_sequence(tr)
    assert seq[:11] == ["DriveStop", "DriveOnLane", "ZoneApproach", "ZoneEntering", "ZoneParking", "ZoneParked",
                        "ZoneParking", "ZoneParked", "ZoneDriveToExit", "DriveStart", "DriveOnLane"], seq
    assert "ZoneRecover" not in seq
    assert tr.planner is not None and "skipped_checkpoints" not in tr.planner.context.extras
    check_parked(graph, tr, "14.3")
    arrivals = [i for i in tr.indices("ZoneParked") if tr.leaf[i - 1] == "ZoneParking"]
    assert len(arrivals) == 2
    second = arrivals[1]
    wp1, wp2 = graph.node("14.5.1"), graph.node("14.5.2")
    # the planner's goal tolerance (0.5 m, 10 deg at the rear axle): the second approach is a short
    # reverse-forward correction whose last arc the steering follows with a lag, so the front
    # bumper ends further from the checkpoint than after a straight run in (the judge counts 1 m)
    fx, fy = front_xy(tr.pose[second])
    assert math.hypot(fx - wp2.x_m, fy - wp2.y_m) < 1.0
    spot_heading = math.atan2(wp2.y_m - wp1.y_m, wp2.x_m - wp1.x_m)
    assert abs(math.remainder(tr.pose[second].yaw_rad - spot_heading, 2 * math.pi)) < math.radians(10.0)
    reached = [label for label, _, _ in tr.planner.context.extras["zone_reached"]]  # type: ignore[attr-defined]
    assert reached == ["14.3.2", "14.5.2", "exit 14.0.5"]
    assert tr.planner.context.next_checkpoint >= 2  # both spot checkpoints are done


def test_follower_reports_standing_off_a_segment_end() -> None:
    """A car stopped 2 m beside the end of its path has nothing left to follow: ``off_end``, not finished."""
    poses = np.column_stack([np.linspace(0.0, 10.0, 101), np.zeros(101), np.zeros(101)])
    plan = ZonePlan(True, "found", poses, np.ones(101))
    params = PlannerParams()
    follower = PathFollower(plan, zone_planner_params(params, _ego()).speed, params.free_space_ref_from_rear_axle_m,
                            params.free_space_segment_end_m)
    beside = Pose2D(9.8, 2.0, 0.0)
    car = KinematicBicycle(pose=beside).ego_state()
    follower.step(car, beside, 0.0)
    assert follower.off_end and not follower.finished
    on_it = Pose2D(10.0, 0.1, 0.0)
    follower.step(KinematicBicycle(pose=on_it).ego_state(), on_it, 0.1)
    assert follower.finished and not follower.off_end


# -- NQE zones -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def nqe() -> RoadGraph:
    return RoadGraph.from_files(NQE_RNDF)


def nqe_zone_run(graph: RoadGraph, lane: tuple[int, int], checkpoints: tuple[int, ...],
                 duration_s: float = 200.0) -> Trace:
    """From the start of ``lane`` until normal driving resumes after the zone."""
    def left_zone(tr: Trace) -> bool:
        return tr.leaf[-1] == "DriveOnLane" and "ZoneDriveToExit" in tr.leaf[-30:-1]

    return drive(graph, Mission(checkpoints), pose_on_lane(graph, lane, 0.0), None, duration_s, stop_when=left_zone)


def check_left_zone(graph: RoadGraph, tr: Trace, exit_label: str, lane: tuple[int, int]) -> None:
    """The exit was reached and normal driving goes on, on the outbound lane."""
    assert tr.planner is not None
    assert "ZoneRecover" not in tr.leaf and "GlobalRecover" not in tr.leaf
    reached = dict((label, err) for label, err, _ in tr.planner.context.extras["zone_reached"])  # type: ignore[attr-defined]
    assert reached[exit_label] < 1.5
    assert tr.leaf[-1] == "DriveOnLane"
    line = graph.lane_polyline(lane)
    pose = tr.pose[-1]
    assert float(np.min(np.hypot(line[:, 0] - pose.x_m, line[:, 1] - pose.y_m))) < 10.0


def test_nqe_zone_44_parks_then_drives_out_over_the_long_exit_connector(nqe: RoadGraph) -> None:
    """NQE area B1: 17.1.2 -> spot 44.2 -> exit 44.0.6 -> 16.1.2 (the exit is 22 m before lane 16.1)."""
    tr = nqe_zone_run(nqe, (17, 1), (22, 42, 21))
    seq = zone_sequence(tr)
    assert seq[-6:] == ["ZoneEntering", "ZoneParking", "ZoneParked", "ZoneDriveToExit", "DriveStart",
                        "DriveOnLane"], seq
    check_parked(nqe, tr, "44.2")
    out = tr.indices("ZoneDriveToExit")
    assert tr.gear[out[0] + 5:out[0] + 40].count(Gear.REVERSE) > 20  # reverse out
    check_left_zone(nqe, tr, "exit 44.0.6", (16, 1))


@pytest.mark.slow
@pytest.mark.parametrize("checkpoint,spot", [(41, "44.1"), (43, "44.3"), (44, "44.4"), (45, "44.5")])
def test_every_spot_of_nqe_zone_44(nqe: RoadGraph, checkpoint: int, spot: str) -> None:
    tr = nqe_zone_run(nqe, (17, 1), (22, checkpoint, 21))
    assert "ZoneParked" in tr.leaf
    check_parked(nqe, tr, spot)
    check_left_zone(nqe, tr, "exit 44.0.6", (16, 1))


@pytest.mark.slow
def test_nqe_zone_42_through_to_the_exit(nqe: RoadGraph) -> None:
    """NQE area B1: 14.1.2 -> zone 42 (no spots, 22 m connectors either side) -> 15.1.2."""
    tr = nqe_zone_run(nqe, (14, 1), (19, 20))
    assert zone_sequence(tr)[-5:] == ["ZoneApproach", "ZoneEntering", "ZoneDriveToExit", "DriveStart", "DriveOnLane"]
    check_left_zone(nqe, tr, "exit 42.0.13", (15, 1))


def _ego() -> EgoState:
    return KinematicBicycle(pose=Pose2D(0.0, 0.0, 0.0)).ego_state()


def _zone_routes(graph: RoadGraph, zone_id: int) -> list[tuple[str, list[int]]]:
    """Routes through a zone: every entry connector to every exit connector, directly and via each spot."""
    router = MissionPlanner(graph)

    def connector(e: int, inbound: bool) -> bool:
        edge = graph.edges[e]
        src, dst = graph.nodes[edge.src], graph.nodes[edge.dst]
        inside, outside = (dst, src) if inbound else (src, dst)
        return edge.kind is EdgeKind.ZONE and outside.kind is NodeKind.LANE and inside.kind is not NodeKind.LANE \
            and inside.waypoint_id[0] == zone_id

    entries = [e for e in range(len(graph.edges)) if connector(e, True)]
    exits = [e for e in range(len(graph.edges)) if connector(e, False)]
    zone = graph.zones[zone_id]
    out: list[tuple[str, list[int]]] = []
    for e_in in entries:
        for e_out in exits:
            for spot in [None, *sorted(zone.spots)]:
                stops = ([zone.spots[spot][1]] if spot is not None else []) + [graph.edges[e_out].src]
                edges, u = [e_in], graph.edges[e_in].dst
                for node in stops:
                    found = router.shortest_path(u, node)
                    assert found is not None
                    edges += found[1]
                    u = node
                lane = next(e for e in graph.out_edges[graph.edges[e_out].dst] if graph.edges[e].kind is EdgeKind.LANE)
                port_in, port_out = graph.nodes[graph.edges[e_in].dst], graph.nodes[graph.edges[e_out].src]
                label = f"{port_in.name} -> {spot} -> {port_out.name}"
                out.append((label, [*edges, e_out, lane]))
    return out


@pytest.mark.parametrize("rndf,zone_id", [(SAMPLE_RNDF, 14), (NQE_RNDF, 42), (NQE_RNDF, 44),
                                          pytest.param(NQE_RNDF, 43, marks=pytest.mark.slow)])  # 20 entries
def test_every_entry_spot_and_exit_plans(rndf: Path, zone_id: int) -> None:
    """As the states give the goals: from the stop just inside the entry to the spot, back out of
    it, on to the exit on the outbound lane; every exit goal lies inside the drivable area."""
    graph = RoadGraph.from_files(rndf)
    params = PlannerParams()
    zparams = zone_planner_params(params, _ego())
    vehicle = zparams.vehicle
    failures = []
    for label, route in _zone_routes(graph, zone_id):
        problem = zone_problem(graph, route, 0, [], params, vehicle)
        exit_goal = problem.targets[-1].goal.pose
        assert problem.drivable.contains(footprint_polygon((exit_goal.x_m, exit_goal.y_m, exit_goal.yaw_rad), vehicle))
        assert problem.drivable.contains(Point(graph.nodes[graph.edges[route[-1]].src].xy))
        planner = ZonePlanner(problem.drivable, problem.zone_map.obstacles, zparams)
        a, b = graph.nodes[graph.edges[route[0]].src], graph.nodes[graph.edges[route[0]].dst]
        h = math.atan2(b.y_m - a.y_m, b.x_m - a.x_m)
        inset = params.zone_entry_inset_m - vehicle.rear_axle_to_front_m  # where ZoneApproach stops
        pose = Pose2D(b.x_m + inset * math.cos(h), b.y_m + inset * math.sin(h), h)
        for target in problem.targets:
            goals = [target.goal] if target.via is None else [target.via, replace(target.goal, start_direction=None)]
            for goal in goals:
                plan = planner.plan(pose, goal)
                if not plan.found:
                    failures.append(f"{label}: {goal.label or target.label}: {plan.reason}")
                pose = goal.pose
    assert not failures, failures
