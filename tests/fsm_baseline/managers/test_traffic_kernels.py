"""The compiled lane match, resampling, conflict search and object screening
(``fsm_baseline.managers.traffic_kernels``) against the numpy forms they replaced.

``traffic_reference`` keeps those forms as they ran; on random scenes (poses on vertices, edges that
share their geometry, paths without length, vertices on the resampling stations, stop lines, objects
at edge ends and across their lanes) every answer must be the same float, bit for bit.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from numba import njit

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.road_graph import MATCHABLE_KINDS, RoadGraph
from envs.maps import graph_from_text, intersection_rndf
from fsm_baseline.managers import traffic_kernels as kernels
from fsm_baseline.managers.traffic import (
    MATCH_HEADING_RAD,
    NEAR_SLACK_M,
    _Branch,
    _first_conflicts,
    _Job,
    _lane_chains,
    _lane_index,
    _lane_searches,
    _resample_at,
)
from tests.fsm_baseline.managers import traffic_reference as ref
from tests.fsm_baseline.managers.test_traffic_exact import lane_poses, random_line, same
from tests.fsm_baseline.managers.test_traffic_reach import ego_paths, lane_objects


@pytest.fixture(scope="module", params=["priority", "all_way_stop"])
def graph(request: pytest.FixtureRequest) -> RoadGraph:
    return graph_from_text(intersection_rndf(request.param, 80.0), f"<{request.param} crossing>")


@njit(cache=False)
def _hypot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    out = np.empty(len(x))
    for i in range(len(x)):
        out[i] = math.hypot(x[i], y[i])
    return out


def test_compiled_hypot_is_numpys() -> None:
    """The premise of every distance: numba's ``math.hypot`` is libm's, as ``np.hypot`` (Python's own
    ``math.hypot`` rounds differently on some inputs, which shows the test can tell them apart)."""
    rng = np.random.default_rng(30)
    x, y = rng.normal(0, 50, 200_000), rng.normal(0, 50, 200_000) * rng.choice([1.0, 1e-9, 1e9], 200_000)
    assert same(_hypot(x, y), np.hypot(x, y))
    assert any(math.hypot(a, b) != c for a, b, c in zip(x[:20_000].tolist(), y[:20_000].tolist(),
                                                         np.hypot(x[:20_000], y[:20_000]).tolist(), strict=True))


def synthetic_index(rng: np.random.Generator) -> SimpleNamespace:
    """A lane table with edges that repeat another's segments (equal scores: the lower edge wins),
    zero-length segments and segments meeting at vertices (equal distances: the first segment)."""
    lines = []
    for _ in range(int(rng.integers(2, 7))):
        line = np.cumsum(rng.normal(0, 2.0, (int(rng.integers(2, 9)), 2)), axis=0)
        if rng.random() < 0.3:
            line = np.repeat(line, rng.integers(1, 3, len(line)), axis=0)
        lines.append(line)
        if rng.random() < 0.4:
            lines.append(line.copy())  # the same geometry again, a higher edge
    a = np.vstack([line[:-1] for line in lines])
    seg = np.vstack([line[1:] - line[:-1] for line in lines])
    owner = np.concatenate([np.full(len(line) - 1, e) for e, line in enumerate(lines)]).astype(np.int64)
    cum0 = np.concatenate([cumulative_length(line)[:-1] for line in lines])
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    heading = np.array([math.atan2(dy, dx) for dx, dy in seg.tolist()])
    segs = np.arange(len(a), dtype=np.int64)
    return SimpleNamespace(a=a, seg=seg, owner=owner, cum0=cum0, seg_len2=seg_len2, heading=heading,
                           n_edges=len(lines), single=set(), lines=lines, segs=segs,
                           cell_segments=lambda x, y, r: segs,
                           seg_f=np.ascontiguousarray(np.vstack([a.T, seg.T, seg_len2, heading, cum0])))


def test_the_lane_match_kernels_are_the_numpy_match() -> None:
    rng = np.random.default_rng(31)
    matched = 0
    for _ in range(300):
        index = synthetic_index(rng)
        verts = np.vstack(index.lines)
        poses = []
        for k in range(24):
            p = verts[rng.integers(len(verts))] if k % 3 == 0 else verts[rng.integers(len(verts))] + rng.normal(0, 2, 2)
            yaw = float(rng.choice([0.0, math.pi, -math.pi, float(rng.uniform(-4, 4))]))
            poses.append(Pose2D(float(p[0]), float(p[1]), yaw))
        weight = float(rng.choice([4.0, 0.0, 1.5]))
        expected = [ref.best_match_of(index, pose, 4.0, weight) for pose in poses]  # type: ignore[arg-type]
        assert ref.best_matches_of(index, poses, 4.0, weight) == expected  # type: ignore[arg-type]
        got = []
        for pose in poses:
            e, s, err = kernels.best_match(pose.x_m, pose.y_m, pose.yaw_rad, index.seg_f, index.owner, index.segs,
                                           4.0, weight)
            got.append(None if e < 0 else (e, s, err))
        assert got == expected
        rows = kernels.best_matches(np.array([(p.x_m, p.y_m, p.yaw_rad) for p in poses]), index.seg_f, index.owner,
                                    np.tile(index.segs, len(poses)),
                                    np.arange(len(poses) + 1, dtype=np.int64) * len(index.segs), 4.0, weight)
        assert [None if e < 0 else (int(e), s, err) for e, s, err in rows.tolist()] == expected
        matched += sum(m is not None for m in expected)
    assert matched > 3000


def test_the_grid_match_is_the_match_from_the_squares(graph: RoadGraph) -> None:
    """The grid's candidates give the match that the squares' KD-tree candidates give."""
    rng = np.random.default_rng(32)
    index = _lane_index(graph)
    poses = lane_poses(graph, rng, 600)
    for n in range(0, 600, 7):  # exactly on the grid's square borders too
        poses[n] = Pose2D(index.grid_f[0] + 4.0 * round((poses[n].x_m - index.grid_f[0]) / 4.0), poses[n].y_m,
                          poses[n].yaw_rad)
    expected = [ref.best_match_of(index, pose, 4.0, 4.0) for pose in poses]
    assert sum(m is not None for m in expected) > 300
    got = []
    for pose in poses:
        e, s, err = kernels.grid_match(pose.x_m, pose.y_m, pose.yaw_rad, index.seg_f, index.owner, index.grid_f,
                                       index.grid_start, index.grid_segs, 4.0, 4.0)
        got.append(None if e < 0 else (e, s, err))
    assert got == expected
    rows = kernels.grid_matches(np.array([(p.x_m, p.y_m, p.yaw_rad) for p in poses]), index.seg_f, index.owner,
                                index.grid_f, index.grid_start, index.grid_segs, 4.0, 4.0)
    assert [None if e < 0 else (int(e), s, err) for e, s, err in rows.tolist()] == expected
    assert ref.best_matches_of(index, poses, 4.0, 4.0) == expected
    far = Pose2D(float(index.grid_f[0]) - 100.0, 0.0, 0.0)  # outside the grid: no lane
    assert index.best_match(far, 4.0, 4.0) is None and ref.best_match_of(index, far, 4.0, 4.0) is None


def test_matches_beyond_the_grids_reach_are_the_numpy_match(graph: RoadGraph) -> None:
    """Farther than the grid answers: the squares' candidates, measured by the compiled match."""
    rng = np.random.default_rng(40)
    index = _lane_index(graph)
    poses = lane_poses(graph, rng, 300)
    expected = ref.best_matches_of(index, poses, 6.5, 4.0)
    assert sum(m is not None for m in expected) > 150
    assert index._best_matches_of(poses, 6.5, 4.0) == expected
    assert [index._best_match_of(pose, 6.5, 4.0) for pose in poses] == expected


