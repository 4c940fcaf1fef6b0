"""Smoothing of gear segments: one run of passes gives what smoothing from scratch at every level gives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsm_baseline.planning.footprint import FootprintChecker
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.trajectory import (
    SMOOTHING_RAMP_SAMPLES,
    PathSegment,
    _headings,
    _seg_curvature,
    smooth_segment,
    smoothing_levels,
    split_at_cusps,
)
from fsm_baseline.planning.zone_map import ZoneMap, port_pose
from fsm_baseline.planning.zone_planner import ZoneGoal, ZonePlanner

_FOURTH_DIFFERENCE = np.array([1.0, -4.0, 6.0, -4.0, 1.0])


def _largest_accepted_level(seg: PathSegment, checker: FootprintChecker, iterations: int, weight: float,
                            kmax: float) -> PathSegment:
    """Reference: every level from the largest down, each from the unsmoothed segment."""
    n = seg.poses.shape[0]
    rank = np.minimum(np.arange(n), np.arange(n)[::-1]).astype(np.float64)
    ramp = np.clip((rank - 1.0) / SMOOTHING_RAMP_SAMPLES, 0.0, 1.0)[2:-2] * min(weight, 1.0 / 16.0)
    for level in reversed(smoothing_levels(iterations)):
        z = seg.poses[:, 0] + 1j * seg.poses[:, 1]
        for _ in range(level):
            z[2:-2] -= ramp * np.convolve(z, _FOURTH_DIFFERENCE, mode="valid")
        xy = np.column_stack([z.real, z.imag])
        yaw = _headings(xy, seg.direction, float(seg.poses[0, 2]), float(seg.poses[-1, 2]))
        kappa = np.abs(np.diff(yaw)) / np.maximum(np.hypot(np.diff(xy[:, 0]), np.diff(xy[:, 1])), 1e-9)
        poses = np.column_stack([xy, yaw])
        if float(np.max(kappa)) <= max(kmax * 1.02, float(np.max(_seg_curvature(seg)))) and checker.all_free(poses):
            return PathSegment(poses, seg.direction)
    return seg


def test_smoothing_levels() -> None:
    assert smoothing_levels(60) == [1, 3, 7, 15, 30, 60]
    assert smoothing_levels(1) == [1]
    assert smoothing_levels(0) == []


@pytest.mark.parametrize("spot_id", ["14.1", "14.3", "14.5"])
def test_smoothing_equals_smoothing_from_scratch_at_every_level(sample_zone: ZoneMap, params: ZonePlannerParams,
                                                                spot_id: str) -> None:
    zone = sample_zone.with_parked_cars(sample_zone.neighbour_spots(spot_id), params.vehicle)
    planner = ZonePlanner.from_zone_map(zone, params)
    checker = planner.base_checker
    spot = zone.spot(spot_id)
    entry = port_pose(zone.entries[0], checker, params.vehicle, entering=True)
    exit_pose = port_pose(zone.exits[0], checker, params.vehicle, entering=False)
    assert entry is not None and exit_pose is not None
    kmax = params.vehicle.max_curvature_1pm
    for start, goal in ((entry, ZoneGoal.park(spot, params.vehicle)),
                        (spot.parked_pose(params.vehicle), ZoneGoal.leave_spot(exit_pose))):
        plan = planner.plan(start, goal)
        assert plan.found
        for seg in split_at_cusps(plan.poses, plan.directions):
            # a wiggled copy, so that smoothing has something to do
            wiggle = seg.poses.copy()
            wiggle[3:-3, 1] += 0.02 * np.sin(np.arange(wiggle.shape[0] - 6))
            for s in (seg, PathSegment(wiggle, seg.direction)):
                got = smooth_segment(s, checker, params.smoothing_iterations, params.smoothing_weight, kmax)
                want = _largest_accepted_level(s, checker, params.smoothing_iterations, params.smoothing_weight,
                                               kmax)
                # the planner's passes take np.diff(z, 4), the reference a convolution: equal up to rounding
                np.testing.assert_allclose(got.poses, want.poses, atol=1e-9)


def test_smoothing_evens_a_kink_and_keeps_the_ends(params: ZonePlannerParams) -> None:
    s = np.linspace(0.0, 10.0, 101)
    yaw = np.where(s < 5.0, 0.0, 0.05)
    x = np.concatenate([[0.0], np.cumsum(0.1 * np.cos(yaw[:-1]))])
    y = np.concatenate([[0.0], np.cumsum(0.1 * np.sin(yaw[:-1]))])
    seg = PathSegment(np.column_stack([x, y, yaw]), 1)
    out = smooth_segment(seg, None, 60, 0.05, params.vehicle.max_curvature_1pm)
    assert out is not seg
    np.testing.assert_allclose(out.poses[[0, -1]], seg.poses[[0, -1]], atol=1e-12)
    assert float(np.max(_seg_curvature(out))) < float(np.max(_seg_curvature(seg)))
    assert math.isclose(out.poses[-1, 2], seg.poses[-1, 2])


def test_smoothing_a_path_smooths_each_segment_as_alone(params: ZonePlannerParams) -> None:
    """The passes run on all segments laid end to end; each segment must get what it gets alone."""
    from fsm_baseline.planning.trajectory import smooth_path

    rng = np.random.default_rng(2)
    segs = []
    for k, n in enumerate((40, 5, 120, 6, 61)):
        s = np.linspace(0.0, 0.1 * (n - 1), n)
        poses = np.column_stack([s + 10.0 * k, 0.3 * np.sin(s) + rng.normal(0.0, 0.01, n), np.zeros(n)])
        poses[:, 2] = np.arctan2(np.gradient(poses[:, 1]), np.gradient(poses[:, 0]))
        segs.append(PathSegment(poses, 1 if k % 2 == 0 else -1))
    kmax = params.vehicle.max_curvature_1pm
    together = smooth_path(segs, None, 60, 0.05, kmax)
    for seg, got in zip(segs, together, strict=True):
        alone = smooth_path([seg], None, 60, 0.05, kmax)[0]
        assert np.array_equal(got.poses, alone.poses)
    assert smooth_path(segs, None, 0, 0.05, kmax) == segs


def _split_reference(poses: np.ndarray, directions: np.ndarray) -> list[PathSegment]:
    """Pose by pose: a segment ends where the next pose's gear differs, or at the last pose."""
    out: list[PathSegment] = []
    begin = 0
    for i in range(1, poses.shape[0]):
        if i == poses.shape[0] - 1 or directions[i + 1] != directions[i]:
            seg = PathSegment(poses[begin: i + 1].copy(), 1 if directions[i] >= 0 else -1)
            if seg.length_m >= 0.01:
                if out and out[-1].direction == seg.direction:
                    out[-1] = PathSegment(np.vstack([out[-1].poses, seg.poses[1:]]), seg.direction)
                else:
                    out.append(seg)
            begin = i
    return out


