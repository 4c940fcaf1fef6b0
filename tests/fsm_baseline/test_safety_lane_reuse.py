"""A predicted lane path cut at a stop line is kept while the object follows it: a new search
would end at the same line (the bench's vehicles approaching an intersection were searched anew
every cycle)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import fsm_baseline.safety as safety
from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from fsm_baseline.context import PlannerContext
from fsm_baseline.planner import AnnieWayPlanner
from tests.conftest import NQE_MDFS, NQE_RNDF


def _on(line: np.ndarray, station_m: float) -> Pose2D:
    st = cumulative_length(line)
    x, y = float(np.interp(station_m, st, line[:, 0])), float(np.interp(station_m, st, line[:, 1]))
    x2, y2 = float(np.interp(station_m + 0.5, st, line[:, 0])), float(np.interp(station_m + 0.5, st, line[:, 1]))
    return Pose2D(x, y, math.atan2(y2 - y, x2 - x))


def _setup(monkeypatch: pytest.MonkeyPatch) -> tuple[PlannerContext, object, list[object], safety.CollisionCheckStage]:
    graph = RoadGraph.from_files(NQE_RNDF, NQE_MDFS["c"])
    ctx = PlannerContext(AnnieWayPlanner().params)
    ctx.graph = graph
    edge = next(e for e in graph.edges if e.kind is EdgeKind.LANE and graph.nodes[e.dst].is_stop
                and e.length_m > 25.0)
    searches = []
    search = safety.predicted_path

    def counted(*args: object, **kwargs: object) -> np.ndarray:
        searches.append(args)
        return search(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(safety, "predicted_path", counted)
    return ctx, edge, searches, safety.CollisionCheckStage()


def test_a_path_cut_at_a_stop_line_is_searched_once(monkeypatch: pytest.MonkeyPatch) -> None:
    ctx, edge, searches, stage = _setup(monkeypatch)
    stops = stage._stop_points(ctx)
    lanes = []
    for k in range(6):  # 5 m/s for 0.6 s: 3 m on, still short of the line
        obj = TrackedObject(1, _on(edge.polyline, edge.length_m - 20.0 + 0.5 * k), 5.0)
        found = stage._lane_of(ctx, obj, 30.0, stops)
        assert found is not None
        lanes.append(found[0])
        assert found[0].length_m < 30.0  # the path ends at the stop line, short of the reach
    assert len(searches) == 1 and all(lane is lanes[0] for lane in lanes)


def test_a_cut_path_is_searched_anew_near_its_end(monkeypatch: pytest.MonkeyPatch) -> None:
    """Close to the line a new search may predict the car through it (pulling out): the kept path is not used."""
    ctx, edge, searches, stage = _setup(monkeypatch)
    stops = stage._stop_points(ctx)
    first = stage._lane_of(ctx, TrackedObject(1, _on(edge.polyline, edge.length_m - 20.0), 5.0), 30.0, stops)
    assert first is not None and first[0].length_m < 30.0
    near_end_m = first[0].length_m - 0.5 * safety.CUT_PATH_RENEW_M
    obj = TrackedObject(1, _on(first[0].path, near_end_m), 5.0)
    found = stage._lane_of(ctx, obj, 30.0, stops)
    assert found is not None and len(searches) == 2 and found[0] is not first[0]
