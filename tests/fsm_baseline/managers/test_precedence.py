"""The 4-way precedence registry finds the stop line a vehicle waits at as the plain search over
every stop line does, for vehicles near the lines, on them, and far away."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import wrap_angle
from annieway_gym.world.road_graph import RoadGraph
from envs.maps import graph_from_text, intersection_rndf
from fsm_baseline.managers.precedence import PrecedenceRegistry


@pytest.fixture(scope="module")
def graph() -> RoadGraph:
    return graph_from_text(intersection_rndf("all_way_stop", 80.0), "<all-way stop>")


def plain_stop_line_of(registry: PrecedenceRegistry, obj: TrackedObject) -> int | None:
    for node_index in registry.intersection.stop_entries:
        node = registry.graph.nodes[node_index]
        fx = obj.pose.x_m + 0.5 * obj.length_m * math.cos(obj.pose.yaw_rad)
        fy = obj.pose.y_m + 0.5 * obj.length_m * math.sin(obj.pose.yaw_rad)
        if math.hypot(fx - node.x_m, fy - node.y_m) > registry.register_radius_m:
            continue
        if abs(wrap_angle(obj.pose.yaw_rad - node.heading_rad)) < math.radians(50):
            return node_index
    return None


def test_the_stop_line_is_that_of_the_plain_search(graph: RoadGraph) -> None:
    info = next(i for i in graph.intersections if i.stop_entries)
    registry = PrecedenceRegistry(graph, info, info.stop_entries[0], 4.0)
    rng = np.random.default_rng(8)
    found = 0
    objects = []
    for k in range(4000):
        node = graph.nodes[info.stop_entries[k % len(info.stop_entries)]]
        length = float(rng.uniform(3.5, 6.0))
        yaw = node.heading_rad + float(rng.choice([0.0, rng.normal(0, 0.6), math.radians(50), math.pi]))
        # the front on the line, near it, at the radius exactly, or anywhere
        offset = rng.choice([0.0, rng.normal(0, 3.0), 4.0, rng.uniform(-60, 60)])
        angle = float(rng.uniform(-math.pi, math.pi))
        fx, fy = node.x_m + offset * math.cos(angle), node.y_m + offset * math.sin(angle)
        pose = Pose2D(fx - 0.5 * length * math.cos(yaw), fy - 0.5 * length * math.sin(yaw), yaw)
        obj = TrackedObject(k, pose, 0.0, length_m=length)
        got = registry.stop_line_of(obj)
        assert got == plain_stop_line_of(registry, obj)
        found += got is not None
        objects.append(obj)
    assert found > 500
    # the batch form's box pre-test on the centres rules out only vehicles at no line
    assert registry.stop_lines_of(objects) == [registry.stop_line_of(o) for o in objects]
    none = PrecedenceRegistry(graph, dataclasses.replace(info, stop_entries=()), 0, 4.0)
    assert none.stop_line_of(TrackedObject(1, Pose2D(0.0, 0.0, 0.0), 0.0)) is None
    assert none.stop_lines_of([TrackedObject(1, Pose2D(0.0, 0.0, 0.0), 0.0)]) == [None]
