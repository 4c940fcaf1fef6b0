from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from fsm_baseline.planning.costmap import build_grid
from fsm_baseline.planning.footprint import FootprintChecker, footprint_polygon
from fsm_baseline.planning.params import CollisionParams, VehicleParams

VEHICLE = VehicleParams()


def _checker(obstacles: list) -> FootprintChecker:
    grid = build_grid(box(0, 0, 30, 20), obstacles, 0.1)
    return FootprintChecker(grid, VEHICLE, CollisionParams())


def test_free_pose_in_open_space_and_collision_with_obstacle() -> None:
    checker = _checker([box(14, 9, 16, 11)])
    poses = np.array([[5.0, 5.0, 0.0], [13.0, 10.0, 0.0], [15.0, 10.0, 1.0], [29.5, 10.0, 0.0]])
    assert checker.free(poses).tolist() == [True, False, False, False]


def test_front_overhang_and_rear_overhang_are_checked() -> None:
    checker = _checker([box(20.0, 9.5, 20.3, 10.5)])
    # rear axle 16.0: front bumper at 19.8 (free); at 16.4 the bumper reaches 20.2 (collides)
    assert checker.free(np.array([[15.7, 10.0, 0.0]])).all()
    assert not checker.free(np.array([[16.4, 10.0, 0.0]])).any()
    # reversing towards it: rear bumper = rear axle - 1.0
    assert not checker.free(np.array([[21.1, 10.0, 0.0]])).any()


def test_never_free_when_exact_footprint_intersects() -> None:
    """Random poses around random boxes: a pose declared free is free for the exact polygon."""
    rng = np.random.default_rng(7)
    for _ in range(5):
        obstacles = [box(x, y, x + w, y + h) for x, y, w, h in
                     zip(rng.uniform(3, 25, 6), rng.uniform(3, 15, 6), rng.uniform(0.2, 3, 6), rng.uniform(0.2, 3, 6),
                         strict=True)]
        checker = _checker(obstacles)
        poses = np.column_stack([rng.uniform(0, 30, 400), rng.uniform(0, 20, 400), rng.uniform(-math.pi, math.pi, 400)])
        free = checker.free(poses)
        area = box(0, 0, 30, 20)
        exact = np.array([area.contains(fp) and not any(fp.intersects(o) for o in obstacles)
                          for fp in (footprint_polygon(tuple(p), VEHICLE) for p in poses)])
        assert not np.any(free & ~exact)
        # and the checker is not uselessly conservative: most exactly-free poses are accepted
        assert free.sum() >= 0.6 * exact.sum()


def test_first_free_path_agrees_with_path_free() -> None:
    grid = build_grid(box(0, 0, 40, 20), [box(18, 0, 22, 12)], 0.1)
    checker = FootprintChecker(grid, VehicleParams())
    xs = np.arange(3.0, 34.0, 0.1)
    paths = [np.column_stack([xs, np.full_like(xs, y), np.zeros_like(xs)]) for y in (6.0, 10.0, 16.5, 17.0)]
    want = next((k for k, p in enumerate(paths) if checker.path_free(p)), None)
    assert want == 2
    assert checker.first_free_path(paths) == want
    assert checker.first_free_path(paths[:2]) is None
    assert checker.first_free_path([]) is None


@pytest.mark.parametrize("sparse_min_poses", [0, 10_000])  # with and without the sparse first stage
@pytest.mark.parametrize("rest_words", [1, 8, 1000])  # the rest of the coarse poses, word by word or all at once
def test_first_free_word_agrees_with_path_free_on_each_word(monkeypatch: pytest.MonkeyPatch,
                                                            sparse_min_poses: int, rest_words: int) -> None:
    from fsm_baseline.planning import footprint
    from fsm_baseline.planning.reeds_shepp import path_words, reeds_shepp_paths, sample_path

    monkeypatch.setattr(footprint, "SPARSE_STAGE_MIN_POSES", sparse_min_poses)
    monkeypatch.setattr(footprint, "REST_STAGE_WORDS", rest_words)

    grid = build_grid(box(0, 0, 40, 20), [box(18, 0, 22, 9), box(8, 14, 12, 20)], 0.1)
    checker = FootprintChecker(grid, VehicleParams())
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(30):
        start = (float(rng.uniform(4, 10)), float(rng.uniform(4, 12)), float(rng.uniform(-math.pi, math.pi)))
        goal = (float(rng.uniform(26, 35)), float(rng.uniform(4, 16)), float(rng.uniform(-math.pi, math.pi)))
        paths = reeds_shepp_paths(start, goal, 5.0)
        dense = [sample_path(start, p, 0.1)[0][1:] for p in paths]
        want = next((k for k, p in enumerate(dense) if checker.path_free(p)), None)
        for first_batch in (1, 3, 64):
            got = checker.first_free_word(path_words(start, paths, 0.1), lambda k, d=dense: d[k],
                                          first_batch=first_batch)
            assert (None if got is None else got[0]) == want
        rs = checker.first_free_rs_path(start, paths, 0.1)
        assert (None if rs is None else rs[0]) == want
        if rs is not None:
            hits += 1
            assert np.array_equal(rs[1][1:], dense[rs[0]])
    assert 0 < hits < 30  # both outcomes exercised
    assert checker.first_free_rs_path((5.0, 5.0, 0.0), [], 0.1) is None


