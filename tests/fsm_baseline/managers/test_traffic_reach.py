"""The moving traffic check leaves out the objects whose lane search cannot come near the ego path:
the lane-reach bound is the least length a search passes before such a step (by brute force), and
the check's conflicts and decisions are those it gives without the shortcut."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.road_graph import MATCHABLE_KINDS, RoadGraph
from envs.maps import graph_from_text, intersection_rndf
from fsm_baseline.managers.traffic import (
    REACH_SLACK_M,
    MovingTrafficCheck,
    _lane_chains,
    _lane_index,
    _LaneIndex,
    conflicts_with,
    ego_clear_times,
)


@pytest.fixture(scope="module", params=[("priority", 80.0), ("all_way_stop", 80.0), ("priority", 220.0),
                                        ("all_way_stop", 220.0)])
def graph(request: pytest.FixtureRequest) -> RoadGraph:
    kind, arm_m = request.param
    return graph_from_text(intersection_rndf(kind, arm_m), f"<{kind} crossing, {arm_m} m arms>")


def unbounded(monkeypatch: pytest.MonkeyPatch) -> None:
    """The check without the shortcut: every object searched (a lane-reach bound that never holds)."""
    monkeypatch.setattr(_LaneIndex, "_reach_array", lambda self, near: np.full(self.n_edges, -1.0))


def brute_reach(index: _LaneIndex, near: set[int], edge: int, limit_m: float) -> float:
    """The least summed length of the edges between ``edge`` and a step that may come near, by
    walking every path of edges (up to ``limit_m``); inf where none is within the limit."""
    if edge in near:
        return -1.0
    best = math.inf
    stack = [(edge, 0.0)]
    while stack:
        e, passed = stack.pop()
        for s in index.successors(index.edge_dst[e]):
            if s in near or not index._seamless(e, s):
                best = min(best, passed)
            elif passed + index.edge_length[s] <= limit_m:
                stack.append((s, passed + index.edge_length[s]))
    return best


def ego_paths(graph: RoadGraph, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Paths along a lane and on through a connector (as the ego's through the crossing)."""
    index = _lane_index(graph)
    lanes = [e for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    out = []
    for _ in range(n):
        lane = lanes[rng.integers(len(lanes))]
        line = lane.polyline
        nxt = index.successors(lane.dst)
        if nxt and rng.uniform() < 0.7:
            line = np.vstack([line, graph.edges[nxt[rng.integers(len(nxt))]].polyline[1:]])
        cut = int(rng.integers(0, max(len(line) - 2, 1)))
        out.append(line[cut:])
    return out


def lane_objects(graph: RoadGraph, rng: np.random.Generator, n: int) -> list[TrackedObject]:
    """Objects on and beside the lanes, along and across them, at edge ends (matched past the last
    vertex) and at all kinds of speeds (standing, the horizon's floor, fast)."""
    lines = [e.polyline for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    out = []
    for k in range(n):
        line = lines[rng.integers(len(lines))]
        j = int(rng.integers(len(line) - 1))
        d = line[j + 1] - line[j]
        where = rng.uniform()
        if where < 0.15:
            p = line[-1].copy()  # at an edge's end
        elif where < 0.25:
            p = line[0].copy()
        else:
            p = line[j] + rng.uniform(0, 1) * d + rng.normal(0, 1.5, 2)
        yaw = math.atan2(d[1], d[0]) + float(rng.choice([0.0, 0.3, 1.2, math.pi])) * float(rng.uniform() < 0.4)
        speed = float(rng.choice([0.0, 0.3, 0.5, 2.0, 6.0, 12.0, 20.0, -1.0]))
        out.append(TrackedObject(k, Pose2D(float(p[0]), float(p[1]), yaw), speed,
                                 width_m=float(rng.uniform(1.6, 2.6)), length_m=float(rng.uniform(3.5, 6.0))))
    return out


def as_tuples(conflicts: list) -> list[tuple]:
    return [(c.object_id, c.ego_station_m, c.other_distance_m, c.other_arrival_s, c.ego_clear_s) for c in conflicts]


def test_the_lane_reach_is_the_least_length_before_a_near_step(graph: RoadGraph) -> None:
    rng = np.random.default_rng(21)
    index = _lane_index(graph)
    for path in ego_paths(graph, rng, 10):
        near = index.edges_near(path, float(rng.uniform(3.0, 6.0)))
        need = index.lane_reach(near)
        assert index.lane_reach(near) is need  # once per set
        for e in range(len(graph.edges)):
            expected = brute_reach(index, near, e, 400.0)
            if math.isfinite(expected):
                assert need[e] == pytest.approx(expected, abs=1e-9)
            else:
                assert need[e] > 400.0 - 1e-9


def test_no_chain_of_a_search_within_the_lane_reach_may_come_near(graph: RoadGraph) -> None:
    rng = np.random.default_rng(22)
    index = _lane_index(graph)
    lanes = [e for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    checked = 0
    for path in ego_paths(graph, rng, 8):
        near = index.edges_near(path, 5.0)
        need = index.lane_reach(near)
        for _ in range(200):
            lane = lanes[rng.integers(len(lanes))]
            if not math.isfinite(need[lane.index]) or need[lane.index] < 0.0:
                continue
            station = float(rng.choice([0.0, lane.length_m, rng.uniform(0, lane.length_m)]))
            below_m = float(rng.choice([0.0, 1e-9, rng.uniform(0, 50)]))
            horizon = need[lane.index] - index.station_excess_m - REACH_SLACK_M - below_m
            chains = _lane_chains(graph, index, (lane.index, station, 0.0), max(horizon, 0.0), 8, False)
            assert chains is not None
            assert not any(index.may_come_near(edges, near) for edges in chains[1])
            checked += 1
    assert checked > 100


@pytest.mark.parametrize("with_stops", [False, True])
def test_conflicts_are_those_of_searching_every_object(graph: RoadGraph, with_stops: bool,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(23 + with_stops)
    stops = np.array([[n.x_m, n.y_m] for n in graph.nodes if n.is_stop]).reshape(-1, 2) if with_stops else None
    index = _lane_index(graph)
    skipped = found = 0
    for path in ego_paths(graph, rng, 25):
        clear = ego_clear_times(cumulative_length(path), 0.0, 1.05, 4.5, 5.0)
        objects = lane_objects(graph, rng, 24)
        got = as_tuples(conflicts_with(path, clear, graph, objects, 15.0, 4.0, {0}, stops))
        near = index.edges_near(path, 4.0 + 0.5 * max(o.width_m for o in objects[1:]) + 1e-6)
        skipped += len(near) < len(graph.edges)
        with monkeypatch.context() as m:
            unbounded(m)
            expected = as_tuples(conflicts_with(path, clear, graph, objects, 15.0, 4.0, {0}, stops))
        assert got == expected
        found += len(got)
    assert found > 10 and skipped


def test_the_shortcut_leaves_out_objects(graph: RoadGraph, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(25)
    calls: list[bool] = []
    original = _LaneIndex.screen

    def counted(self: _LaneIndex, *args: object) -> list[tuple[bool, bool | None]]:
        answer = original(self, *args)  # type: ignore[arg-type]
        calls.extend(far for far, _ in answer)
        return answer

    monkeypatch.setattr(_LaneIndex, "screen", counted)
    for path in ego_paths(graph, rng, 10):
        clear = ego_clear_times(cumulative_length(path), 0.0, 1.05, 4.5, 5.0)
        conflicts_with(path, clear, graph, lane_objects(graph, rng, 20), 15.0, 4.0)
    assert any(calls) and not all(calls)


def test_the_check_and_its_hysteresis_evolve_as_without_the_shortcut(graph: RoadGraph,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(26)
    stops = np.array([[n.x_m, n.y_m] for n in graph.nodes if n.is_stop]).reshape(-1, 2)
    for path in ego_paths(graph, rng, 6):
        clear = ego_clear_times(cumulative_length(path), 0.0, 1.05, 4.5, 5.0)
        fast, plain = MovingTrafficCheck(), MovingTrafficCheck()
        objects = lane_objects(graph, rng, 18)
        for step in range(40):  # the objects move along their headings, some drop out and come back
            t = 0.1 * step
            moved = [TrackedObject(o.object_id, Pose2D(o.pose.x_m + math.cos(o.pose.yaw_rad) * o.speed_mps * t,
                                                       o.pose.y_m + math.sin(o.pose.yaw_rad) * o.speed_mps * t,
                                                       o.pose.yaw_rad), o.speed_mps, width_m=o.width_m,
                                   length_m=o.length_m)
                     for o in objects if (o.object_id + step) % 7]
            got = fast.check(t, graph, path, clear, moved, None, stops, ego_entry_s=0.5)
            with monkeypatch.context() as m:
                unbounded(m)
                expected = plain.check(t, graph, path, clear, moved, None, stops, ego_entry_s=0.5)
            assert got == expected


def test_an_object_beside_the_ego_path_off_a_far_lane_is_still_measured(graph: RoadGraph,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Adversarial: the object's lane never comes near the ego path, but the object itself (up to 4 m
    beside its lane) does, and so does the first segment of its lane paths."""
    rng = np.random.default_rng(27)
    lanes = [e for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    found = 0
    for _ in range(80):
        lane = lanes[rng.integers(len(lanes))]
        line = lane.polyline
        j = int(rng.integers(len(line) - 1))
        d = (line[j + 1] - line[j]) / np.hypot(*(line[j + 1] - line[j]))
        normal = np.array([-d[1], d[0]]) * float(rng.choice([-1.0, 1.0]))
        p = line[j] + rng.uniform(0, 1) * (line[j + 1] - line[j]) + normal * float(rng.uniform(2.5, 3.9))
        gap_m = float(rng.uniform(0.5, 6.0))
        ego = np.array([p + normal * gap_m - d * 3.0, p + normal * gap_m + d * 3.0])
        clear = ego_clear_times(cumulative_length(ego), 0.0, 1.05, 4.5, 5.0)
        obj = TrackedObject(1, Pose2D(float(p[0]), float(p[1]), math.atan2(d[1], d[0])),
                            float(rng.choice([0.0, 0.3, 5.0])))
        got = as_tuples(conflicts_with(ego, clear, graph, [obj], 15.0, 4.0))
        with monkeypatch.context() as m:
            unbounded(m)
            expected = as_tuples(conflicts_with(ego, clear, graph, [obj], 15.0, 4.0))
        assert got == expected
        found += bool(got)
    assert found > 10
