"""The collision check stage's shortcuts give the low-level check's own answers.

Each piece against what it replaces: the numpy projection and prediction against the geometry
helpers and the shapely prediction, the disc-bounded overlaps against the full box test,
the stage's decision against ``LowLevelCollisionCheck.check``, and the whole stage in a closed
loop on the NQE map against a stage that hands every candidate object to ``check``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import cast

import numpy as np
import pytest

from annieway_gym.types import EgoState, Pose2D, TrackedObject, Trajectory, WorldSnapshot
from annieway_gym.world.geometry import FloatArray, project_on_polyline
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.context import PlannerContext
from fsm_baseline.planner import AnnieWayPlanner
from fsm_baseline.planning.collision_check import LowLevelCollisionCheck, _boxes, boxes_overlap
from fsm_baseline.planning.collision_check import predict_objects as shapely_predict
from fsm_baseline.planning.params import LowLevelCheckParams, VehicleParams
from fsm_baseline.safety import (
    CollisionCheckStage,
    LanePath,
    ObjectPrediction,
    predict_objects,
    project_many,
)
from tests.conftest import NQE_MDFS, NQE_RNDF
from tests.fsm_baseline.planner_loop import lane_traffic, run
from tests.fsm_baseline.safety_array_forms import (
    Boxes,
    TrajectoryOverlaps,
    covering_discs,
    overlap_survives_shifts,
)
from tests.fsm_baseline.safety_reference import random_path

TIMES = np.arange(0.0, 6.0 + 1e-9, 0.1)


def _centre_vehicle() -> VehicleParams:
    return VehicleParams(length_m=4.8, width_m=1.8, wheelbase_m=2.4, rear_overhang_m=2.4)


def test_lane_projection_is_the_geometry_helpers() -> None:
    rng = np.random.default_rng(1)
    lanes, points, expected = [], [], []
    for _ in range(200):
        path = random_path(rng, int(rng.integers(2, 40)))
        lane = LanePath.of(path)
        x, y = (float(v) for v in path[int(rng.integers(len(path)))] + rng.normal(0, 3, 2))
        dist, station, heading, _ = project_on_polyline(path, x, y)
        assert lane.project(x, y) == (dist, station, heading)
        lanes.append(lane)
        points.append((x, y))
        expected.append((dist, station, heading))
    assert project_many(lanes, points) == expected
    assert project_many(lanes[:1], points[:1]) == expected[:1]
    assert project_many([], []) == []


def test_numpy_prediction_matches_the_checks_prediction() -> None:
    rng = np.random.default_rng(2)
    objects, lanes = [], {}
    for k in range(60):
        path = random_path(rng, int(rng.integers(2, 30)))
        start = path[int(rng.integers(len(path)))] + rng.normal(0, 0.4, 2)
        accel = float(rng.choice([0.0, -1.5, 0.8]))
        speed = float(rng.choice([0.0, rng.uniform(-3, 12)]))
        objects.append(TrackedObject(k, Pose2D(float(start[0]), float(start[1]), float(rng.uniform(-3, 3))),
                                     speed, accel_mps2=accel))
        if k % 4:
            lanes[k] = path
    ours = predict_objects(objects, TIMES, lanes)
    theirs = shapely_predict(objects, TIMES, lanes)
    assert np.allclose(ours[..., :2], theirs[..., :2], rtol=0.0, atol=1e-9)
    yaw_error = np.abs(np.remainder(ours[..., 2] - theirs[..., 2] + math.pi, math.tau) - math.pi)
    assert float(yaw_error.max()) < 1e-6
    prepared = {k: LanePath.of(v) for k, v in lanes.items()}
    stations = {o.object_id: lane.locate(o.pose.x_m, o.pose.y_m) for o in objects
                if (lane := prepared.get(o.object_id)) is not None}
    assert np.array_equal(predict_objects(objects, TIMES, prepared, stations), ours)


def test_covering_discs_contain_every_point_of_their_rectangle() -> None:
    rng = np.random.default_rng(3)
    n = 500
    x, y, yaw = rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(-4, 4, n)
    hl, hw = rng.uniform(0.3, 4.0, n), rng.uniform(0.3, 4.0, n)
    cx, cy, radii = covering_discs(Boxes(x, y, yaw, hl, hw))
    u, w = rng.uniform(-1, 1, (2, n, 50))
    u[:, :4], w[:, :4] = [-1, 1, 1, -1], [-1, -1, 1, 1]  # the corners
    c, s = np.cos(yaw), np.sin(yaw)
    px = x[:, None] + c[:, None] * u * hl[:, None] - s[:, None] * w * hw[:, None]
    py = y[:, None] + s[:, None] * u * hl[:, None] + c[:, None] * w * hw[:, None]
    d = np.hypot(px[:, :, None] - cx[:, None, :], py[:, :, None] - cy[:, None, :])
    assert bool(np.all(d.min(axis=2) <= radii[:, None] + 1e-9))


class _Given:
    """Predicted footprints given directly (centres and headings (T, M)), in place of an ObjectPrediction."""

    def __init__(self, x: FloatArray, y: FloatArray, yaw: FloatArray) -> None:
        self.x, self.y, self.yaw = x, y, yaw


@pytest.mark.parametrize("seed", range(6))
def test_first_overlap_is_the_full_box_tests_first(seed: int) -> None:
    """Dense random scenes, many pairs just touching or just apart."""
    rng = np.random.default_rng(seed)
    t, m = 61, 12
    ex, ey, eyaw = np.cumsum(rng.uniform(0, 1, t)), rng.normal(0, 0.3, t), rng.normal(0, 0.2, t)
    ox = rng.uniform(-5, 70, (t, m))
    oy = rng.choice([-4.2, -3.9, -3.6, 3.6, 3.9, rng.uniform(-3, 3)], (t, m)) + rng.normal(0, 0.05, (t, m))
    oyaw = rng.choice([0.0, math.pi, math.pi / 2, rng.uniform(-3, 3)], (t, m))
    hl, hw = np.full(m, 2.4), np.full(m, 0.9)
    vehicle = VehicleParams(length_m=4.8, width_m=1.8, wheelbase_m=2.4, rear_overhang_m=2.4)
    traj = Trajectory(TIMES, ex, ey, eyaw, np.ones(t), np.zeros(t), np.zeros(t))
    ego_c = _boxes(ex, ey, eyaw, 2.7, 1.2)
    obj_c = _boxes(ox, oy, oyaw, hl[None, :], hw[None, :])
    full = boxes_overlap(ego_c[:, None], obj_c)
    given = cast(ObjectPrediction, _Given(ox, oy, oyaw))
    k, j = TrajectoryOverlaps(traj, TIMES, given, hl, hw, vehicle, 0.3).pairs((0.0,))[0]
    assert np.array_equal(np.argwhere(full), np.column_stack([k, j]))


def _straight(speed_mps: float, yaw: float = 0.0) -> Trajectory:
    t = np.arange(0.0, 6.0 + 1e-9, 0.2)
    s = speed_mps * t
    n = t.size
    return Trajectory(t, s * math.cos(yaw), s * math.sin(yaw), np.full(n, yaw), np.full(n, speed_mps),
                      np.zeros(n), np.zeros(n))


class _FullCheckStage(CollisionCheckStage):
    """The stage with its decision taken by ``LowLevelCollisionCheck.check`` on every candidate."""

    def _decide(self, traj: Trajectory, objects: list[TrackedObject], lanes: Mapping[int, LanePath],
                stations: Mapping[int, float], checker: LowLevelCollisionCheck, allow_shift: bool = True
                ) -> tuple[str, Trajectory, tuple[float | None, int | None]]:
        if not allow_shift:  # the free-space manoeuvres' stop-only check
            checker = LowLevelCollisionCheck(checker.vehicle, replace(checker.params, lateral_shifts_m=()))
        result = checker.check(traj, objects, {k: lane.path for k, lane in lanes.items()})
        return result.action, result.trajectory, (result.conflict_time_s, result.conflict_object_id)


def _same_decision(a: tuple[str, Trajectory, tuple[float | None, int | None]],
                   b: tuple[str, Trajectory, tuple[float | None, int | None]]) -> None:
    assert a[0] == b[0] and a[2] == b[2]
    for field in ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2"):
        assert np.allclose(getattr(a[1], field), getattr(b[1], field), rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_decision_is_the_checks_decision(seed: int) -> None:
    """Cars ahead, beside, oncoming and crossing a straight trajectory: keep, shift and stop all occur."""
    rng = np.random.default_rng(seed)
    params = LowLevelCheckParams()
    checker = LowLevelCollisionCheck(_centre_vehicle(), params)
    stage, full = CollisionCheckStage(params), _FullCheckStage(params)
    actions = set()
    for _ in range(60):
        traj = _straight(float(rng.uniform(2, 12)))
        objects, lanes = [], {}
        for k in range(int(rng.integers(1, 8))):
            kind = rng.integers(4)
            x = float(rng.uniform(5, 60))
            if kind == 0:  # ahead in the lane, maybe a little aside
                y, yaw, path = float(rng.choice([0.0, 1.9, -2.1, 2.6])), 0.0, None
            elif kind == 1:  # oncoming on the next lane
                y, yaw = float(rng.uniform(3.2, 4.5)), math.pi
                path = np.array([[x, y], [x - 80.0, y]])
            elif kind == 2:  # crossing
                y, yaw = float(rng.uniform(-30, -5)), math.pi / 2
                path = np.array([[x, y], [x, y + 60.0]])
            else:  # parked on the shoulder
                y, yaw, path = float(rng.uniform(1.9, 3.0)), 0.0, None
            speed = 0.0 if kind == 3 else float(rng.uniform(0, 8))
            objects.append(TrackedObject(k, Pose2D(x, y, yaw), speed))
            if path is not None:
                lanes[k] = LanePath.of(path)
        stations = {o.object_id: lane.locate(o.pose.x_m, o.pose.y_m) for o in objects
                    if (lane := lanes.get(o.object_id)) is not None}
        ours = stage._decide(traj, objects, lanes, stations, checker)
        _same_decision(ours, full._decide(traj, objects, lanes, stations, checker))
        actions.add(ours[0])
    assert actions == {"keep", "shift", "stop"}


def test_stage_in_closed_loop_agrees_with_the_full_check() -> None:
    """On the NQE map with vehicles on the lanes around the route, every cycle's result of the
    stage equals that of a stage handing every candidate object to ``check``."""
    graph = RoadGraph.from_files(NQE_RNDF, NQE_MDFS["c"])
    mission = read_mdf(NQE_MDFS["c"], graph.rndf).to_mission()
    cp0 = graph.nodes[graph.checkpoint_node[mission.checkpoints[0]]]
    start = Pose2D(cp0.x_m, cp0.y_m, cp0.heading_rad)
    world = lane_traffic(graph, start, seed=5, count=16, radius_m=120.0)

    fast, full = CollisionCheckStage(), _FullCheckStage()
    actions: list[str] = []

    def both(traj: Trajectory, snapshot: WorldSnapshot, ctx: PlannerContext) -> Trajectory:
        out = fast(traj, snapshot, ctx)
        ref = full(traj, snapshot, ctx)
        assert fast.last_action == full.last_action and fast.last_candidates == full.last_candidates
        for field in ("t_s", "x_m", "y_m", "yaw_rad", "v_mps"):
            assert np.allclose(getattr(out, field), getattr(ref, field), rtol=0.0, atol=1e-9)
        actions.append(fast.last_action)
        return out

    planner = AnnieWayPlanner(collision_check=both)
    result = run(graph, mission, start, world, duration_s=40.0, planner=planner)
    assert result.leaf[-1] != "Error" and len(actions) > 100
    assert sum(a != "keep" for a in actions) > 0


def test_the_stage_keeps_a_clear_trajectory_without_a_map_search() -> None:
    """Objects too far to reach the trajectory get no lane (the stage never looks them up)."""
    graph = RoadGraph.from_files(NQE_RNDF, NQE_MDFS["c"])
    ctx = PlannerContext(AnnieWayPlanner().params)
    ctx.graph = graph
    ctx.extras["active_states"] = ("AnnieWay", "Active", "Drive", "DriveOnLane")
    stage = CollisionCheckStage()
    ego = EgoState(Pose2D(0.0, 0.0, 0.0), 5.0)
    far = TrackedObject(1, Pose2D(80.0, 40.0, math.pi), 5.0)
    traj = _straight(5.0)
    assert stage(traj, WorldSnapshot(0.0, ego, (far,)), ctx) is traj
    assert stage.last_action == "keep" and stage.last_candidates == 0 and not stage._lanes


@pytest.mark.parametrize("seed", range(4))
def test_an_overlap_said_to_survive_shifts_survives_every_shift(seed: int) -> None:
    rng = np.random.default_rng(seed)
    shifts = np.concatenate([np.linspace(-0.75, 0.75, 31), [-0.75, 0.75]])
    said = 0
    for _ in range(300):
        ex, ey, eyaw = rng.normal(0, 1, 3)
        ox, oy = ex + rng.uniform(-6, 6), ey + rng.uniform(-4, 4)
        oyaw = float(rng.choice([eyaw, eyaw + math.pi / 2, rng.uniform(-3, 3)]))
        ego = Boxes(np.array([ex]), np.array([ey]), np.array([eyaw]), 2.7, 1.2)
        obj = Boxes(np.array([ox]), np.array([oy]), np.array([oyaw]), np.array([2.4]), np.array([0.9]))
        if not overlap_survives_shifts(ego, obj, 0.75):
            continue
        said += 1
        for d in shifts:
            e = _boxes(np.array([ex - math.sin(eyaw) * d]), np.array([ey + math.cos(eyaw) * d]), np.array([eyaw]),
                       2.7, 1.2)
            assert bool(boxes_overlap(e, _boxes(np.array([ox]), np.array([oy]), np.array([oyaw]), 2.4, 0.9))[0])
    assert said > 20
