"""Route tracking on NQE area A, whose mission drives the same loop again and again: the tracker
must not jump to a later visit of the lane the car is on."""

from __future__ import annotations

import itertools
import math

import pytest

from annieway_gym import DARPA_DIR
from annieway_gym.routing import MissionPlanner, Route
from annieway_gym.types import Pose2D
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.scene.route_tracker import RouteTracker


@pytest.fixture(scope="module")
def area_a() -> tuple[RoadGraph, Route]:
    graph = RoadGraph.from_files(DARPA_DIR / "nqe_rndf_2007-10-15.txt", DARPA_DIR / "nqe_area_a_mdf.txt")
    mission = read_mdf(DARPA_DIR / "nqe_area_a_mdf.txt", graph.rndf).to_mission()
    return graph, MissionPlanner(graph).plan(mission)


def _loop(route: Route) -> tuple[int, int]:
    """The first route edge that the route drives again within the tracker's search window."""
    edges = route.edges
    return next((i, j) for i in range(len(edges)) for j in range(i + 2, min(i + 12, len(edges)))
                if edges[j] == edges[i])


def test_standing_at_the_end_of_a_lane_that_the_route_revisits(area_a: tuple[RoadGraph, Route]) -> None:
    graph, route = area_a
    i, j = _loop(route)
    line = graph.edges[route.edges[i]].polyline
    (x0, y0), (x1, y1) = line[-2], line[-1]
    pose = Pose2D(float(x1), float(y1), math.atan2(y1 - y0, x1 - x0))  # at the lane's end (a stop line, a queue)
    tracker = RouteTracker(graph, route)
    tracker.continue_from(i)
    for _ in range(5):  # standing there for several cycles
        progress = tracker.locate(pose)
        assert progress.route_index in (i, i + 1), f"jumped to the later visit {progress.route_index} (loop {i}->{j})"


def test_driving_the_loop_reaches_the_later_visit(area_a: tuple[RoadGraph, Route]) -> None:
    graph, route = area_a
    i, j = _loop(route)
    tracker = RouteTracker(graph, route)
    tracker.continue_from(i)
    for k in range(i, j + 1):  # the car drives every edge of the loop, a few metres at a time
        line = graph.edges[route.edges[k]].polyline
        for a, b in itertools.pairwise(line):
            pose = Pose2D(float((a[0] + b[0]) / 2), float((a[1] + b[1]) / 2), math.atan2(b[1] - a[1], b[0] - a[0]))
            tracker.locate(pose)
    assert tracker.index == j
