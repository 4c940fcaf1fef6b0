"""Zone states in closed loop on the DARPA sample RNDF's zone 14 (paper §IV-E).

Forward into the spot with the front bumper at its checkpoint, 5 s parked, out in reverse, to
the exit and on along the outbound lane; a spot the planner cannot reach is skipped.
"""

from __future__ import annotations

import math

import pytest

from annieway_gym.types import Gear, Mission, StaticObstacle
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.params import PlannerParams
from fsm_baseline.states.zone import Zone
from tests.conftest import SAMPLE_MDF, SAMPLE_RNDF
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
