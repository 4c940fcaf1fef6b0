"""The compiled projection of objects onto the route ahead gives the floats of the numpy form it
replaced, bit for bit: points on vertices (two segments tie), repeated vertices, far points."""

from __future__ import annotations

import math

import numpy as np

from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline.scene.objects import _project, _segments
from tests.fsm_baseline.safety_reference import random_path


def _numpy_project(line: FloatArray, stations: FloatArray, points: FloatArray
                   ) -> tuple[list[float], list[float], list[float]]:
    """``objects._project`` as it was: (points x segments) arrays, then the nearest segment's floats
    (its squared lengths' dot product written out)."""
    a = line[:-1]
    seg = line[1:] - a
    seg_len2 = np.maximum(seg[:, 0] * seg[:, 0] + seg[:, 1] * seg[:, 1], 1e-12)  # (einsum may fuse a multiply-add)
    ax, ay, sx, sy = a[:, 0], a[:, 1], seg[:, 0], seg[:, 1]
    px, py = points[:, 0:1], points[:, 1:2]
    t = np.minimum(np.maximum(((px - ax) * sx + (py - ay) * sy) / seg_len2, 0.0), 1.0)
    ex, ey = px - (ax + t * sx), py - (ay + t * sy)
    dist = np.hypot(ex, ey)
    j = dist.argmin(axis=1)
    rows = np.arange(len(points))
    seg_len, heading = np.sqrt(seg_len2).tolist(), np.arctan2(sy, sx).tolist()
    station, offset, head = [], [], []
    for k, i in enumerate(j.tolist()):
        station.append(float(stations[i]) + float(t[k, i]) * seg_len[i])
        offset.append(math.copysign(float(dist[rows[k], i]), float(sx[i] * ey[k, i] - sy[i] * ex[k, i])))
        head.append(heading[i])
    return station, offset, head


def test_projection_is_the_array_form() -> None:
    rng = np.random.default_rng(41)
    for _ in range(300):
        line = random_path(rng, int(rng.integers(2, 60)))
        stations = cumulative_length(line)
        n = int(rng.integers(1, 15))
        points = line[rng.integers(0, len(line), n)] + rng.normal(0.0, 4.0, (n, 2)) * (rng.random((n, 1)) < 0.7)
        got = _project(_segments(line), stations, points)
        expected = _numpy_project(line, stations, points)
        for a, b in zip(got, expected, strict=True):
            assert np.array_equal(np.array(a).view(np.int64), np.array(b).view(np.int64))
