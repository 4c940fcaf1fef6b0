"""The collision check's compiled loops give what the array forms they replaced give.

``decide`` against the array-form decision (:mod:`tests.fsm_baseline.safety_array_forms`, itself
tested against the check's box test on every pair), pair for pair; the projections, the ego's
samples and the reach filter against their numpy forms, bit for bit; on random scenes with ties
(points on vertices, repeated vertices, wrapped headings, times beyond the trajectory's end).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline import kernels, safety_kernels
from fsm_baseline.geometry_kernels import surely_farther
from fsm_baseline.planning.params import LowLevelCheckParams, VehicleParams
from fsm_baseline.safety import BOUND_EPS_M, STOP_LINE_RADIUS_M, LanePath, _until_stop_line
from tests.fsm_baseline.safety_array_forms import decision, unwrapped
from tests.fsm_baseline.safety_reference import random_path
from tests.fsm_baseline.test_safety_fast_forms import TIMES, _overlap_scene, _traj


def _bits(a: FloatArray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _numpy_project(lane: LanePath, x_m: float, y_m: float) -> tuple[float, float, float]:
    """``LanePath.project`` as it was in numpy (its two-term dot products written out: ``einsum`` may
    fuse them into one multiply-add on some CPUs, the kernels never do)."""
    p = np.array([x_m, y_m])
    a = lane.path[:-1]
    seg = lane.path[1:] - a
    seg_len2 = np.maximum(seg[:, 0] * seg[:, 0] + seg[:, 1] * seg[:, 1], 1e-12)
    r = p - a
    t = np.minimum(np.maximum((r[:, 0] * seg[:, 0] + r[:, 1] * seg[:, 1]) / seg_len2, 0.0), 1.0)
    closest = a + seg * t[:, None]
    dist = np.hypot(*(p - closest).T)
    i = int(np.argmin(dist))
    station = float(lane.stations[i] + t[i] * math.sqrt(seg_len2[i]))
    return float(dist[i]), station, math.atan2(seg[i, 1], seg[i, 0])


def test_lane_projection_is_the_array_form() -> None:
    rng = np.random.default_rng(31)
    for _ in range(300):
        lane = LanePath.of(random_path(rng, int(rng.integers(2, 40))))
        k = int(rng.integers(len(lane.path)))
        for x, y in ((float(lane.path[k, 0]), float(lane.path[k, 1])),  # on a vertex: two segments tie
                     tuple(lane.path[k] + rng.normal(0.0, 3.0, 2))):
            got = lane.project(x, y)
            assert np.array_equal(_bits(np.array(got)), _bits(np.array(_numpy_project(lane, x, y))))


@pytest.mark.parametrize(("offset_m", "shifts"), [(0.0, True), (0.0, False), (1.3, True)])
def test_decision_is_the_array_form_decision(offset_m: float, shifts: bool) -> None:
    """The first overlap, and the first free shift unless an overlap survives every shift."""
    rng = np.random.default_rng(32)
    params = LowLevelCheckParams()
    vehicle = VehicleParams(length_m=4.8, width_m=1.8, wheelbase_m=2.8, rear_overhang_m=2.4 - offset_m)
    shifts_m = params.lateral_shifts_m if shifts else ()
    e_hl, e_hw = 0.5 * vehicle.length_m + params.object_margin_m, 0.5 * vehicle.width_m + params.object_margin_m
    seen = set()
    for _ in range(400):
        traj, pred, hl, hw = _overlap_scene(rng, vehicle)
        expected = decision(traj, TIMES, pred, hl, hw, vehicle, params.object_margin_m, shifts_m)
        x, y, yaw, plain = safety_kernels.ego_samples(TIMES, traj.t_s, traj.x_m, traj.y_m, traj.yaw_rad)
        if not plain:
            yaw = np.interp(TIMES, traj.t_s, np.unwrap(traj.yaw_rad))
        got = safety_kernels.decide(x, y, yaw, vehicle.rear_axle_to_centre_m, e_hl, e_hw, pred.block, pred.state,
                                    np.array(shifts_m, dtype=np.float64), BOUND_EPS_M)
        assert got == expected
        seen.add("keep" if got[0] < 0 else "shift" if got[2] >= 0 else "stop")
    assert seen == ({"keep", "shift", "stop"} if shifts else {"keep", "stop"})


def test_ego_samples_are_np_interp_of_the_unwrapped_headings() -> None:
    rng = np.random.default_rng(33)
    times = np.arange(0.0, 7.0 + 1e-9, 0.1)  # beyond the trajectory's 6 s end, and on its samples
    wrapped = 0
    for _ in range(200):
        traj = _traj(rng)
        x, y, yaw, plain = safety_kernels.ego_samples(times, traj.t_s, traj.x_m, traj.y_m, traj.yaw_rad)
        assert np.array_equal(_bits(x), _bits(np.interp(times, traj.t_s, traj.x_m)))
        assert np.array_equal(_bits(y), _bits(np.interp(times, traj.t_s, traj.y_m)))
        step = float(np.max(np.abs(np.diff(traj.yaw_rad))))
        assert plain == (step < math.pi)
        if plain:
            assert np.array_equal(_bits(yaw), _bits(np.interp(times, traj.t_s, unwrapped(traj.yaw_rad))))
        wrapped += not plain
    assert wrapped > 10


def _numpy_beyond_reach(ex: FloatArray, ey: FloatArray, ego_base_m: float, obj: FloatArray) -> list[bool]:
    """The reach filter of ``CollisionCheckStage._in_reach`` as it was in numpy."""
    half = 0.5 * float(np.hypot(np.diff(ex), np.diff(ey)).max()) if len(ex) > 1 else 0.0
    radius = ego_base_m + half + 1e-6
    reach = radius + obj[2] + obj[3] + 1.0
    gap = np.hypot(ex[None, :] - obj[0][:, None], ey[None, :] - obj[1][:, None]).min(axis=1)
    return (gap > reach).tolist()


def test_reach_filter_is_the_array_form() -> None:
    rng = np.random.default_rng(34)
    far = near = 0
    for _ in range(300):
        traj = _traj(rng)
        n = int(rng.integers(1, 12))
        obj = np.vstack([rng.uniform(-80, 80, (2, n)), rng.uniform(2.0, 3.5, n), rng.uniform(0.0, 60.0, n)])
        base = float(rng.uniform(3.0, 5.0))
        got = safety_kernels.beyond_reach(traj.x_m, traj.y_m, base, obj).tolist()
        assert got == _numpy_beyond_reach(traj.x_m, traj.y_m, base, obj)
        far += sum(got)
        near += len(got) - sum(got)
    assert far > 50 and near > 50


def test_warm_up_loads_every_kernel_module() -> None:
    kernels.warm_up()
    assert kernels._warm
    for name in kernels.KERNEL_MODULES:
        module = __import__(name, fromlist=["warm_up"])
        module.warm_up()  # each module's own warm-up runs on its tiny case


def test_a_surely_farther_square_has_the_larger_hypot() -> None:
    """Near ties (relative 1e-13 to 1e-11), tiny and huge magnitudes: every skip the scans take is one
    the ``hypot`` comparison agrees with."""
    rng = np.random.default_rng(35)
    skipped = 0
    for scale in (1e-160, 1e-3, 1.0, 1e3, 1e150):
        a = rng.normal(0.0, scale, (20000, 2))
        b = a * (1.0 + rng.choice([0.0, 1e-13, 1e-12, 3e-12, 1e-11], (20000, 1))) + rng.normal(0.0, scale * 1e-12,
                                                                                                 (20000, 2))
        for (ax, ay), (bx, by) in zip(a.tolist(), b.tolist(), strict=True):
            if surely_farther(bx * bx + by * by, ax * ax + ay * ay):
                skipped += 1
                assert np.hypot(bx, by) > np.hypot(ax, ay)  # the C library's hypot, as the kernels use
    assert skipped > 1000


def test_lane_tables_are_the_array_form() -> None:
    """``LanePath.of``'s tables as numpy built them, repeated vertices and -0.0 coordinates included."""
    rng = np.random.default_rng(36)
    zeros = 0
    for _ in range(300):
        path = random_path(rng, int(rng.integers(2, 40)))
        if rng.random() < 0.2:
            path[int(rng.integers(len(path)))] = (-0.0, 0.0)
        lane = LanePath.of(path)
        stations = lane.stations
        seg = path[1:] - path[:-1]
        step = np.diff(stations)
        table = np.empty((5, len(path)))
        table[0], table[1:3] = stations, path.T
        table[3:, :-1] = seg.T / np.where(step > 0.0, step, 1.0)
        table[3:, -1] = -1.0
        seg_table = np.vstack([path[:-1].T, seg.T, np.maximum(seg[:, 0] * seg[:, 0] + seg[:, 1] * seg[:, 1], 1e-12),
                               stations[:-1]])
        assert np.array_equal(_bits(lane.table), _bits(table))
        assert np.array_equal(_bits(lane.seg_table), _bits(seg_table))
        assert lane.signed_zero == bool(np.signbit(path[path == 0.0]).any())
        assert lane.n_seg == len(path) - 1 and lane.length_m == float(stations[-1])
        zeros += lane.signed_zero
    assert zeros > 20


def test_fresh_lane_is_the_stations_the_stop_cut_and_the_tables() -> None:
    """``fresh_lane`` against ``cumulative_length``, the stop-line cut and ``LanePath.of`` in turn."""
    rng = np.random.default_rng(37)
    cut = 0
    for _ in range(300):
        path = random_path(rng, int(rng.integers(1, 30)))
        stops = path[rng.integers(0, len(path), int(rng.integers(0, 4)))] + rng.normal(0.0, 2.0, (1, 2))
        stops = np.ascontiguousarray(stops.reshape(-1, 2))
        keep, stations, table, seg_table, signed_zero = safety_kernels.fresh_lane(path, stops, STOP_LINE_RADIUS_M)
        full = cumulative_length(path)
        kept = _until_stop_line(path, stops, full)
        assert keep == len(kept) and np.array_equal(_bits(stations), _bits(full[:keep]))
        if keep >= 2:
            lane = LanePath.of(kept, full[:keep])
            assert np.array_equal(_bits(table), _bits(lane.table))
            assert np.array_equal(_bits(seg_table), _bits(lane.seg_table))
            assert signed_zero == lane.signed_zero
        cut += keep < len(path)
    assert cut > 30
