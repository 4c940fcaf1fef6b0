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
