from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from rsplan import planner as rsplanner

from fsm_baseline.planning.reeds_shepp import reeds_shepp_length, reeds_shepp_path, sample_path

RADIUS_M = 5.0


def _problems(n: int, seed: int) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi)))
        g = (float(rng.uniform(-25, 25)), float(rng.uniform(-25, 25)), float(rng.uniform(-math.pi, math.pi)))
        out.append((s, g))
    return out


def test_length_matches_rsplan_shortest_candidate() -> None:
    for s, g in _problems(60, seed=1):
        ref = min(p.total_length for p in rsplanner._solve_path(s, g, RADIUS_M, 0.5))
        # rsplan rounds segment lengths; ours must never be longer than its shortest candidate
        assert reeds_shepp_length(s, g, RADIUS_M) <= ref + 0.05
        assert reeds_shepp_length(s, g, RADIUS_M) >= ref - 0.05


def test_length_matches_ompl() -> None:
    ob = pytest.importorskip("ompl.base")
    space = ob.ReedsSheppStateSpace(RADIUS_M)
    a, b = space.allocState(), space.allocState()
    for s, g in _problems(300, seed=2):
        a.setX(s[0]); a.setY(s[1]); a.setYaw(s[2])  # noqa: E702
        b.setX(g[0]); b.setY(g[1]); b.setYaw(g[2])  # noqa: E702
        assert reeds_shepp_length(s, g, RADIUS_M) == pytest.approx(space.distance(a, b), abs=1e-6)


def test_sampled_path_ends_at_goal_and_respects_turning_radius() -> None:
    for s, g in _problems(100, seed=3):
        path = reeds_shepp_path(s, g, RADIUS_M)
        poses, dirs = sample_path(s, path, 0.1)
        assert np.hypot(poses[-1, 0] - g[0], poses[-1, 1] - g[1]) < 1e-6
        assert abs(math.remainder(poses[-1, 2] - g[2], 2 * math.pi)) < 1e-6
        steps = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
        assert np.all(np.abs(np.diff(poses[:, 2])) <= 1.001 * steps / RADIUS_M + 1e-9)  # chord vs arc
        assert path.length_m == pytest.approx(reeds_shepp_length(s, g, RADIUS_M))
        assert set(np.unique(dirs)) <= {-1.0, 1.0}


def test_straight_and_pure_reverse() -> None:
    assert reeds_shepp_length((0, 0, 0), (10, 0, 0), RADIUS_M) == pytest.approx(10.0)
    path = reeds_shepp_path((0, 0, 0), (-4, 0, 0), RADIUS_M)
    assert path.length_m == pytest.approx(4.0)
    assert all(length < 0 for _, length in path.segments)


def test_table_matches_the_scalar_words() -> None:
    from fsm_baseline.planning.reeds_shepp import (
        first_run_ok,
        gear_changes,
        reeds_shepp_paths,
        reeds_shepp_table,
    )
    probs = _problems(120, seed=4)
    starts = np.array([s for s, _g in probs])
    goals = np.array([g for _s, g in probs])
    table = reeds_shepp_table(starts, goals, RADIUS_M)
    first = first_run_ok(table, -1, 0.8)
    final = first_run_ok(table, 1, 0.8, from_end=True)
    changes = gear_changes(table, np.full(len(probs), -1.0), np.zeros(len(probs)))
    for n, (s, g) in enumerate(probs):
        want = reeds_shepp_paths(s, g, RADIUS_M)
        got = table.paths(n)
        assert [p.length_m for p in got] == pytest.approx([p.length_m for p in want], abs=1e-9)
        assert table.shortest_m[n] == pytest.approx(reeds_shepp_length(s, g, RADIUS_M), abs=1e-9)
        for w in np.flatnonzero(np.isfinite(table.lengths[n])):
            path = table.paths(n, allowed=np.arange(table.lengths.shape[1]) == w)
            if not path:
                continue
            assert bool(first[n, w]) == path[0].obeys(-1, None, 0.8)
            assert bool(final[n, w]) == path[0].obeys(None, 1, 0.8)
            signs = [-1.0] + [math.copysign(1.0, ln) for _k, ln in path[0].segments]
            assert changes[n, w] == sum(a != b for a, b in itertools.pairwise(signs))


def test_sampling_keeps_spacing_and_reaches_every_segment_end() -> None:
    for s, g in _problems(50, seed=5):
        path = reeds_shepp_path(s, g, RADIUS_M)
        poses, dirs = sample_path(s, path, 0.1)
        steps = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
        assert np.all(steps <= 0.1 + 1e-9)
        assert poses.shape[0] == dirs.shape[0]
        assert np.allclose(poses[0], s)


def test_word_samples_are_the_samples_of_sample_path() -> None:
    from fsm_baseline.planning.reeds_shepp import path_words, reeds_shepp_table, table_path, table_words

    probs = _problems(40, seed=6)
    starts = np.array([s for s, _g in probs])
    goals = np.array([g for _s, g in probs])
    table = reeds_shepp_table(starts, goals, RADIUS_M)
    pairs, words = np.nonzero(np.isfinite(table.lengths) & (table.lengths > 0))
    batch = table_words(table, pairs, words, starts[pairs], 0.1)
    for k in range(0, pairs.size, 7):
        poses, _dirs = sample_path(starts[pairs[k]], table_path(table, int(pairs[k]), int(words[k])), 0.1)
        assert batch.sizes[k] == poses.shape[0] - 1
        q = np.arange(1, poses.shape[0])
        assert np.allclose(batch.poses(np.full(q.size, k), q), poses[1:], atol=1e-9)
    # from ReedsSheppPath objects, a subset of samples of several words at once
    s, g = probs[0]
    from fsm_baseline.planning.reeds_shepp import reeds_shepp_paths

    paths = reeds_shepp_paths(s, g, RADIUS_M)
    batch = path_words(s, paths, 0.1)
    rows = np.arange(len(paths))
    q = np.minimum(5, batch.sizes)
    want = np.array([sample_path(s, p, 0.1)[0][int(n)] for p, n in zip(paths, q, strict=True)])
    assert np.allclose(batch.poses(rows, q), want, atol=1e-9)


def test_table_path_is_the_word_table_paths_gives() -> None:
    from fsm_baseline.planning.reeds_shepp import reeds_shepp_table, table_path

    s, g = (0.0, 0.0, 0.4), (12.0, -6.0, 2.5)
    table = reeds_shepp_table(np.array(s), np.array(g), RADIUS_M)
    for w in np.flatnonzero(np.isfinite(table.lengths[0])):
        only = table.paths(0, allowed=np.arange(table.lengths.shape[1]) == w)
        if only:
            assert table_path(table, 0, int(w)) == only[0]


def test_shortest_length_with_shared_terms_is_the_solvers_minimum() -> None:
    """reeds_shepp_length inlines the base solvers with their common terms computed once; it must
    give exactly the minimum over the solvers' words (degenerate goals included)."""
    from fsm_baseline.planning.reeds_shepp import _base_lengths, _shortest_unit, _to_unit_frame

    probs = _problems(400, seed=9)
    probs += [((0.0, 0.0, 0.0), (dx, 0.0, yaw)) for dx in (0.0, 1e-9, 0.5) for yaw in (0.0, math.pi, -math.pi / 2)]
    for s, g in probs:
        x, y, phi = _to_unit_frame(s, g, RADIUS_M)
        assert _shortest_unit(x, y, phi) == _base_lengths(x, y, phi)
