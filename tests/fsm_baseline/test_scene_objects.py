"""Objects on the route: the bounding-box shortcut leaves the projected scene as it was."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import cumulative_length
from fsm_baseline.scene.objects import ObjectOnRoute, objects_on_route, project_points
from fsm_baseline.scene.route_tracker import RouteAhead


def _every_object(ahead: RouteAhead, objects: list[TrackedObject], lane_width_m: float, front_m: float,
                  margin_m: float = 0.3, max_offset_m: float = 12.0) -> list[ObjectOnRoute]:
    """All objects projected, then filtered: what ``objects_on_route`` must return."""
    pts = np.array([[o.pose.x_m, o.pose.y_m] for o in objects])
    station, offset, heading = project_points(ahead, pts)
    out = []
    for k, obj in enumerate(objects):
        if abs(offset[k]) > max_offset_m or station[k] >= ahead.length_m + obj.length_m:
            continue
        err = math.remainder(obj.pose.yaw_rad - float(heading[k]), math.tau)
        half_extent = 0.5 * (abs(math.sin(err)) * obj.length_m + abs(math.cos(err)) * obj.width_m)
        in_lane = abs(float(offset[k])) - half_extent < 0.5 * lane_width_m - margin_m
        along_half = 0.5 * (abs(math.cos(err)) * obj.length_m + abs(math.sin(err)) * obj.width_m)
        out.append(ObjectOnRoute(obj, float(station[k]), float(offset[k]), err,
                                 float(station[k]) - along_half - front_m, bool(in_lane),
                                 obj.speed_mps * math.cos(err)))
    out.sort(key=lambda o: o.gap_m)
    return out


@pytest.mark.parametrize("seed", range(5))
def test_objects_on_route_equals_projecting_every_object(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(40):
        s = np.linspace(0.0, float(rng.uniform(5, 150)), int(rng.integers(1, 120)))
        line = np.column_stack([s, float(rng.uniform(-10, 10)) * np.sin(s / 20.0)])
        ahead = RouteAhead(0, line, cumulative_length(line), np.zeros(len(line), dtype=int), 0.0)
        objects = [TrackedObject(k, Pose2D(float(rng.uniform(-30, 180)), float(rng.uniform(-40, 40)),
                                           float(rng.uniform(-3, 3))), float(rng.uniform(-5, 10)))
                   for k in range(int(rng.integers(1, 25)))]
        got = objects_on_route(ahead, objects, 3.6, 2.4)
        assert got == _every_object(ahead, objects, 3.6, 2.4)
    assert objects_on_route(ahead, [], 3.6, 2.4) == []


def _project_points_3d(ahead: RouteAhead, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``project_points`` on (points x segments x 2) arrays: the form it replaces, which it must equal."""
    line = ahead.polyline
    if len(line) < 2:
        d = points - line[0]
        return np.zeros(len(points)), np.hypot(d[:, 0], d[:, 1]), np.zeros(len(points))
    a = line[:-1]
    seg = line[1:] - a
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    rel = points[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nmk,mk->nm", rel, seg) / seg_len2, 0.0, 1.0)
    closest = a[None, :, :] + t[:, :, None] * seg[None, :, :]
    dist = np.hypot(points[:, None, 0] - closest[:, :, 0], points[:, None, 1] - closest[:, :, 1])
    j = np.argmin(dist, axis=1)
    rows = np.arange(len(points))
    seg_j = seg[j]
    station = ahead.stations[j] + t[rows, j] * np.sqrt(seg_len2[j])
    cross = seg_j[:, 0] * (points[:, 1] - closest[rows, j, 1]) - seg_j[:, 1] * (points[:, 0] - closest[rows, j, 0])
    return station, np.copysign(dist[rows, j], cross), np.arctan2(seg_j[:, 1], seg_j[:, 0])


def _random_line(rng: np.random.Generator) -> np.ndarray:
    n = int(rng.integers(1, 200))
    kind = rng.random()
    if kind < 0.3:  # a lane-like curve, map-sized coordinates
        s = np.linspace(0.0, float(rng.uniform(1, 200)), n)
        line = np.column_stack([s, float(rng.uniform(-10, 10)) * np.sin(s / 20.0)]) + rng.uniform(-3e3, 3e3, 2)
    elif kind < 0.6:  # a random walk with zero-length segments
        line = np.cumsum(rng.normal(0, 2, (n, 2)), axis=0)
        if n > 4:
            line[2] = line[1]
            line[-1] = line[-2]
    else:  # a grid: many segments equally near a point
        line = np.round(np.cumsum(rng.integers(-1, 2, (n, 2)), axis=0).astype(float))
    return line


@pytest.mark.parametrize("seed", range(4))
def test_project_points_equals_the_broadcast_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(150):
        line = _random_line(rng)
        if rng.random() < 0.5:
            line.flags.writeable = False  # kept per array: the kept form must give the same
        ahead = RouteAhead(0, line, cumulative_length(line), np.zeros(len(line), dtype=int), 0.0)
        n = int(rng.integers(0, 25))
        points = np.concatenate([line[rng.integers(0, len(line), n // 3)],  # on vertices: ties, zero offsets
                                 np.round(rng.uniform(-5, 5, (n // 3, 2))),
                                 line.mean(axis=0) + rng.normal(0, 20, (n - 2 * (n // 3), 2))])
        for _ in range(2):
            got, ref = project_points(ahead, points), _project_points_3d(ahead, points)
            for g, r in zip(got, ref, strict=True):
                assert g.dtype == r.dtype and g.tobytes() == r.tobytes()
