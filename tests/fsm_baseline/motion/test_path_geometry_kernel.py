"""``PathGeometry.of``'s compiled form gives the floats of its numpy form, bit for bit: random
polylines with sharp turns, U-turns (heading steps of pi and more), repeated vertices, 3 to 4 vertices
(no smoothing) and long ones."""

from __future__ import annotations

import math

import numpy as np

from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline.motion.paths import PathGeometry, _curvature, unwrap_rad


def _bits(a: FloatArray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _smoothed(k: FloatArray) -> FloatArray:
    """``paths._curvature``'s smoothing, ``np.convolve`` with five fifths over the edge-padded values,
    as the running sum of the five products in Python floats (numpy's dot of five terms sums them so
    here; a BLAS on another CPU may fuse them into multiply-adds)."""
    padded = [k[0], k[0], *k.tolist(), k[-1], k[-1]]
    out = []
    for i in range(len(k)):
        total = 0.0
        for j in range(5):
            total += padded[i + j] * (1.0 / 5.0)
        out.append(total)
    return np.array(out)


def _numpy_geometry(points: FloatArray) -> tuple[FloatArray, ...]:
    """``PathGeometry.of`` as it was (the segments' headings by the C library's atan2, as the kernel
    takes them: numpy may vectorise arctan2 on AVX-512 CPUs; the smoothing as :func:`_smoothed`)."""
    stations = cumulative_length(points)
    d = np.diff(points, axis=0)
    heading = unwrap_rad(np.array([math.atan2(b, a) for a, b in d.tolist()]))
    ds = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)
    k_seg = np.diff(heading) / (0.5 * (ds[1:] + ds[:-1]))
    k = np.concatenate([k_seg[:1], k_seg, k_seg[-1:]])
    return stations, _smoothed(k) if len(k) >= 5 else k, heading, 0.5 * (stations[1:] + stations[:-1])


def test_the_smoothing_reference_is_the_curvature_form_here() -> None:
    """On this machine's numpy the reference's smoothing is ``_curvature``'s (a check of the reference)."""
    rng = np.random.default_rng(52)
    points = _polyline(rng)
    d = np.diff(points, axis=0)
    heading = unwrap_rad(np.array([math.atan2(b, a) for a, b in d.tolist()]))
    assert np.allclose(_numpy_geometry(points)[1], _curvature(d, heading), rtol=0.0, atol=1e-12)


def _polyline(rng: np.random.Generator) -> FloatArray:
    n = int(rng.integers(3, 80))
    turn = rng.normal(0.0, rng.choice([0.05, 0.5, 1.5]), n - 1)
    if rng.random() < 0.3:
        turn[int(rng.integers(n - 1))] = rng.choice([math.pi, -math.pi, 3.5, -3.5])  # a U-turn
    step = rng.uniform(0.0, 3.0, n - 1)
    step[rng.random(n - 1) < 0.05] = 0.0  # repeated vertices
    heading = np.cumsum(turn) + rng.uniform(-math.pi, math.pi)
    d = np.column_stack([np.cos(heading) * step, np.sin(heading) * step])
    return np.vstack([[0.0, 0.0], np.cumsum(d, axis=0)]) + rng.uniform(-500.0, 500.0, 2)


def test_path_geometry_is_the_numpy_form() -> None:
    rng = np.random.default_rng(51)
    for _ in range(500):
        points = _polyline(rng)
        g = PathGeometry.of(points)
        stations, curvature, heading, mids = _numpy_geometry(points)
        assert g.seg_heading is not None and g.mids is not None
        for got, expected in ((g.stations, stations), (g.curvature, curvature), (g.seg_heading, heading),
                              (g.mids, mids), (g.x_m, points[:, 0]), (g.y_m, points[:, 1])):
            assert np.array_equal(_bits(got), _bits(expected))