def test_every_square_holds_the_segments_within_reach(graph: RoadGraph) -> None:
    """The grid is conservative: each square of a point holds every segment within 4 m of it."""
    rng = np.random.default_rng(33)
    index = _lane_index(graph)
    for pose in lane_poses(graph, rng, 300):
        p = np.array([pose.x_m, pose.y_m])
        t = np.clip(np.einsum("ij,ij->i", p - index.a, index.seg) / index.seg_len2, 0.0, 1.0)
        within = np.flatnonzero(np.hypot(*(p - (index.a + index.seg * t[:, None])).T) <= 4.0)
        fx, fy = (p - index.grid_f[:2]) / index.grid_f[2]
        cell = int(fx) * int(index.grid_f[4]) + int(fy)
        held = index.grid_segs[index.grid_start[cell]:index.grid_start[cell + 1]]
        assert bool(np.all(np.diff(held) > 0)) and set(within.tolist()) <= set(held.tolist())


def test_the_lane_line_is_the_resampled_line() -> None:
    rng = np.random.default_rng(34)
    kinds = set()
    for _ in range(3000):
        line = random_line(rng)
        fv = int(rng.integers(0, len(line)))
        xy = (float(line[fv, 0]), float(line[fv, 1])) if rng.random() < 0.2 else \
            (float(line[fv, 0] + rng.normal(0, 2)), float(line[fv, 1] + rng.normal(0, 2)))
        step = float(rng.choice([2.0, 0.5, 1.0, 3.7]))
        points = np.concatenate((np.array([xy]), line[fv:]))
        d = points[1] - points[0]
        chain_h = np.hypot(*np.diff(line, axis=0).T)
        s = np.concatenate(((0.0, np.hypot(d[0], d[1])), chain_h[fv:])).cumsum()
        got = kernels.lane_line(xy[0], xy[1], line, fv, step)
        if not len(got):  # (a vanishing step: left to resample_polyline)
            kinds.add("no step")
            continue
        kinds.add("no length" if s[-1] <= 0 else "resampled")
        assert same(got, _resample_at(points, s, step))
    assert {"no length", "resampled"} <= kinds


