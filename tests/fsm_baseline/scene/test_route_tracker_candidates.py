"""RouteTracker.locate projects only the route edges that may score best: it must give what
scoring every edge of the window with ``project_on_polyline`` gives, float for float."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym import DARPA_DIR
from annieway_gym.routing import MissionPlanner, Route
from annieway_gym.types import Maneuver, Pose2D
from annieway_gym.world.geometry import project_on_polyline, wrap_angle
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from fsm_baseline.scene.route_tracker import (
    JUMP_COST_PER_M,
    JUMP_SLACK_M,
    EventKind,
    RouteEvent,
    RouteProgress,
    RouteTracker,
    _boxes,
)


@pytest.fixture(scope="module")
def area_c() -> tuple[RoadGraph, Route]:
    graph = RoadGraph.from_files(DARPA_DIR / "nqe_rndf_2007-10-15.txt", DARPA_DIR / "nqe_area_c_mdf.txt")
    mission = read_mdf(DARPA_DIR / "nqe_area_c_mdf.txt", graph.rndf).to_mission()
    return graph, MissionPlanner(graph).plan(mission)


def _locate_every_edge(tracker: RouteTracker, pose: Pose2D, global_search: bool) -> RouteProgress:
    """``locate`` with every edge of the window projected on its own (the form it replaces)."""
    edges = tracker.route.edges
    lo = 0 if global_search else max(tracker.index - tracker.window_back, 0)
    hi = len(edges) if global_search else min(tracker.index + tracker.window_ahead, len(edges))
    best = None
    for i in range(lo, hi):
        dist, station, heading, _ = project_on_polyline(tracker.graph.edges[edges[i]].polyline, pose.x_m, pose.y_m)
        err = abs(wrap_angle(pose.yaw_rad - heading))
        skip = float(tracker._cum[i]) + station - tracker._travelled_m - JUMP_SLACK_M
        score = dist + 2.0 * err + (0.2 if i < tracker.index else 0.0) + 0.01 * (i - tracker.index) \
            + (JUMP_COST_PER_M * skip if skip > 0.0 else 0.0)
        if best is None or score < best[0]:
            best = (score, i, station, dist, heading)
    assert best is not None
    _, i, station, dist, heading = best
    if station >= tracker.graph.edges[edges[i]].length_m - 1e-3 and i + 1 < len(edges):
        i, station = i + 1, 0.0
    tracker.index = i
    tracker._travelled_m = float(tracker._cum[i] + station)
    return RouteProgress(i, station, dist, wrap_angle(pose.yaw_rad - heading), tracker._travelled_m)


def _bits(p: RouteProgress) -> tuple[object, ...]:
    return (p.route_index, p.station_m.hex(), p.distance_m.hex(), p.heading_error_rad.hex(), p.travelled_m.hex())


@pytest.mark.parametrize("seed", range(3))
def test_locate_equals_projecting_every_edge(area_c: tuple[RoadGraph, Route], seed: int) -> None:
    graph, route = area_c
    rng = np.random.default_rng(seed)
    ours, ref = RouteTracker(graph, route), RouteTracker(graph, route)
    for _ in range(400):
        i = int(rng.integers(0, len(route.edges)))
        line = graph.edges[route.edges[i]].polyline
        k = int(rng.integers(0, len(line)))
        spread = float(rng.choice([0.0, 0.5, 3.0, 30.0]))  # on a vertex (ties between edges), near, far
        x, y = (line[k] + rng.normal(0.0, spread, 2)).tolist() if spread else line[k].tolist()
        pose = Pose2D(x, y, float(rng.uniform(-math.pi, math.pi)))
        start = int(rng.integers(max(i - 6, 0), i + 1))
        for tracker in (ours, ref):
            tracker.continue_from(start)
        global_search = bool(rng.random() < 0.05)
        assert _bits(ours.locate(pose, global_search)) == _bits(_locate_every_edge(ref, pose, global_search))
        assert (ours.index, ours._travelled_m) == (ref.index, ref._travelled_m)


def _events_afresh(tracker: RouteTracker, progress: RouteProgress, end_index: int,
                   front_offset_m: float) -> list[RouteEvent]:
    """The route-ahead events built from the route every time: what the kept form must give."""
    g, route = tracker.graph, tracker.route
    events: list[RouteEvent] = []
    dist = -progress.station_m - front_offset_m
    cp_positions = {p: k for k, p in enumerate(route.checkpoint_edge_index)}
    for i in range(progress.route_index, end_index):
        edge = g.edges[route.edges[i]]
        maneuver = route.maneuvers[i][1]
        start = dist
        dist += edge.length_m
        if edge.kind is EdgeKind.VIRTUAL or (edge.kind is EdgeKind.LANE and edge.src in tracker.entry_intersection):
            events.append(RouteEvent(EventKind.INTERSECTION, start, i, edge.src, maneuver))
        elif edge.kind is EdgeKind.LANE_CHANGE:
            events.append(RouteEvent(EventKind.LANE_CHANGE, start, i, edge.src, maneuver))
        elif edge.kind is EdgeKind.UTURN:
            events.append(RouteEvent(EventKind.UTURN, start, i, edge.src, maneuver))
        elif edge.kind is EdgeKind.ZONE and maneuver is Maneuver.ENTER_ZONE:
            events.append(RouteEvent(EventKind.ZONE, start, i, edge.src, maneuver))
        if g.nodes[edge.dst].is_stop and edge.kind in (EdgeKind.LANE, EdgeKind.LANE_CHANGE):
            events.append(RouteEvent(EventKind.STOP_LINE, dist, i, edge.dst, maneuver))
        if i in cp_positions:
            events.append(RouteEvent(EventKind.CHECKPOINT, dist, i, edge.dst, checkpoint_position=cp_positions[i]))
    if end_index >= len(route.edges) and route.edges:
        events.append(RouteEvent(EventKind.GOAL, dist, len(route.edges) - 1, g.edges[route.edges[-1]].dst))
    events.sort(key=lambda e: e.distance_m)
    return events


def test_kept_events_equal_events_built_afresh(area_c: tuple[RoadGraph, Route]) -> None:
    graph, route = area_c
    tracker = RouteTracker(graph, route)
    rng = np.random.default_rng(5)
    for _ in range(300):
        i = int(rng.integers(0, len(route.edges)))
        end = int(rng.integers(i + 1, min(i + 15, len(route.edges)) + 1))
        progress = RouteProgress(i, float(rng.uniform(0, graph.edges[route.edges[i]].length_m)), 0.0, 0.0, 0.0)
        front = float(rng.choice([0.0, 2.4]))
        got, ref = tracker._events(progress, end, front), _events_afresh(tracker, progress, end, front)
        assert [(e.kind, e.distance_m.hex(), e.route_index, e.node, e.maneuver, e.checkpoint_position) for e in got] \
            == [(e.kind, e.distance_m.hex(), e.route_index, e.node, e.maneuver, e.checkpoint_position) for e in ref]


@pytest.mark.parametrize("seed", range(3))
def test_boxes_of_all_edges_at_once_equal_each_edge_s(seed: int) -> None:
    rng = np.random.default_rng(seed)
    lines = [rng.normal(0, 50, (int(rng.integers(1, 40)), 2)) for _ in range(int(rng.integers(1, 30)))]
    expected = [(*line.min(axis=0).tolist(), *line.max(axis=0).tolist()) for line in lines]
    assert _boxes(lines) == expected
    with_empty = [*lines, np.zeros((0, 2))]
    assert _boxes(with_empty) == [*expected, (math.inf, math.inf, -math.inf, -math.inf)]
