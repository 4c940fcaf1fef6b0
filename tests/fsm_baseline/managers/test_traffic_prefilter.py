"""The moving traffic check's shortcuts give what measuring everything gives: the lane matches of
many objects at once, the edges near the ego path, and the conflicts when only the paths that can
come near are resampled and measured."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.road_graph import MATCHABLE_KINDS, RoadGraph
from envs.maps import graph_from_text, intersection_rndf
from fsm_baseline.managers.traffic import (
    _lane_index,
    conflicts_with,
    ego_clear_times,
    predicted_paths,
)
from tests.fsm_baseline.managers.conflict_reference import path_conflict


@pytest.fixture(scope="module", params=["priority", "all_way_stop"])
def graph(request: pytest.FixtureRequest) -> RoadGraph:
    return graph_from_text(intersection_rndf(request.param, 80.0), f"<{request.param} crossing>")


def random_poses(rng: np.random.Generator, n: int, spread_m: float = 60.0) -> list[Pose2D]:
    return [Pose2D(float(x), float(y), float(yaw)) for x, y, yaw in
            zip(rng.uniform(-spread_m, spread_m, n), rng.uniform(-spread_m, spread_m, n),
                rng.uniform(-math.pi, math.pi, n), strict=True)]


def on_lane_poses(graph: RoadGraph, rng: np.random.Generator, n: int) -> list[Pose2D]:
    """Poses near the lanes, heading roughly along them (the objects the check mostly sees)."""
    lines = [e.polyline for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    out = []
    for _ in range(n):
        line = lines[rng.integers(len(lines))]
        k = int(rng.integers(len(line) - 1))
        d = line[k + 1] - line[k]
        p = line[k] + rng.uniform(0, 1) * d + rng.normal(0, 1.0, 2)
        out.append(Pose2D(float(p[0]), float(p[1]), math.atan2(d[1], d[0]) + float(rng.normal(0, 0.3))))
    return out


def test_many_matches_at_once_are_each_the_graphs_own(graph: RoadGraph) -> None:
    rng = np.random.default_rng(3)
    poses = random_poses(rng, 150) + on_lane_poses(graph, rng, 150)
    index = _lane_index(graph)
    together = index.best_matches(poses, 4.0, 4.0)
    assert sum(m is not None for m in together) > 100
    for pose, match in zip(poses, together, strict=True):
        nearest = graph.nearest_edges(pose, 4.0, 4.0)
        expected = (nearest[0].edge, nearest[0].station_m, nearest[0].heading_error_rad) if nearest else None
        assert match == index.best_match(pose, 4.0, 4.0)
        if expected is None:
            assert match is None
        else:
            assert match is not None
            assert match[0] == expected[0]
            assert match[1] == pytest.approx(expected[1], abs=1e-9)
            assert match[2] == pytest.approx(expected[2], abs=1e-12)
    assert index.best_matches([], 4.0, 4.0) == []


def segment_distance(line: np.ndarray, points: np.ndarray) -> float:
    """The least distance between the polyline's segments and the points."""
    a, ab = line[:-1, None, :], (line[1:] - line[:-1])[:, None, :]
    rel = points[None, :, :] - a
    t = np.clip((rel * ab).sum(axis=2) / np.maximum((ab * ab).sum(axis=2), 1e-12), 0.0, 1.0)
    return float(np.hypot(*(rel - t[..., None] * ab).transpose(2, 0, 1)).min())


def test_the_edges_near_a_path_include_every_edge_that_comes_that_close(graph: RoadGraph) -> None:
    rng = np.random.default_rng(5)
    index = _lane_index(graph)
    for _ in range(12):
        start = rng.uniform(-40, 40, 2)
        points = start + np.cumsum(rng.normal(0, 1.5, (25, 2)), axis=0)
        radius = float(rng.uniform(1.0, 6.0))
        near = index.edges_near(points, radius)
        for e in index.stations:
            line = graph.edges[e].polyline
            d = segment_distance(line, points)
            if d < radius:
                assert e in near, (e, d, radius)
            if d > radius + 1.0 + 1e-6:  # nothing farther than the radius and a sample spacing
                assert e not in near, (e, d, radius)
        assert index.edges_near(points.copy(), radius) == near  # the remembered answer for the same path


def all_conflicts(ego_path: np.ndarray, clear: np.ndarray, graph: RoadGraph, objects: list[TrackedObject],
                  horizon_s: float, radius_m: float, stops: np.ndarray) -> list[tuple]:
    """Every predicted path measured against the ego path (no shortcut), as conflicts_with's tuples."""
    out = []
    ego_s = cumulative_length(ego_path)
    for obj in objects:
        speed = max(obj.speed_mps, 0.0)
        for path in predicted_paths(graph, obj, max(speed * horizon_s, 2.0 * radius_m)):
            hit = path_conflict(ego_path, ego_s, clear, path, obj, speed, radius_m, stops)
            if hit is not None:
                out.append(hit)
    return out


def test_conflicts_are_those_of_measuring_every_path(graph: RoadGraph) -> None:
    rng = np.random.default_rng(11)
    lanes = [e for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    stops = np.array([[n.x_m, n.y_m] for n in graph.nodes if n.is_stop]).reshape(-1, 2)
    found = 0
    for trial in range(40):
        lane = lanes[rng.integers(len(lanes))]
        ego_path = np.vstack([lane.polyline, lane.polyline[-1] + [[1.0, 0.5]]])
        clear = ego_clear_times(cumulative_length(ego_path), 0.0, 1.05, 4.5, 5.0)
        poses = on_lane_poses(graph, rng, 12) + random_poses(rng, 4)
        objects = [TrackedObject(k, pose, float(rng.choice([0.0, 0.2, 3.0, 8.0, 12.0])),
                                 width_m=float(rng.uniform(1.6, 2.6))) for k, pose in enumerate(poses)]
        use_stops = stops if trial % 2 else np.zeros((0, 2))
        got = conflicts_with(ego_path, clear, graph, objects, 15.0, 4.0, None, use_stops if len(use_stops) else None)
        expected = all_conflicts(ego_path, clear, graph, objects, 15.0, 4.0, use_stops)
        assert [(c.object_id, c.ego_station_m, c.other_distance_m, c.other_arrival_s, c.ego_clear_s)
                for c in got] == expected
        found += len(got)
    assert found > 20  # the trials do find conflicts


def test_excluded_and_absent_objects(graph: RoadGraph) -> None:
    lane = next(e for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2)
    path = lane.polyline
    clear = ego_clear_times(cumulative_length(path), 0.0, 1.05, 4.5, 5.0)
    obj = TrackedObject(1, Pose2D(float(path[0, 0]), float(path[0, 1]), 0.0), 5.0)
    assert conflicts_with(path, clear, graph, [], 15.0, 4.0) == []
    assert conflicts_with(path, clear, graph, [obj], 15.0, 4.0, exclude={1}) == []
    assert conflicts_with(np.zeros((0, 2)), np.zeros(0), graph, [obj], 15.0, 4.0) == []
    assert conflicts_with(path, clear, graph, [obj], 15.0, 4.0)  # on the ego's own path