def test_the_branch_line_is_the_plain_one(graph: RoadGraph) -> None:
    rng = np.random.default_rng(35)
    index = _lane_index(graph)
    for obj in lane_objects(graph, rng, 300):
        match = index.best_match(obj.pose, 4.0, 4.0)
        lane = _lane_chains(graph, index, match, float(rng.choice([8.0, 40.0, 150.0])), 8, False)
        if lane is None:
            continue
        for edges in lane[1]:
            branch = _Branch((obj.pose.x_m, obj.pose.y_m), edges, lane[0])
            assert same(branch.line(graph, 2.0), ref.branch_line(branch, graph, 2.0))


def jobs_of(graph: RoadGraph, objects: list[TrackedObject]) -> list[_Job]:
    index = _lane_index(graph)
    jobs = []
    for obj in objects:
        lane = _lane_chains(graph, index, index.best_match(obj.pose, 4.0, 4.0), max(obj.speed_mps, 0.0) * 15.0 + 8.0,
                            8, False)
        if lane is None:
            continue
        jobs += [_Job(obj, _Branch((obj.pose.x_m, obj.pose.y_m), edges, lane[0]), 4.0 + 0.5 * obj.width_m)
                 for edges in lane[1]]
    return jobs


def test_the_conflict_search_is_the_numpy_one(graph: RoadGraph) -> None:
    rng = np.random.default_rng(36)
    index = _lane_index(graph)
    stops = np.array([[n.x_m, n.y_m] for n in graph.nodes if n.is_stop]).reshape(-1, 2)
    hits = stopped = 0
    for trial, path in enumerate(ego_paths(graph, rng, 60)):
        objects = lane_objects(graph, rng, 14)
        jobs = jobs_of(graph, objects)
        box, _ = index.path_facts(path)
        reach = 4.0 + 0.5 * max(o.width_m for o in objects) + NEAR_SLACK_M
        use = stops if trial % 2 else np.zeros((0, 2))
        got = _first_conflicts(graph, path, box, jobs, reach, use)
        expected = ref.first_conflicts(graph, path, box, jobs, reach, use)
        assert got == expected
        hits += sum(h is not None for h in got)
        if len(use):  # (the conflicts a stop line first leaves out)
            free = ref.first_conflicts(graph, path, box, jobs, reach, np.zeros((0, 2)))
            stopped += sum(h is None and f is not None for h, f in zip(got, free, strict=True))
    assert hits > 50 and stopped > 0


