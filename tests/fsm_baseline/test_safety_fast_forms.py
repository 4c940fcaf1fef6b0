"""The collision check stage's faster pieces give the floats (or the pairs) of the forms they replace.

Each against its earlier form in :mod:`tests.fsm_baseline.safety_reference`, bit for bit, on random
cases and on ties: stations exactly at vertices and at the ends, repeated vertices, coordinates of
-0.0, points on a path's first vertex, rectangles just touching or just apart.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.types import Pose2D, TrackedObject, Trajectory
from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline.planning.collision_check import LowLevelCollisionCheck, _boxes, boxes_overlap
from fsm_baseline.planning.params import LowLevelCheckParams, VehicleParams
from fsm_baseline.safety import (
    LanePath,
    ObjectPrediction,
    _until_stop_line,
    predict_objects,
    project_many,
)
from tests.fsm_baseline import safety_reference as ref
from tests.fsm_baseline.safety_array_forms import (
    Boxes,
    TrajectoryOverlaps,
    overlap_survives_shifts,
    unwrapped,
)

TIMES = np.arange(0.0, 6.0 + 1e-9, 0.1)


def _bits(a: FloatArray) -> np.ndarray:
    """The bytes of the floats: equal only if bit for bit equal (the sign of a zero included)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def test_locate_on_the_first_vertex_and_projections_of_vertices() -> None:
    rng = np.random.default_rng(12)
    lanes, points = [], []
    for _ in range(100):
        lane = LanePath.of(ref.random_path(rng, int(rng.integers(2, 30))))
        assert lane.locate(*lane.path[0]) == lane.project(*lane.path[0])[1] == 0.0
        k = int(rng.integers(len(lane.path)))
        lanes.append(lane)
        points.append((float(lane.path[k, 0]), float(lane.path[k, 1])))  # ties between two segments
    assert project_many(lanes, points) == [lane.project(*p) for lane, p in zip(lanes, points, strict=True)]


def _objects(rng: np.random.Generator, n: int) -> tuple[list[TrackedObject], dict[int, FloatArray]]:
    objects, lanes = [], {}
    for k in range(n):
        path = ref.random_path(rng, int(rng.integers(2, 30)))
        on_first = rng.random() < 0.3
        start = path[0] if on_first else path[int(rng.integers(len(path)))] + rng.normal(0, 0.4, 2)
        accel = float(rng.choice([0.0, -1.5, -6.0, 0.8]))
        speed = float(rng.choice([0.0, rng.uniform(-3, 12), rng.uniform(0.3, 8)]))
        objects.append(TrackedObject(k, Pose2D(float(start[0]), float(start[1]), float(rng.uniform(-3, 3))),
                                     speed, accel_mps2=accel))
        if k % 4:
            lanes[k] = path
    return objects, lanes


@pytest.mark.parametrize("seed", range(4))
def test_prediction_is_the_per_object_interpolation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(20):
        objects, raw = _objects(rng, int(rng.integers(1, 12)))
        expected = ref.predict_objects(objects, TIMES, raw)
        assert np.array_equal(_bits(predict_objects(objects, TIMES, raw)), _bits(expected))
        lanes = {k: LanePath.of(v) for k, v in raw.items()}
        stations = {o.object_id: lane.locate(o.pose.x_m, o.pose.y_m) for o in objects
                    if (lane := lanes.get(o.object_id)) is not None}
        first = ObjectPrediction(objects, TIMES, lanes, stations)
        again = ObjectPrediction(objects, TIMES, lanes, stations, first.tables)  # the tables used again
        assert not lanes or again.tables is first.tables
        for pred in (first, again):
            got = np.stack([pred.x, pred.y, pred.yaw], axis=-1)
            assert np.array_equal(_bits(got), _bits(ref.predict_objects(objects, TIMES, lanes, stations)))
    assert predict_objects([], TIMES).shape == (len(TIMES), 0, 3)


