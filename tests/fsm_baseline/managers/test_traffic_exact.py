"""The moving traffic check's and the lane search's arithmetic gives, bit for bit, what the plain
forms give: resampling, the paths resampled together, the lane matches from the candidates per
square, the nearest segment per run, the ego's clear time of one station, and the conflicts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import cumulative_length, resample_polyline, wrap_angle
from annieway_gym.world.road_graph import MATCHABLE_KINDS, RoadGraph
from envs.maps import graph_from_text, intersection_rndf
from fsm_baseline.managers.traffic import (
    _branches,
    _lane_index,
    _LaneIndex,
    _least_per_run,
    _sorted_unique,
    conflicts_with,
    ego_clear_time,
    ego_clear_times,
    predicted_path,
    predicted_paths,
    resample,
)
from tests.fsm_baseline.managers.conflict_reference import path_conflict
from tests.fsm_baseline.managers.traffic_reference import Resampled


@pytest.fixture(scope="module", params=["priority", "all_way_stop"])
def graph(request: pytest.FixtureRequest) -> RoadGraph:
    return graph_from_text(intersection_rndf(request.param, 80.0), f"<{request.param} crossing>")


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def random_line(rng: np.random.Generator) -> np.ndarray:
    """Polylines as the predicted paths have them, and their odd cases: repeated vertices, vertices
    on the resampling stations, tiny and single segments."""
    kind = rng.integers(6)
    n = int(rng.integers(2, 40))
    if kind == 0:  # a straight line with vertices a whole number of steps apart: stations on vertices
        return np.column_stack([np.arange(n) * 2.0 * rng.integers(1, 3), np.zeros(n)]) + rng.uniform(-50, 50, 2)
    if kind == 1:  # repeated vertices
        line = np.cumsum(rng.normal(0, 3, (n, 2)), axis=0)
        return np.repeat(line, rng.integers(1, 3, n), axis=0)
    if kind == 2:  # tiny segments
        return np.cumsum(rng.normal(0, 1e-7, (n, 2)), axis=0) + 100.0
    if kind == 3:  # two points
        return rng.uniform(-100, 100, (2, 2))
    if kind == 4:  # all the same point
        return np.repeat(rng.uniform(-100, 100, (1, 2)), n, axis=0)
    return np.cumsum(rng.normal(0, 2.5, (n, 2)), axis=0) + rng.uniform(-1000, 1000, 2)


def test_resample_is_resample_polyline() -> None:
    rng = np.random.default_rng(1)
    for _ in range(3000):
        line = random_line(rng)
        step = float(rng.choice([2.0, 0.5, 1.0, 3.7]))
        assert same(resample(line, step), resample_polyline(line, step))
    one = np.array([[1.0, 2.0]])
    assert same(resample(one, 2.0), resample_polyline(one, 2.0))


def test_lines_resampled_together_are_each_resampled_alone() -> None:
    rng = np.random.default_rng(2)
    for _ in range(300):
        lines = [random_line(rng) for _ in range(int(rng.integers(1, 8)))]
        h = []
        for line in lines:
            d = np.diff(line, axis=0)
            h += [np.zeros(1), np.hypot(d[:, 0], d[:, 1])]
        together = Resampled(np.concatenate(lines), np.concatenate(h), [len(line) for line in lines], 2.0)
        for r, line in enumerate(lines):
            if together.bad[r]:
                assert cumulative_length(line)[-1] <= 0.0
                continue
            alone = resample_polyline(line, 2.0)
            a = together.start[r]
            assert same(together.points[a:a + len(alone)], alone)
            assert together.m[a:a + len(alone)].tolist() == list(range(len(alone)))
            assert set(together.row[a:a + len(alone)].tolist()) == {r}


def test_the_least_per_run_is_the_first_of_a_stable_sort() -> None:
    rng = np.random.default_rng(3)
    for _ in range(500):
        n = int(rng.integers(1, 60))
        group = np.sort(rng.integers(0, 6, n))
        value = rng.choice([0.0, 1.0, 1.5, 2.0], n) if rng.random() < 0.5 else rng.uniform(0, 3, n)
        order = np.lexsort((np.arange(n), value, group))
        g = group[order]
        expected = order[np.concatenate([[True], g[1:] != g[:-1]])]
        assert _least_per_run(group, value).tolist() == expected.tolist()


def ball_match(index: _LaneIndex, pose: Pose2D, max_distance_m: float, weight: float
               ) -> tuple[int, float, float] | None:
    """The lane match from the point's own sample search, sorted by lexsort (the plain form)."""
    idx = index.tree.query_ball_point([pose.x_m, pose.y_m], r=max_distance_m + 0.5 + 1e-6)
    if not idx:
        return None
    segs = _sorted_unique(index.tree_seg[idx])
    p = np.array([pose.x_m, pose.y_m])
    a, seg, seg_len2 = index.a[segs], index.seg[segs], index.seg_len2[segs]
    t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0), 1.0)
    dist = np.hypot(*(p - (a + seg * t[:, None])).T)
    order = np.lexsort((index.local[segs], dist, index.owner[segs]))
    owners = index.owner[segs][order]
    best: tuple[float, int, float, float] | None = None
    for k in order[np.concatenate([[True], owners[1:] != owners[:-1]])].tolist():
        if float(dist[k]) > max_distance_m:
            continue
        err = abs(wrap_angle(pose.yaw_rad - float(index.heading[segs[k]])))
        score, edge = float(dist[k]) + weight * err, int(index.owner[segs[k]])
        if best is None or (score, edge) < (best[0], best[1]):
            best = (score, edge, float(index.cum0[segs[k]] + t[k] * math.sqrt(seg_len2[k])), err)
    return None if best is None else (best[1], best[2], best[3])


