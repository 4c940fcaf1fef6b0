"""What the Intersection state hands the moving traffic check is what the plain forms give: the
vehicles in the ego's own lane, and the ego's clear times (remembered for the same path)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import cumulative_length, wrap_angle
from fsm_baseline.managers.traffic import ego_clear_times
from fsm_baseline.states.intersection import Intersection, same_lane_vehicles


def plain_same_lane_vehicles(ctx: SimpleNamespace, scene: SimpleNamespace) -> set[int]:
    out = set()
    for o in scene.objects:
        aligned = abs(wrap_angle(o.heading_error_rad)) < math.radians(35)
        if o.in_lane and aligned and (o.gap_m > 0 or o.gap_m < -scene.ego.length_m):
            out.add(o.obj.object_id)
    ego = scene.ego.pose
    c, s = math.cos(ego.yaw_rad), math.sin(ego.yaw_rad)
    for obj in ctx.snapshot.objects:
        dx, dy = obj.pose.x_m - ego.x_m, obj.pose.y_m - ego.y_m
        along, across = dx * c + dy * s, -dx * s + dy * c
        if along < 0 and abs(across) < 0.5 * scene.lane_width_m and \
                abs(wrap_angle(obj.pose.yaw_rad - ego.yaw_rad)) < math.radians(35):
            out.add(obj.object_id)
    return out


def test_same_lane_vehicles_are_the_plain_ones() -> None:
    rng = np.random.default_rng(9)
    for _ in range(300):
        ego = SimpleNamespace(pose=Pose2D(*rng.uniform(-20, 20, 2), float(rng.uniform(-math.pi, math.pi))),
                              length_m=4.8)
        objs = [TrackedObject(k, Pose2D(*(np.array([ego.pose.x_m, ego.pose.y_m]) + rng.normal(0, 8, 2)),
                                        ego.pose.yaw_rad + float(rng.choice([0.0, rng.normal(0, 0.7), math.pi]))), 3.0)
                for k in range(12)]
        on_route = [SimpleNamespace(obj=o, in_lane=bool(rng.random() < 0.6),
                                    heading_error_rad=float(rng.choice([0.0, math.radians(35), rng.normal(0, 1)])),
                                    gap_m=float(rng.choice([rng.uniform(-10, 20), -4.8, 0.0])))
                    for o in objs[:8]]
        scene = SimpleNamespace(objects=on_route, ego=ego, lane_width_m=float(rng.uniform(3.0, 4.5)))
        ctx = SimpleNamespace(snapshot=SimpleNamespace(objects=objs))
        assert same_lane_vehicles(ctx, scene) == plain_same_lane_vehicles(ctx, scene)


def test_clear_times_are_the_plain_ones_and_remembered_for_the_same_path() -> None:
    rng = np.random.default_rng(10)
    params = SimpleNamespace(max_accel_mps2=1.5, turn_speed_mps=4.5)
    state = SimpleNamespace(ctx=SimpleNamespace(params=params), _clear_memo=None)
    for _ in range(200):
        path = np.cumsum(rng.normal(0, 2, (int(rng.integers(2, 40)), 2)), axis=0)
        d_entry = float(rng.choice([rng.uniform(-5, 30), math.inf, -math.inf]))
        speed = float(rng.choice([0.0, rng.uniform(0, 8)]))
        s = cumulative_length(path)
        stations = s + max(d_entry, 0.0) if math.isfinite(d_entry) else s
        expected = ego_clear_times(stations, speed, 0.7 * params.max_accel_mps2, params.turn_speed_mps, 4.8)
        got = Intersection._clear_times(state, path, d_entry, speed, 4.8)  # type: ignore[arg-type]
        assert got.tobytes() == expected.tobytes()
        again = Intersection._clear_times(state, path.copy(), d_entry, speed, 4.8)  # type: ignore[arg-type]
        assert again is got