def test_corners_are_the_corner_by_corner_form() -> None:
    rng = np.random.default_rng(18)
    x, y, yaw = rng.uniform(-50, 50, (3, 61, 7))
    for hl, hw in ((2.7, 1.2), (rng.uniform(1, 3, (1, 7)), rng.uniform(0.5, 1, (1, 7))),
                   (rng.uniform(1, 3, (61, 7)), 0.9)):
        assert np.array_equal(_bits(_boxes(x, y, yaw, hl, hw)), _bits(ref.boxes(x, y, yaw, hl, hw)))
    assert np.array_equal(_bits(_boxes(x[:, 0], y[:, 0], yaw[:, 0], 2.4, 0.9)),
                          _bits(ref.boxes(x[:, 0], y[:, 0], yaw[:, 0], 2.4, 0.9)))


def test_box_test_is_the_axis_by_axis_test() -> None:
    rng = np.random.default_rng(13)
    t, m = 61, 9
    ex, ey, eyaw = np.cumsum(rng.uniform(0, 1, t)), rng.normal(0, 0.3, t), rng.normal(0, 0.2, t)
    ox = ex[:, None] + rng.uniform(-6, 6, (t, m))
    oy = rng.choice([-3.6, -3.0, -2.1, 2.1, 3.0, 3.6], (t, m)) + rng.normal(0, 1e-9, (t, m))  # just touching
    oyaw = rng.choice([0.0, math.pi, math.pi / 2, rng.uniform(-3, 3)], (t, m))
    ego = _boxes(ex, ey, eyaw, 2.7, 1.2)[:, None]
    obj = _boxes(ox, oy, oyaw, np.full(m, 2.4), np.full(m, 0.9))
    got, expected = boxes_overlap(ego, obj), ref.boxes_overlap(ego, obj)
    assert got.shape == expected.shape == (t, m)
    assert np.array_equal(got, expected) and 0 < int(got.sum()) < t * m


def _traj(rng: np.random.Generator) -> Trajectory:
    t = np.arange(0.0, 6.0 + 1e-9, 0.2)
    speed = float(rng.choice([0.0, rng.uniform(0.5, 12)]))
    yaw = np.cumsum(rng.normal(0, 0.05, t.size)) + rng.uniform(-3, 3)
    if rng.random() < 0.2:
        yaw[t.size // 2:] += rng.choice([-2.0, 2.0]) * math.pi  # wrapped headings
    step = speed * 0.2
    x = np.concatenate([[0.0], np.cumsum(np.cos(yaw[:-1]) * step)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(yaw[:-1]) * step)])
    v = np.full(t.size, speed) * np.linspace(1.0, rng.choice([0.0, 1.0]), t.size)
    return Trajectory(t, x, y, yaw, v, np.zeros(t.size), np.zeros(t.size))


def test_stop_profile_is_the_elementwise_loop() -> None:
    rng = np.random.default_rng(14)
    params = LowLevelCheckParams()
    check = LowLevelCollisionCheck(params=params)
    for _ in range(200):
        traj = _traj(rng)
        conflict = float(rng.choice([0.0, rng.uniform(0, 6), 6.0]))
        got, expected = check.stop_profile(traj, conflict), ref.stop_profile(params, traj, conflict)
        for field in ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm"):
            assert np.array_equal(_bits(getattr(got, field)), _bits(getattr(expected, field)))


def test_unwrapped_is_np_unwrap() -> None:
    rng = np.random.default_rng(15)
    cases = [np.array([0.3]), np.array([-0.0, 0.0, -0.0]), np.array([0.0, math.pi, 0.0]),
             np.array([0.0, -math.pi, 0.0]), np.array([3.1, -3.1, 3.1])]
    cases += [np.cumsum(rng.normal(0, rng.choice([0.05, 1.0, 3.0]), int(rng.integers(2, 40)))) for _ in range(300)]
    for yaw in cases:
        assert np.array_equal(_bits(unwrapped(yaw)), _bits(np.unwrap(yaw)))


def test_stop_line_cut_is_the_full_measure() -> None:
    rng = np.random.default_rng(16)
    for _ in range(300):
        path = ref.random_path(rng, int(rng.integers(2, 40)))
        stops = np.vstack([path[rng.integers(len(path), size=int(rng.integers(0, 3)))] + rng.normal(0, 1.5, (1, 2)),
                           rng.uniform(-200, 200, (int(rng.integers(0, 30)), 2))])
        expected = ref._until_stop_line(path, stops)
        assert np.array_equal(_until_stop_line(path, stops), expected)
        assert np.array_equal(_until_stop_line(path, stops, cumulative_length(path)), expected)


