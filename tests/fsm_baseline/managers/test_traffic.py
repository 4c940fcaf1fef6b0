"""The moving traffic check on a priority crossing: the ego waits at the south stop line, a car
comes from the west on the priority road (lane 3.1, eastbound along y = -2)."""

from __future__ import annotations

import numpy as np
import pytest

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.road_graph import RoadGraph
from envs.maps import graph_from_text, intersection_rndf
from fsm_baseline.managers.traffic import MovingTrafficCheck, ego_clear_times


@pytest.fixture(scope="module")
def graph() -> RoadGraph:
    return graph_from_text(intersection_rndf("priority", 80.0), "<priority crossing>")


def ego_path(graph: RoadGraph) -> np.ndarray:
    """South entry straight through to the north exit: x = 2, from the stop line (y = -9) to y = 20."""
    connector = graph.edge_between("4.1.4", "2.2.1").polyline
    return np.vstack([connector, [[2.0, 20.0]]])


def car_from_west(x_m: float, speed_mps: float) -> TrackedObject:
    return TrackedObject(5, Pose2D(x_m, -2.0, 0.0), speed_mps)


def check(graph: RoadGraph, car: TrackedObject, clear: np.ndarray | None = None, entry_s: float = 2.0,
          time_s: float = 0.0, mtc: MovingTrafficCheck | None = None):
    path = ego_path(graph)
    if clear is None:
        clear = ego_clear_times(cumulative_length(path), 0.0, 1.05, 4.5, 5.0)
    mtc = mtc or MovingTrafficCheck(merge_gap_s=10.0, merge_spacing_m=8.0, hysteresis_s=1.0, horizon_s=15.0,
                                    conflict_radius_m=1.6, clear_margin_s=3.0)
    return mtc.check(time_s, graph, path, clear, [car], ego_entry_s=entry_s)


@pytest.mark.parametrize(("x_m", "speed_mps", "free", "why"), [
    (-78.0, 6.0, True, "arrives ~13 s out: a gap of more than 10 s after the ego enters (at 2 s)"),
    (-40.0, 10.0, False, "arrives ~4 s out"),
    (-60.0, 6.0, False, "arrives ~10 s out: under 10 s after the ego enters"),
    (-4.0, 0.0, False, "stands within 8 m of the conflict point"),
])
def test_gap_acceptance(graph: RoadGraph, x_m: float, speed_mps: float, free: bool, why: str) -> None:
    result = check(graph, car_from_west(x_m, speed_mps))
    assert result.free is free, why
    assert result.conflicts  # the priority road crosses the ego's path


def test_the_gap_counts_from_the_ego_entering_not_from_it_clearing(graph: RoadGraph) -> None:
    """DARPA: pull in when traffic leaves a 10 s gap. The car arrives ~13 s out and ~8 s after the
    ego has cleared the crossing: the gap is enough (asking 10 s after clearing would wait)."""
    result = check(graph, car_from_west(-78.0, 6.0))
    conflict = result.conflicts[0]
    assert 5.0 < conflict.gap_s < 10.0
    assert result.free


def test_the_other_must_arrive_well_after_the_ego_has_cleared(graph: RoadGraph) -> None:
    """A slow crossing (cleared at 11 s) against a car arriving at ~13 s: under the 3 s margin."""
    path = ego_path(graph)
    slow = np.full(len(path), 11.0)
    assert not check(graph, car_from_west(-78.0, 6.0), clear=slow).free
    assert check(graph, car_from_west(-78.0, 6.0), clear=np.full(len(path), 9.0)).free


def test_a_late_entry_needs_a_later_arrival(graph: RoadGraph) -> None:
    assert check(graph, car_from_west(-78.0, 6.0), entry_s=2.0).free
    assert not check(graph, car_from_west(-78.0, 6.0), entry_s=4.0).free


def test_go_only_after_the_check_held_for_the_hysteresis(graph: RoadGraph) -> None:
    mtc = MovingTrafficCheck(hysteresis_s=1.0, conflict_radius_m=1.6)
    car = car_from_west(-78.0, 6.0)
    first = check(graph, car, time_s=0.0, mtc=mtc)
    assert first.free and not first.go
    assert check(graph, car, time_s=0.5, mtc=mtc).go is False
    assert check(graph, car, time_s=1.0, mtc=mtc).go is True
    assert check(graph, car_from_west(-40.0, 10.0), time_s=1.1, mtc=mtc).go is False  # blocked resets it
