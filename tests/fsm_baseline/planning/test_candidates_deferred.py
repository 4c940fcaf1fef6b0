"""The candidate stage's deferred lead-out verdicts and its cheaper direct word: same answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from annieway_gym.types import Pose2D
from fsm_baseline.planning.hybrid_astar import _BLOCKED_POSE, HybridAStar, SearchGoal, SearchResult, _shortest_word
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.reeds_shepp import reeds_shepp_paths
from fsm_baseline.planning.zone_map import ZoneMap, port_pose
from fsm_baseline.planning.zone_planner import ZonePlanner


def _same(a: SearchResult, b: SearchResult) -> bool:
    return (a.found == b.found and a.reason == b.reason and a.poses.tobytes() == b.poses.tobytes()
            and a.directions.tobytes() == b.directions.tobytes() and a.cost == b.cost
            and a.ruled_out_to_end == b.ruled_out_to_end and a.shortest_span == b.shortest_span)


def _both(planner: ZonePlanner, start: Pose2D, goal: SearchGoal, obstacles: list[object]) -> tuple[SearchResult, ...]:
    checker = planner.checker_for(obstacles)  # type: ignore[arg-type]
    out = []
    for defer in (True, False):
        search = HybridAStar(checker, planner.params.vehicle, planner.params.search)
        search.defer_lead_verdicts = defer
        out.append(search.search(start, goal))
    return tuple(out)


def _leave_problems(zone: ZoneMap, params: ZonePlannerParams) -> list[tuple[ZonePlanner, Pose2D, SearchGoal]]:
    out = []
    for sid in sorted(zone.spots):
        z = zone.with_parked_cars(zone.neighbour_spots(sid), params.vehicle)
        planner = ZonePlanner.from_zone_map(z, params)
        exit_pose = port_pose(z.exits[0], planner.base_checker, params.vehicle, entering=False)
        assert exit_pose is not None
        out.append((planner, z.spot(sid).parked_pose(params.vehicle), SearchGoal(exit_pose, None, -1, "leave")))
    return out


def test_deferred_lead_verdicts_give_the_same_paths(sample_zone: ZoneMap, params: ZonePlannerParams) -> None:
    """Leaving every spot, with boxes behind and beside the car that cut some of the lead-outs (or
    block the start): the same result, bit for bit, as checking the lead-outs in a call of their own."""
    cut_seen = 0
    for planner, start, goal in _leave_problems(sample_zone, params):
        c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
        cases: list[list[object]] = [[]]
        for back in (2.4, 3.3, 4.6, 6.5):  # a box this far behind the rear axle, centred or to one side
            for side in (0.0, 1.6, -1.6):
                x = start.x_m - back * c - side * s
                y = start.y_m - back * s + side * c
                cases.append([box(x - 0.4, y - 0.4, x + 0.4, y + 0.4)])
        cases.append([box(start.x_m - 0.5, start.y_m - 0.5, start.x_m + 0.5, start.y_m + 0.5)])  # start blocked
        for obstacles in cases:
            deferred, separate = _both(planner, start, goal, obstacles)
            assert _same(deferred, separate), (start, obstacles)
            checker = planner.checker_for(obstacles)  # type: ignore[arg-type]
            lines = HybridAStar(checker, params.vehicle, params.search)._lead_lines(
                start.x_m, start.y_m, start.yaw_rad, -1, params.vehicle.length_m + 1.2)
            cut_seen += not all(checker.all_free(line) for line in lines)
            assert not checker.free(_BLOCKED_POSE)[0]  # what a cut lead-out's candidate gets
    assert cut_seen >= 10  # the boxes did cut lead-outs


def test_lead_valid_marks_the_moves_lead_steps_keeps(sample_zone: ZoneMap, params: ZonePlannerParams) -> None:
    planner, start, _goal = _leave_problems(sample_zone, params)[0]
    search = HybridAStar(planner.base_checker, params.vehicle, params.search)
    lines = search._lead_lines(start.x_m, start.y_m, start.yaw_rad, -1, 6.0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        free = np.ones((len(lines), lines[0].shape[0]), dtype=bool)
        for row in free:
            if rng.random() < 0.7:
                row[rng.integers(0, row.size):] = rng.random() < 0.5
        everything = search._lead_steps(lines, np.ones_like(free), 1.0)
        kept = search._lead_steps(lines, free, 1.0)
        valid = search._lead_valid(lines, free, 1.0)
        assert valid[0] and valid.size == 1 + len(everything)
        assert [m[1].tobytes() for m, ok in zip(everything, valid[1:], strict=True) if ok] == \
               [m[1].tobytes() for m in kept]


def test_shortest_word_is_the_first_of_all_words() -> None:
    rng = np.random.default_rng(1)
    for _ in range(2000):
        a = tuple(rng.uniform(-30, 30, 3).tolist())
        b = tuple(rng.uniform(-30, 30, 3).tolist())
        assert _shortest_word(a, b, 5.0) == reeds_shepp_paths(a, b, 5.0)[:1]
    same = (1.0, 2.0, 0.5)
    assert _shortest_word(same, same, 5.0) == reeds_shepp_paths(same, same, 5.0)[:1]


@pytest.mark.parametrize("radius", [4.0, 5.0, 8.0])
def test_table_matches_the_scalar_words(radius: float) -> None:
    """The vectorised table (shared intermediates) against the scalar words: same lengths."""
    from fsm_baseline.planning.reeds_shepp import reeds_shepp_length, reeds_shepp_table
    rng = np.random.default_rng(2)
    a = rng.uniform(-25, 25, (300, 3))
    b = rng.uniform(-25, 25, (300, 3))
    table = reeds_shepp_table(a, b, radius)
    for n in range(300):
        assert table.shortest_m[n] == pytest.approx(reeds_shepp_length(a[n], b[n], radius), rel=1e-9, abs=1e-9)
