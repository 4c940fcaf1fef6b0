"""The scalar first-overlap shortcut gives the full box test's answer, or none.

:func:`boxes_apart_scalar` against :func:`boxes_overlap` on random rectangles and on rectangles
just touching, just apart and just overlapping (where it must decline); and
:meth:`TrajectoryOverlaps.first_overlap` against the first pair of :meth:`TrajectoryOverlaps.pairs`
on random scenes with the ego's reference point at its centre and off it; and
:func:`survives_shifts_scalar` against :func:`overlap_survives_shifts` and the box test of every shift;
and projections on the last call's lanes (kept end to end) against each lane's own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsm_baseline.planning.collision_check import _boxes, boxes_overlap
from fsm_baseline.planning.params import LowLevelCheckParams, VehicleParams
from fsm_baseline.safety import (
    LanePath,
    project_many,
)
from tests.fsm_baseline.safety_array_forms import (
    SCALAR_TOL_M,
    Boxes,
    TrajectoryOverlaps,
    boxes_apart_scalar,
    overlap_survives_shifts,
    survives_shifts_scalar,
)
from tests.fsm_baseline.safety_reference import random_path
from tests.fsm_baseline.test_safety_fast_forms import TIMES, _overlap_scene


def _numpy_overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    box_a = _boxes(np.array([a[0]]), np.array([a[1]]), np.array([a[2]]), a[3], a[4])
    box_b = _boxes(np.array([b[0]]), np.array([b[1]]), np.array([b[2]]), b[3], b[4])
    return bool(boxes_overlap(box_a, box_b)[0])


def test_scalar_box_test_is_the_box_test_where_it_decides() -> None:
    rng = np.random.default_rng(5)
    decided = 0
    for _ in range(3000):
        centre = rng.uniform(-3000.0, 3000.0, 2)
        a = (float(centre[0]), float(centre[1]), float(rng.uniform(-4, 4)), float(rng.uniform(0.5, 3.0)),
             float(rng.uniform(0.5, 1.5)))
        off = rng.normal(0.0, 4.0, 2)
        b = (a[0] + float(off[0]), a[1] + float(off[1]), float(rng.uniform(-4, 4)), float(rng.uniform(0.5, 3.0)),
             float(rng.uniform(0.5, 1.5)))
        apart = boxes_apart_scalar(a, b)
        if apart is not None:
            decided += 1
            assert apart == (not _numpy_overlap(a, b))
    assert decided > 2900


@pytest.mark.parametrize("yaw", [0.0, 0.3, math.pi / 2, 2.5])
@pytest.mark.parametrize("rotated", [False, True])
def test_scalar_box_test_declines_at_touching_and_decides_beyond_its_margin(yaw: float, rotated: bool) -> None:
    """Side by side along the first rectangle's width: touching (gap 0) is left to the box test;
    a gap or overlap of ten margins is decided, as the box test decides it."""
    hl, hw = 2.4, 0.9
    c, s = math.cos(yaw), math.sin(yaw)
    other_yaw = yaw + (math.pi if rotated else 0.0)
    for gap in (0.0, 0.5 * SCALAR_TOL_M, -0.5 * SCALAR_TOL_M, 10 * SCALAR_TOL_M, -10 * SCALAR_TOL_M):
        d = 2 * hw + gap
        a = (1200.0, -800.0, yaw, hl, hw)
        b = (1200.0 - s * d, -800.0 + c * d, other_yaw, hl, hw)
        apart = boxes_apart_scalar(a, b)
        if abs(gap) <= SCALAR_TOL_M:
            assert apart is None
        else:
            assert apart == (gap > 0) == (not _numpy_overlap(a, b))


@pytest.mark.parametrize("offset_m", [0.0, 1.3])
@pytest.mark.parametrize("max_tests", [1, 6, 1000])
def test_first_overlap_is_the_first_of_all_overlaps(offset_m: float, max_tests: int) -> None:
    rng = np.random.default_rng(23)
    params = LowLevelCheckParams()
    vehicle = VehicleParams(length_m=4.8, width_m=1.8, wheelbase_m=2.8, rear_overhang_m=2.4 - offset_m)
    outcomes = {"none": 0, "pair": 0, "open": 0}
    for _ in range(200):
        traj, pred, hl, hw = _overlap_scene(rng, vehicle)
        k, m = TrajectoryOverlaps(traj, TIMES, pred, hl, hw, vehicle, params.object_margin_m).pairs((0.0,))[0]
        scene = TrajectoryOverlaps(traj, TIMES, pred, hl, hw, vehicle, params.object_margin_m)
        first = scene.first_overlap(max_tests)
        if first is ...:
            outcomes["open"] += 1
        elif first is None:
            outcomes["none"] += 1
            assert not len(k)
        else:
            outcomes["pair"] += 1
            assert first == (int(k[0]), int(m[0]))
        # the circle pairs it keeps are the ones pairs() then uses
        again = scene.pairs((0.0,))[0]
        assert np.array_equal(again[0], k) and np.array_equal(again[1], m)
    assert outcomes["pair"] > 20 and outcomes["none"] > 10
    if max_tests == 1000:
        assert outcomes["open"] == 0 or outcomes["open"] < 5  # only margins within the tolerance


@pytest.mark.parametrize("seed", range(3))
def test_scalar_survival_implies_the_overlap_of_every_shift(seed: int) -> None:
    """Where the one-pair form says the overlap survives, the array form says so too and the box test
    finds the pair overlapping at every shift of a fine sweep; it says so about as often."""
    rng = np.random.default_rng(seed)
    shift_m = 0.75
    said = agree = 0
    for _ in range(2000):
        ego = (float(rng.uniform(-2000, 2000)), float(rng.uniform(-2000, 2000)), float(rng.uniform(-4, 4)), 2.7, 1.2)
        off = rng.normal(0.0, 2.5, 2)
        obj = (ego[0] + float(off[0]), ego[1] + float(off[1]), float(rng.uniform(-4, 4)),
               float(rng.uniform(1.5, 3.0)), float(rng.uniform(0.8, 1.4)))
        scalar = survives_shifts_scalar(ego, obj, shift_m)
        arrays = overlap_survives_shifts(Boxes(*(np.array([v]) for v in ego[:3]), ego[3], ego[4]),
                                         Boxes(*(np.array([v]) for v in obj[:3]), np.array([obj[3]]),
                                               np.array([obj[4]])), shift_m)
        agree += scalar == arrays
        if scalar:
            said += 1
            assert arrays
            c, s = math.cos(ego[2]), math.sin(ego[2])
            for d in np.linspace(-shift_m, shift_m, 31).tolist():
                moved = (ego[0] - s * d, ego[1] + c * d, *ego[2:])
                assert _numpy_overlap(moved, obj)
    assert said > 100 and agree > 1990


def test_projections_on_the_last_calls_lanes_are_fresh_projections() -> None:
    """The segments kept from the last call give the projections each lane's own gives, for the
    same lanes with new points, and a changed lane list is measured anew."""
    rng = np.random.default_rng(8)
    lanes = [LanePath.of(random_path(rng, int(rng.integers(2, 30)))) for _ in range(6)]
    for _ in range(20):
        chosen = [lanes[i] for i in rng.choice(len(lanes), int(rng.integers(2, 5)), replace=False).tolist()]
        for _ in range(3):
            points = [(float(x), float(y)) for x, y in rng.uniform(-60, 60, (len(chosen), 2))]
            assert project_many(chosen, points) == [lane.project(*pt) for lane, pt in zip(chosen, points, strict=True)]