def test_split_at_cusps_matches_the_pose_by_pose_split() -> None:
    rng = np.random.default_rng(8)
    for trial in range(200):
        n = int(rng.integers(2, 50))
        poses = np.cumsum(rng.normal(0.0, 0.02, (n, 3)), axis=0)  # some segments below 1 cm: dropped
        if trial % 2:
            directions = rng.choice([-1.0, 1.0], n)
        else:
            directions = np.repeat(rng.choice([-1.0, 1.0], 4), (n + 3) // 4)[:n]
        got = split_at_cusps(poses, directions)
        want = _split_reference(poses, directions)
        assert [s.direction for s in got] == [s.direction for s in want]
        assert all(np.array_equal(a.poses, b.poses) for a, b in zip(got, want, strict=True))


@pytest.mark.parametrize("spot_id", ["14.1", "14.5"])
def test_smoothing_known_free_segments_checks_only_moved_poses(sample_zone: ZoneMap, params: ZonePlannerParams,
                                                               spot_id: str) -> None:
    """On the planner's own (checked) segments, checking only the poses smoothing moves picks
    the level that checking every pose picks."""
    from fsm_baseline.planning.trajectory import smooth_path

    zone = sample_zone.with_parked_cars(sample_zone.neighbour_spots(spot_id), params.vehicle)
    planner = ZonePlanner.from_zone_map(zone, params)
    checker = planner.base_checker
    spot = zone.spot(spot_id)
    exit_pose = port_pose(zone.exits[0], checker, params.vehicle, entering=False)
    assert exit_pose is not None
    search = planner.plan(spot.parked_pose(params.vehicle), ZoneGoal.leave_spot(exit_pose))
    assert search.found
    kmax = params.vehicle.max_curvature_1pm
    raw = split_at_cusps(search.poses, search.directions)
    wiggled = []
    for seg in raw:
        w = seg.poses.copy()
        w[3:-3, 1] += 0.02 * np.sin(np.arange(w.shape[0] - 6))
        if checker.all_free(w):
            wiggled.append(PathSegment(w, seg.direction))
    for segs in (raw, wiggled):
        full = smooth_path(segs, checker, params.smoothing_iterations, params.smoothing_weight, kmax)
        fast = smooth_path(segs, checker, params.smoothing_iterations, params.smoothing_weight, kmax,
                           segments_free=True)
        for a, b in zip(full, fast, strict=True):
            assert np.array_equal(a.poses, b.poses)


class _FarMoveChecker:
    """A stand-in checker: a pose is blocked when it lies farther than ``limit_m`` from every pose
    of ``reference`` (an obstacle wherever smoothing moves the car too far); counts checked poses."""

    def __init__(self, reference: np.ndarray, limit_m: float) -> None:
        self.reference, self.limit_m, self.checked = reference, limit_m, 0

    def free(self, poses: np.ndarray) -> np.ndarray:
        self.checked += poses.shape[0]
        d = np.hypot(poses[:, None, 0] - self.reference[None, :, 0], poses[:, None, 1] - self.reference[None, :, 1])
        return np.asarray(d.min(axis=1) <= self.limit_m)

    def all_free(self, poses: np.ndarray) -> bool:
        return bool(np.all(self.free(poses)))


def test_smoothing_known_free_segment_still_rejects_a_move_into_an_obstacle(params: ZonePlannerParams) -> None:
    """A kinked segment: the poses smoothing moves are checked, so a level that moves the car into
    an obstacle is not taken, with or without ``segments_free``; the unmoved ones are not checked."""
    from fsm_baseline.planning.trajectory import _moved, smooth_path

    s = np.linspace(0.0, 12.0, 121)
    yaw = np.where(s < 6.0, 0.0, 0.3)
    x = np.concatenate([[0.0], np.cumsum(0.1 * np.cos(yaw[:-1]))]) + 5.0
    y = np.concatenate([[0.0], np.cumsum(0.1 * np.sin(yaw[:-1]))]) + 10.0
    seg = PathSegment(np.column_stack([x, y, yaw]), 1)
    kmax = params.vehicle.max_curvature_1pm
    unchecked = smooth_path([seg], None, 60, 0.05, kmax)[0]
    moved = _moved(seg.poses, unchecked.poses)
    assert 0 < int(np.count_nonzero(moved)) < seg.poses.shape[0]
    largest_move = float(np.max(np.hypot(*(unchecked.poses[:, :2] - seg.poses[:, :2]).T)))
    assert largest_move > 1e-3
    outs = []
    for flag in (False, True):
        checker = _FarMoveChecker(seg.poses, 0.5 * largest_move)
        out = smooth_path([seg], checker, 60, 0.05, kmax, segments_free=flag)[0]  # type: ignore[arg-type]
        assert checker.all_free(out.poses)
        assert not np.array_equal(out.poses, unchecked.poses)
        outs.append((out, checker.checked))
    assert np.array_equal(outs[0][0].poses, outs[1][0].poses)
    assert outs[1][1] < outs[0][1]


def test_wrapped_heading_steps_match_unwrap() -> None:
    from fsm_baseline.planning.trajectory import _wrapped_step

    rng = np.random.default_rng(7)
    yaw = np.cumsum(rng.normal(0.0, 0.8, 400))
    wrapped = np.angle(np.exp(1j * yaw))  # jumps of about 2 pi where the heading crosses +-pi
    wrapped[::37] += 2.0 * math.pi  # and some whole turns
    want = np.abs(np.diff(np.unwrap(wrapped)))
    np.testing.assert_allclose(_wrapped_step(np.diff(wrapped)), want, atol=1e-9)
    assert np.array_equal(_wrapped_step(np.array([0.1, -0.2, math.pi, -math.pi])), [0.1, 0.2, math.pi, math.pi])


def test_one_check_for_many_pose_sets_splits_the_verdicts() -> None:
    from fsm_baseline.planning.trajectory import _checks

    class Blocks:
        calls = 0

        def free(self, poses: np.ndarray) -> np.ndarray:
            Blocks.calls += 1
            return np.asarray(poses[:, 0] < 10.0)

    sets = [np.zeros((3, 3)), np.zeros((0, 3)), np.full((2, 3), 11.0), np.zeros((1, 3)), np.zeros((0, 3))]
    sets[3][0, 0] = 10.5
    assert _checks(Blocks(), sets) == [True, True, False, False, True]  # type: ignore[arg-type]
    assert Blocks.calls == 1
    assert _checks(None, sets) == [True] * 5
    assert _checks(Blocks(), [np.zeros((0, 3))]) == [True]  # type: ignore[arg-type]