def test_coarse_poses_then_dense_is_first_free_words_verdict() -> None:
    """Checking a word's coarse poses (FootprintChecker.coarse_poses) in a call of one's own and
    then its dense samples gives first_free_word's verdict on that word alone."""
    from fsm_baseline.planning.reeds_shepp import path_words, reeds_shepp_paths, sample_path

    grid = build_grid(box(0, 0, 40, 20), [box(18, 0, 22, 9), box(8, 14, 12, 20)], 0.1)
    checker = FootprintChecker(grid, VehicleParams())
    rng = np.random.default_rng(5)
    verdicts = set()
    for _ in range(25):
        start = (float(rng.uniform(4, 10)), float(rng.uniform(4, 12)), float(rng.uniform(-math.pi, math.pi)))
        goal = (float(rng.uniform(5, 35)), float(rng.uniform(4, 16)), float(rng.uniform(-math.pi, math.pi)))
        for path in reeds_shepp_paths(start, goal, 5.0)[:6]:
            words = path_words(start, [path], 0.1)
            dense = sample_path(start, path, 0.1)[0][1:]
            want = checker.first_free_word(words, lambda _k, d=dense: d) is not None
            coarse = checker.coarse_poses(words, 0)
            assert coarse.shape[0] == (0 if dense.shape[0] <= 16 else (dense.shape[0] - 5) // 8 + 1)
            got = bool(np.all(checker.free(coarse))) and checker.all_free(dense)
            assert got == want
            verdicts.add(want)
    assert verdicts == {True, False}


def test_quick_reject_never_changes_a_verdict() -> None:
    """A point of the car's axis in an occupied cell: blocked without the cell check. The verdict
    is the one of quick accept (covering circles clear) or else the cell check."""
    grid = build_grid(box(0, 0, 30, 20), [box(10, 6, 14, 9), box(20, 12, 21, 20)], 0.1)
    checker = FootprintChecker(grid, VEHICLE, CollisionParams(), sweep_margin_m=0.04)
    rng = np.random.default_rng(11)
    poses = np.column_stack([rng.uniform(-1, 31, 4000), rng.uniform(-1, 21, 4000), rng.uniform(-4, 4, 4000)])
    d = checker._circle_distances(poses)
    quick = (d - 2 * grid.cell_half_diagonal_m > checker._circles.radius_m).all(axis=1)
    want = quick | checker._cells_clear(poses)
    assert np.array_equal(checker.free(poses), want)
    assert 0.2 < want.mean() < 0.9 and (d <= 0.0).any(axis=1).sum() > 500


@pytest.mark.parametrize("resolution_m", [0.1, 0.05])
def test_tiled_cell_check_equals_gathering_every_cell(resolution_m: float) -> None:
    """Tiles whose covering circle is clear are skipped; the verdict is the full gather's."""
    grid = build_grid(box(0, 0, 30, 20), [box(10, 6, 14, 9), box(20, 12, 21, 20), box(5, 15, 5.3, 15.2)],
                      resolution_m)
    bins = 360 if resolution_m >= 0.1 else 720
    checker = FootprintChecker(grid, VEHICLE, CollisionParams(resolution_m, bins), sweep_margin_m=0.03)
    rng = np.random.default_rng(5)
    poses = np.column_stack([rng.uniform(-1, 31, 3000), rng.uniform(-1, 21, 3000), rng.uniform(-7, 7, 3000)])
    ix, iy = grid.cell_index(poses[:, 0], poses[:, 1])
    pad, stride = checker._pad, checker._stride
    base = (ix + pad) * stride + (iy + pad)
    b = np.rint(poses[:, 2] / checker._bin_width_rad).astype(np.intp) % bins
    flat = checker._offsets[:, :, 0] * stride + checker._offsets[:, :, 1]
    want = ~checker._occupied_flat[base[:, None] + flat[b]].any(axis=1)
    assert np.array_equal(checker._cells_clear(poses), want)
    assert 0.2 < want.mean() < 0.95