def _overlap_scene(rng: np.random.Generator, vehicle: VehicleParams
                   ) -> tuple[Trajectory, ObjectPrediction, FloatArray, FloatArray]:
    traj = _traj(rng)
    objects, lanes = [], {}
    for k in range(int(rng.integers(0, 9))):
        i = int(rng.integers(len(traj.t_s)))
        side = float(rng.choice([0.0, 2.1, -2.1, 3.0, -3.3, rng.uniform(-6, 6)]))
        x = float(traj.x_m[i] - math.sin(traj.yaw_rad[i]) * side)
        y = float(traj.y_m[i] + math.cos(traj.yaw_rad[i]) * side)
        yaw = float(traj.yaw_rad[i] + rng.choice([0.0, math.pi, math.pi / 2, rng.uniform(-3, 3)]))
        speed = float(rng.choice([0.0, rng.uniform(0.5, 8)]))
        objects.append(TrackedObject(k, Pose2D(x, y, yaw), speed, length_m=float(rng.uniform(3.5, 5.5)),
                                     width_m=float(rng.uniform(1.6, 2.2))))
        if rng.random() < 0.6:
            lanes[k] = LanePath.of(np.array([[x, y], [x + 60 * math.cos(yaw), y + 60 * math.sin(yaw)]]))
    pred = ObjectPrediction(objects, TIMES, lanes)
    hl = np.array([0.5 * o.length_m for o in objects])
    hw = np.array([0.5 * o.width_m for o in objects])
    return traj, pred, hl, hw


@pytest.mark.parametrize("offset_m", [0.0, 1.3])
def test_overlaps_are_the_full_box_tests(offset_m: float) -> None:
    """Every pair of every shift, in row-major order, that the check's box test on all pairs finds."""
    rng = np.random.default_rng(17)
    params = LowLevelCheckParams()
    vehicle = VehicleParams(length_m=4.8, width_m=1.8, wheelbase_m=2.8, rear_overhang_m=2.4 - offset_m)
    check = LowLevelCollisionCheck(vehicle, params)
    shifts = (0.0, *params.lateral_shifts_m)
    found = 0
    for _ in range(150):
        traj, pred, hl, hw = _overlap_scene(rng, vehicle)
        scene = TrajectoryOverlaps(traj, TIMES, pred, hl, hw, vehicle, params.object_margin_m)
        obj = _boxes(pred.x, pred.y, pred.yaw, hl[None, :], hw[None, :])
        batched = scene.pairs(shifts)
        for n, shift in enumerate(shifts):
            full = boxes_overlap(check._ego_boxes(traj, TIMES, shift)[:, None], obj)
            k, m = np.nonzero(full)
            for got in (batched[n], scene.pairs((shift,))[0]):
                assert np.array_equal(got[0], k) and np.array_equal(got[1], m)
            found += len(k)
    assert found > 100


@pytest.mark.parametrize("seed", range(3))
def test_overlap_survives_shifts_is_the_footprint_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    said = 0
    for _ in range(300):
        n = int(rng.integers(1, 5))
        ex, ey, eyaw = rng.normal(0, 1, (3, n))
        ox, oy = ex + rng.uniform(-6, 6, n), ey + rng.uniform(-4, 4, n)
        oyaw = np.where(rng.random(n) < 0.5, eyaw, rng.uniform(-3, 3, n))
        hl, hw = rng.uniform(2.0, 2.8, n), rng.uniform(0.8, 1.0, n)
        ego_fp = ref.Footprints(ex, ey, eyaw, 2.7, 1.2)
        obj_fp = ref.Footprints(ox[None, :], oy[None, :], oyaw[None, :], hl[None, :], hw[None, :])
        k, m = np.zeros(n, dtype=np.int64), np.arange(n)  # every object against the ego's first footprint
        expected = ref.overlap_survives_shifts(ego_fp, obj_fp, k, m, 0.75)
        got = overlap_survives_shifts(Boxes(ex[k], ey[k], eyaw[k], 2.7, 1.2), Boxes(ox, oy, oyaw, hl, hw), 0.75)
        assert got == expected
        said += got
    assert said > 10
