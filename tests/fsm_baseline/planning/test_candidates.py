"""The cheap candidates tried before the search (lead-out/lead-in + Reeds-Shepp) and the shortcut pass."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from annieway_gym.types import Gear, Pose2D
from fsm_baseline.planning.hybrid_astar import HybridAStar, SearchGoal, SearchResult
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.reeds_shepp import reeds_shepp_length, reeds_shepp_paths, sample_path
from fsm_baseline.planning.shortcut import shortcut_path
from fsm_baseline.planning.zone_map import ZoneMap, port_pose
from fsm_baseline.planning.zone_planner import ZoneGoal, ZonePlanner, footprints_along


def test_all_words_sorted_and_first_is_shortest() -> None:
    s, g = (0.0, 0.0, 0.3), (20.0, -7.0, 2.0)
    paths = reeds_shepp_paths(s, g, 5.0)
    lengths = [p.length_m for p in paths]
    assert lengths == sorted(lengths)
    assert lengths[0] == pytest.approx(reeds_shepp_length(s, g, 5.0))


def test_obeys_needs_a_real_run_in_the_required_gear() -> None:
    path = reeds_shepp_paths((0, 0, 0), (10, 0, 0), 5.0)[0]  # straight forward
    assert path.obeys(1, 1, 0.8)
    assert not path.obeys(-1, None, 0.0)


@pytest.mark.parametrize("spot_id", ["14.1", "14.2", "14.3", "14.5"])
def test_leave_backs_out_and_park_pulls_in_for_real(sample_zone: ZoneMap, params: ZonePlannerParams,
                                                    spot_id: str) -> None:
    zone = sample_zone.with_parked_cars(sample_zone.neighbour_spots(spot_id), params.vehicle)
    planner = ZonePlanner.from_zone_map(zone, params)
    spot = zone.spot(spot_id)
    entry = port_pose(zone.entries[0], planner.base_checker, params.vehicle, entering=True)
    exit_pose = port_pose(zone.exits[0], planner.base_checker, params.vehicle, entering=False)
    assert entry is not None and exit_pose is not None
    park = planner.plan(entry, ZoneGoal.park(spot, params.vehicle))
    leave = planner.plan(spot.parked_pose(params.vehicle), ZoneGoal.leave_spot(exit_pose))
    assert park.found and leave.found
    first, last = leave.trajectories[0], park.trajectories[-1]
    assert first.gear == Gear.REVERSE
    assert last.gear == Gear.DRIVE
    for traj in (first, last):
        assert float(np.sum(np.hypot(np.diff(traj.x_m), np.diff(traj.y_m)))) >= params.search.step_m - 1e-6
    for plan in (park, leave):
        for fp in footprints_along(plan.poses, params.vehicle):
            assert zone.perimeter.contains(fp)
            assert not any(fp.intersects(o) for o in zone.obstacles)


def test_shortcut_never_lengthens_and_keeps_the_ends(sample_zone: ZoneMap, params: ZonePlannerParams) -> None:
    planner = ZonePlanner.from_zone_map(sample_zone, params)
    # a wiggly but free path: forward along a zig-zag in the open part of the zone
    entry = port_pose(sample_zone.entries[0], planner.base_checker, params.vehicle, entering=True)
    assert entry is not None
    s = np.arange(0.0, 12.0, 0.1)
    yaw = entry.yaw_rad + 0.15 * np.sin(s)
    x = entry.x_m + np.concatenate([[0.0], np.cumsum(0.1 * np.cos(yaw[:-1]))])
    y = entry.y_m + np.concatenate([[0.0], np.cumsum(0.1 * np.sin(yaw[:-1]))])
    poses = np.column_stack([x, y, yaw])
    if not planner.base_checker.all_free(poses):
        pytest.skip("zig-zag not free in this zone")
    dirs = np.ones(poses.shape[0])
    new, new_dirs = shortcut_path(poses, dirs, planner.base_checker, 5.0, 0.1, final_direction=1)
    old_len = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    new_len = float(np.sum(np.hypot(np.diff(new[:, 0]), np.diff(new[:, 1]))))
    assert new_len <= old_len + 1e-9
    assert np.allclose(new[0], poses[0]) and np.allclose(new[-1, :2], poses[-1, :2], atol=1e-6)
    assert abs(math.remainder(new[-1, 2] - poses[-1, 2], 2 * math.pi)) < 1e-6
    assert planner.base_checker.all_free(new)
    assert set(np.unique(new_dirs)) <= {1.0}


def _leave_search(zone: ZoneMap, params: ZonePlannerParams,
                  spot_id: str) -> tuple[ZonePlanner, SearchGoal, SearchResult]:
    zone = zone.with_parked_cars(zone.neighbour_spots(spot_id), params.vehicle)
    planner = ZonePlanner.from_zone_map(zone, params)
    exit_pose = port_pose(zone.exits[0], planner.base_checker, params.vehicle, entering=False)
    assert exit_pose is not None
    goal = ZoneGoal.leave_spot(exit_pose)
    sgoal = SearchGoal(goal.pose, goal.final_direction, goal.start_direction, "leave")
    search = HybridAStar(planner.base_checker, params.vehicle, params.search)
    return planner, sgoal, search.search(zone.spot(spot_id).parked_pose(params.vehicle), sgoal)


@pytest.mark.parametrize("spot_id", ["14.1", "14.2", "14.5"])
def test_ruled_out_stretches_are_blocked_and_skipping_them_keeps_the_shortcut(
        sample_zone: ZoneMap, params: ZonePlannerParams, spot_id: str) -> None:
    """From every pose index the candidate stage reports, every Reeds-Shepp word to the path's end
    that is shorter than the rest of the path and obeys the gear rule is blocked (checked densely
    here, word by word); the shortcut that skips those stretches returns the same path."""
    planner, goal, result = _leave_search(sample_zone, params, spot_id)
    assert result.found and result.expansions == 0  # the candidate stage's answer
    assert result.ruled_out_to_end and result.ruled_out_to_end[0] == 0
    poses, checker, step = result.poses, planner.base_checker, params.search.step_m
    along = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1])))])
    end = tuple(poses[-1])
    for i in result.ruled_out_to_end:
        start = tuple(poses[i])
        for path in reeds_shepp_paths(start, end, 5.0):
            if path.length_m >= along[-1] - along[i] - 0.05:
                break
            if not path.obeys(goal.start_direction if i == 0 else None, goal.final_direction, step):
                continue
            assert not checker.path_free(sample_path(start, path, params.search.sample_spacing_m)[0][1:])
    args = (result.poses, result.directions, checker, 5.0, params.search.sample_spacing_m, goal.start_direction,
            goal.final_direction)
    full = shortcut_path(*args, min_gear_run_m=step)
    skipped = shortcut_path(*args, min_gear_run_m=step, ruled_out_to_end=result.ruled_out_to_end,
                            shortest_span=result.shortest_span)
    for a, b in zip(full, skipped, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("spot_id", ["14.1", "14.3"])
def test_shortest_span_holds_no_shorter_word(sample_zone: ZoneMap, params: ZonePlannerParams, spot_id: str) -> None:
    """Between any two poses of the reported span (one obstacle-free shortest word) no Reeds-Shepp
    word, free or not, is shorter than the path between them."""
    _planner, _goal, result = _leave_search(sample_zone, params, spot_id)
    assert result.found and result.shortest_span is not None
    lo, hi = result.shortest_span
    assert 0 <= lo < hi < result.poses.shape[0]
    poses = result.poses
    along = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1])))])
    rng = np.random.default_rng(3)
    pairs = [(lo, hi)] + [tuple(sorted(rng.choice(np.arange(lo, hi + 1), 2, replace=False))) for _ in range(40)]
    for i, j in pairs:
        assert reeds_shepp_length(tuple(poses[i]), tuple(poses[j]), 5.0) >= along[j] - along[i] - 0.05


def test_a_searched_path_reports_no_ruled_out_stretches(open_lot: Polygon, params: ZonePlannerParams) -> None:
    # a wall across the lot with a gap: no Reeds-Shepp word or lead combination gets through
    planner = ZonePlanner(open_lot, [box(18.0, 0.0, 20.0, 15.0)], params)
    search = HybridAStar(planner.base_checker, params.vehicle, params.search)
    result = search.search(Pose2D(5.0, 5.0, 0.0), SearchGoal(Pose2D(33.0, 5.0, 0.0), final_direction=1))
    assert result.found and result.expansions > 0
    assert result.ruled_out_to_end == ()