def test_the_screen_is_stays_far_and_heads_near(graph: RoadGraph) -> None:
    rng = np.random.default_rng(37)
    index = _lane_index(graph)
    seen = {"far": 0, "head near": 0, "head far": 0, "head absent": 0}
    for path in ego_paths(graph, rng, 40):
        objects = lane_objects(graph, rng, 20)
        reach = 4.0 + 0.5 * max(o.width_m for o in objects) + NEAR_SLACK_M
        near = index.edges_near(path, reach)
        box, _ = index.path_facts(path)
        matches = index.best_matches([o.pose for o in objects], 4.0, 4.0)
        horizons = [max(max(o.speed_mps, 0.0) * 15.0, 8.0) for o in objects]
        got = index.screen(objects, matches, horizons, path, box, reach, near)
        chains = [_lane_chains(graph, index, m, h, 8, False) for m, h in zip(matches, horizons, strict=True)]
        heads = ref.heads_near(graph, path, box, objects, chains, reach)
        for n, (far, head) in enumerate(got):
            assert far == ref.stays_far(index, objects[n], matches[n], horizons[n], box, reach + NEAR_SLACK_M, near)
            assert head == heads.get(n)
            seen["far"] += far
            seen["head absent" if head is None else "head near" if head else "head far"] += 1
    assert min(seen.values()) > 0, seen


def test_the_lane_reach_is_the_python_search(graph: RoadGraph) -> None:
    rng = np.random.default_rng(38)
    index = _lane_index(graph)
    finite = 0
    for path in ego_paths(graph, rng, 30):
        near = set(index.edges_near(path, float(rng.choice([0.5, 5.0, 20.0]))))
        got = index.lane_reach(near)
        assert got == ref.lane_reach(index, near)
        finite += sum(0.0 < v < math.inf for v in got)
    assert index.lane_reach(set()) == ref.lane_reach(index, set())
    assert finite > 100


def test_the_compiled_lane_searches_are_the_python_search(graph: RoadGraph) -> None:
    rng = np.random.default_rng(39)
    index = _lane_index(graph)
    lanes = [e for e in graph.edges if e.kind in MATCHABLE_KINDS and len(e.polyline) >= 2]
    long_ones = 0
    for _ in range(200):
        matches: list[tuple[int, float, float] | None] = []
        for _ in range(int(rng.integers(0, 12))):
            lane = lanes[rng.integers(len(lanes))]
            st = index.stations[lane.index]
            station = float(rng.choice([st[rng.integers(len(st))], rng.uniform(-1.0, st[-1] + 1.0), st[-1]]))
            err = float(rng.choice([0.0, MATCH_HEADING_RAD, math.nextafter(MATCH_HEADING_RAD, 4.0), 3.0]))
            matches.append(None if rng.random() < 0.1 else (lane.index, station, err))
        horizons = [float(rng.choice([0.0, 8.0, 30.0, 120.0, 400.0])) for _ in matches]
        branches = int(rng.choice([0, 1, 3, 8]))
        got = _lane_searches(index, matches, horizons, branches)
        assert got == [_lane_chains(graph, index, m, h, branches, False)  # (the Python search, unchanged)
                       for m, h in zip(matches, horizons, strict=True)]
        long_ones += sum(lane is not None and len(lane[1]) == branches > 1 for lane in got)
    assert long_ones > 20


def test_warm_up_compiles_every_kernel() -> None:
    kernels.warm_up()
    for name in ("best_match", "best_matches", "grid_cells", "grid_matches", "grid_match", "lane_line",
                 "first_conflicts", "screen", "lane_reach", "lane_searches"):
        assert getattr(kernels, name).signatures, name

