"""Scalar (Python float) versions of small array kernels against the array forms they replace."""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from typing import Any

import numpy as np
import pytest

from annieway_gym import control
from envs.road_builder import GraphLane
from envs.traffic import _box, _corners, boxes_overlap, corners_overlap


@pytest.mark.parametrize("seed", range(3))
def test_corner_overlap_decides_as_the_box_test(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for k in range(3000):
        far = 1000.0 * rng.uniform(-1, 1, 2) if k % 3 == 0 else np.zeros(2)
        a = (*(far + rng.uniform(-3, 3, 2)), rng.uniform(-4, 4), rng.uniform(3, 6), rng.uniform(1.5, 2.5))
        if k % 5 == 0:  # touching along an edge: the doubtful cases go to the array test
            b = (a[0] + np.cos(a[2]) * a[3], a[1] + np.sin(a[2]) * a[3], a[2], a[3], a[4])
        else:
            b = (*(far + rng.uniform(-6, 6, 2)), rng.uniform(-4, 4), rng.uniform(3, 6), rng.uniform(1.5, 2.5))
        ca, cb = _corners(*map(float, a)), _corners(*map(float, b))
        assert np.array(ca).tolist() == _box(*map(float, a)).tolist()
        assert corners_overlap(ca, cb) == bool(boxes_overlap(_box(*map(float, a)), _box(*map(float, b))))


def _local_xy_array(lane: GraphLane, x: float, y: float) -> tuple[float, float]:
    """The array form of ``GraphLane.local_xy``."""
    sx, sy = lane._sx, lane._sy
    rx, ry = x - lane._ax, y - lane._ay
    t = (rx * sx + ry * sy) / lane._l2
    tc = np.minimum(np.maximum(t, 0.0), 1.0)
    ex, ey = rx - sx * tc, ry - sy * tc
    i = int((ex * ex + ey * ey).argmin())
    ln = math.sqrt(lane._l2_list[i])
    ti = float(t[i]) if i in (0, len(lane._l2_list) - 1) else float(tc[i])
    return lane.cum_list[i] + ti * ln, (float(sx[i]) * float(ry[i]) - float(sy[i]) * float(rx[i])) / ln


def test_lane_local_xy_matches_the_array_form() -> None:
    rng = np.random.default_rng(0)
    u = np.linspace(0.0, 1.0, 30)
    pts = np.stack([60.0 * u, 15.0 * np.sin(3.0 * u)], axis=1)
    pts[10] = pts[11]  # a repeated vertex
    lane = GraphLane(pts, 3.5, 0)
    for x, y in rng.uniform(-20, 80, (2000, 2)):
        assert lane.local_xy(float(x), float(y)) == _local_xy_array(lane, float(x), float(y))
    for x, y in pts.tolist():  # on the vertices: ties between neighbouring segments
        assert lane.local_xy(x, y) == _local_xy_array(lane, x, y)


def _project_array(line: Any, heading: list[float], s_m: list[float], qx: float, qy: float,
                   window: tuple[float, float]) -> tuple[int, float, float, float]:
    """The array form of the controller's windowed projection (segment, fraction, s, lateral)."""
    lo, hi = bisect_left(line.s_hi, window[0]), bisect_right(line.s_lo, window[1])
    if lo >= hi:
        lo, hi = 0, line.count
    ax, ay, dx, dy = line.ax[lo:hi], line.ay[lo:hi], line.dx[lo:hi], line.dy[lo:hi]
    t = np.minimum(np.maximum(((qx - ax) * dx + (qy - ay) * dy) / line.length_sq[lo:hi], line.t_lo[lo:hi]),
                   line.t_hi[lo:hi])
    off_x, off_y = qx - (ax + dx * t), qy - (ay + dy * t)
    k = int((off_x * off_x + off_y * off_y).argmin())
    tk, ex, ey = float(t[k]), float(off_x[k]), float(off_y[k])
    i = line.index[lo + k]
    seg_len = math.sqrt(float(line.length_sq[lo + k]))
    ux, uy = float(dx[k]) / seg_len, float(dy[k]) / seg_len
    h = heading[i]
    if ux * math.cos(h) + uy * math.sin(h) < 0.0:
        ux, uy = -ux, -uy
    return (i, min(max(tk, 0.0), 1.0), s_m[i] + tk * (s_m[i + 1] - s_m[i]), ux * ey - uy * ex)


def test_controller_projection_matches_the_array_form() -> None:
    rng = np.random.default_rng(1)
    u = np.linspace(0.0, 1.0, 80)
    x, y = 70.0 * u, 10.0 * np.sin(4.0 * u)
    x[30:33] = x[30]  # a wait: repeated points
    y[30:33] = y[30]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    heading = np.arctan2(np.gradient(y), np.gradient(x)).tolist()
    line = control._Polyline(x, y, s)
    for qx, qy, w0 in rng.uniform([-10, -15, -20], [80, 25, 80], (2000, 3)).tolist():
        window = (w0, w0 + 20.0)
        got = control._project(line, heading, s.tolist(), qx, qy, window, 1)
        assert tuple(got) == _project_array(line, heading, s.tolist(), qx, qy, window)


@pytest.mark.parametrize("seed", range(3))
def test_linspace_and_unwrap_are_numpys(seed: int) -> None:
    from envs.actions import _linspace, _unwrap

    rng = np.random.default_rng(seed)
    for _ in range(500):
        a = float(rng.uniform(-100, 300))
        b = a + float(rng.choice([0.0, 1e-3, rng.uniform(0, 200)]))
        n = int(rng.integers(2, 120))
        assert _linspace(a, b, n).tobytes() == np.linspace(a, b, n).tobytes()
        h = np.cumsum(rng.normal(0, 0.3, n)) * rng.choice([1.0, 10.0])  # with and without jumps of pi
        h[rng.integers(n)] = -0.0
        if rng.random() < 0.3:
            h = (h + math.pi) % (2 * math.pi) - math.pi
        assert _unwrap(h).tobytes() == np.unwrap(h).tobytes()


@pytest.mark.parametrize("seed", range(3))
def test_lane_scan_on_long_lanes_is_the_array_form(seed: int) -> None:
    """``local_xy`` on long lanes (the compiled scan) against the array form: curls, doubling back (exact
    ties) and grid points included."""
    rng = np.random.default_rng(seed)
    for shape in range(40):
        n = int(rng.integers(14, 80))
        u = np.linspace(0.0, 1.0, n)
        if shape % 3 == 0:
            a = rng.uniform(3, 9) * u
            pts = np.column_stack([10.0 * np.cos(a), 10.0 * np.sin(a)])
        elif shape % 3 == 1:
            pts = np.column_stack([np.concatenate([np.arange(n // 2), np.arange(n - n // 2)[::-1]]), np.zeros(n)])
        else:
            pts = np.cumsum(rng.integers(-1, 2, (n, 2)), axis=0).astype(float)
            pts[:, 0] += np.arange(n)  # no zero-length segments
        lane = GraphLane(pts.astype(float), 3.6, 0)
        for _ in range(40):
            x, y = (float(v) for v in pts[rng.integers(n)] + rng.normal(0, 2, 2))
            if rng.random() < 0.3:
                x, y = float(np.round(x)), float(np.round(y))
            assert lane.local_xy(x, y) == _local_xy_array(lane, x, y)
