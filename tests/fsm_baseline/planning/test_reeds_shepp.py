from __future__ import annotations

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