def lane_poses(graph: RoadGraph, rng: np.random.Generator, n: int) -> list[Pose2D]:
    """Poses on and near the lanes (exactly on vertices too), and anywhere."""
    lines = [e.polyline for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    out = []
    for k in range(n):
        line = lines[rng.integers(len(lines))]
        i = int(rng.integers(len(line) - 1))
        d = line[i + 1] - line[i]
        yaw = math.atan2(d[1], d[0])
        if k % 4 == 0:
            p = line[i]
        elif k % 4 == 3:
            p = rng.uniform(-70, 70, 2)
            yaw = float(rng.uniform(-math.pi, math.pi))
        else:
            p = line[i] + rng.uniform(0, 1) * d + rng.normal(0, 1.5, 2)
            yaw += float(rng.normal(0, 0.4))
        out.append(Pose2D(float(p[0]), float(p[1]), yaw))
    return out


def test_matches_from_the_squares_are_those_of_each_points_own_search(graph: RoadGraph) -> None:
    rng = np.random.default_rng(4)
    index = _lane_index(graph)
    poses = lane_poses(graph, rng, 400)
    expected = [ball_match(index, pose, 4.0, 4.0) for pose in poses]
    assert sum(m is not None for m in expected) > 200
    assert [index._best_match_of(pose, 4.0, 4.0) for pose in poses] == expected
    for k in range(0, 400, 23):
        assert index._best_matches_of(poses[k:k + 23], 4.0, 4.0) == expected[k:k + 23]
    # asked again (some of them): the answers remembered
    assert index.best_matches(poses[:50], 4.0, 4.0) == expected[:50]
    assert [index.best_match(pose, 4.0, 4.0) for pose in poses[25:80]] == expected[25:80]
    assert index.best_matches(poses[:100], 4.0, 4.0) == expected[:100]
    with pytest.raises(ValueError, match="finite"):  # as the point's own search
        index.best_match(Pose2D(math.nan, 0.0, 0.0), 4.0, 4.0)


def plain_path(graph: RoadGraph, obj: TrackedObject, horizon_m: float) -> np.ndarray:
    """The first predicted path, its unresampled line joined with np.vstack and resample_polyline'd."""
    index = _lane_index(graph)
    branch = _branches(graph, index, obj, ball_match(index, obj.pose, 4.0, 4.0), horizon_m, 2.0, 1, True)[0]
    if branch.raw is not None:
        return branch.raw
    lines = [graph.edges[e].polyline for e in branch.edges]
    parts = [np.array([branch.xy_m]), lines[0][branch.first_vertex:], *(line[1:] for line in lines[1:])]
    return resample_polyline(np.vstack(parts), 2.0)


def test_the_predicted_path_is_the_plain_one(graph: RoadGraph) -> None:
    rng = np.random.default_rng(5)
    for pose in lane_poses(graph, rng, 300):
        obj = TrackedObject(1, pose, float(rng.uniform(0, 12)))
        horizon = float(rng.choice([8.0, 30.0, 75.0, 180.0]))
        assert same(predicted_path(graph, obj, horizon), plain_path(graph, obj, horizon))


def test_the_clear_time_of_one_station_is_that_of_the_array() -> None:
    rng = np.random.default_rng(6)
    for _ in range(2000):
        v0, accel, cruise, length = (float(rng.choice([0.0, 2.0, 4.5, 7.0])), float(rng.uniform(0.3, 2.0)),
                                     float(rng.choice([0.05, 4.5, 6.0])), float(rng.uniform(3, 6)))
        t_acc = max(cruise - v0, 0.0) / accel
        s_acc = v0 * t_acc + 0.5 * accel * t_acc * t_acc
        station = float(rng.choice([rng.uniform(-10, 40), s_acc - length, -length]))
        expected = float(ego_clear_times(np.array([station]), v0, accel, cruise, length)[0])
        got = ego_clear_time(station, v0, accel, cruise, length)
        assert got == expected or (math.isnan(got) and math.isnan(expected))


def plain_conflicts(ego_path: np.ndarray, clear: np.ndarray, graph: RoadGraph, objects: list[TrackedObject],
                    horizon_s: float, radius_m: float, stops: np.ndarray) -> list[tuple]:
    """Every predicted path, resampled by resample_polyline, measured against the ego path."""
    index = _lane_index(graph)
    out = []
    ego_s = cumulative_length(ego_path)
    for obj in objects:
        speed = max(obj.speed_mps, 0.0)
        match = ball_match(index, obj.pose, 4.0, 4.0)
        for b in _branches(graph, index, obj, match, max(speed * horizon_s, 2.0 * radius_m), 2.0, 8, False):
            if b.raw is not None:
                path = b.raw
            else:
                lines = [graph.edges[e].polyline for e in b.edges]
                parts = [np.array([b.xy_m]), lines[0][b.first_vertex:], *(line[1:] for line in lines[1:])]
                path = resample_polyline(np.vstack(parts), 2.0)
            hit = path_conflict(ego_path, ego_s, clear, path, obj, speed, radius_m, stops)
            if hit is not None:
                out.append(hit)
    return out


def test_conflicts_are_those_of_the_plain_measurement(graph: RoadGraph) -> None:
    rng = np.random.default_rng(7)
    lanes = [e for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    stops = np.array([[n.x_m, n.y_m] for n in graph.nodes if n.is_stop]).reshape(-1, 2)
    found = 0
    for trial in range(60):
        lane = lanes[rng.integers(len(lanes))]
        ego_path = np.vstack([lane.polyline, lane.polyline[-1] + [[1.0, 0.5]]])
        clear = ego_clear_times(cumulative_length(ego_path), 0.0, 1.05, 4.5, 5.0)
        objects = [TrackedObject(k, pose, float(rng.choice([0.0, 0.3, 3.0, 8.0, 12.0])),
                                 length_m=float(rng.uniform(3.5, 6.0)), width_m=float(rng.uniform(1.6, 2.6)))
                   for k, pose in enumerate(lane_poses(graph, rng, 16))]
        use_stops = stops if trial % 2 else np.zeros((0, 2))
        for _ in range(2):  # twice: the second time from what the lane index remembers
            got = conflicts_with(ego_path, clear, graph, objects, 15.0, 4.0, {3} if trial % 3 == 0 else None,
                                 use_stops if len(use_stops) else None)
            todo = [o for o in objects if not (trial % 3 == 0 and o.object_id == 3)]
            expected = plain_conflicts(ego_path, clear, graph, todo, 15.0, 4.0, use_stops)
            assert [(c.object_id, c.ego_station_m, c.other_distance_m, c.other_arrival_s, c.ego_clear_s)
                    for c in got] == expected
        found += len(got)
    assert found > 40
    # every path measured (no shortcut at all) gives the same
    obj = TrackedObject(9, lane_poses(graph, rng, 1)[0], 5.0)
    all_paths = predicted_paths(graph, obj, 75.0)
    assert all(same(p, q) for p, q in zip(all_paths, predicted_paths(graph, obj, 75.0), strict=True))
