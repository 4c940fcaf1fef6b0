"""drive(): the curve speeds kept per route-ahead polyline give the trajectory computed afresh."""

from __future__ import annotations

import numpy as np

from annieway_gym.types import Pose2D, Trajectory
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.context import PlannerContext
from fsm_baseline.motion import paths
from tests.conftest import NQE_MDFS, NQE_RNDF
from tests.fsm_baseline.planner_loop import run


def _same(a: Trajectory, b: Trajectory) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f))
               for f in ("t_s", "x_m", "y_m", "yaw_rad", "v_mps", "a_mps2", "curvature_1pm"))


def _context_after_8_s() -> tuple[RoadGraph, PlannerContext]:
    """The planner's context after 8 s of NQE area C's mission (a route ahead with curves and limits)."""
    graph = RoadGraph.from_files(NQE_RNDF, NQE_MDFS["c"])
    mission = read_mdf(NQE_MDFS["c"], graph.rndf).to_mission()
    cp0 = graph.nodes[graph.checkpoint_node[mission.checkpoints[0]]]
    result = run(graph, mission, Pose2D(cp0.x_m, cp0.y_m, cp0.heading_rad), duration_s=8.0)
    assert result.planner is not None
    return graph, result.planner.context


def test_cached_curve_speeds_give_the_fresh_trajectory() -> None:
    _, ctx = _context_after_8_s()
    scene = ctx.require_scene()
    assert not scene.ahead.polyline.flags.writeable  # the route ahead is shared read-only: cacheable
    for kwargs in ({}, {"speed_cap_mps": 3.0}, {"stop_at_m": 12.0}, {"speed_cap_mps": 3.0}):
        kept = ctx.drive(**kwargs)
        assert ctx._curve_cache  # the route ahead's curve speeds are kept
        ctx._curve_cache.clear()
        paths._GEOMETRY.clear()
        assert _same(kept, ctx.drive(**kwargs))
    own = np.array(scene.ahead.polyline)  # a writeable path: nothing kept for it
    ctx._curve_cache.clear()
    given = ctx.drive(path=own, path_station_m=scene.ahead.ego_station_m)
    assert not ctx._curve_cache
    assert _same(given, ctx.drive(path=own, path_station_m=scene.ahead.ego_station_m))


def test_limits_ahead_equal_the_limit_of_each_vertex_edge() -> None:
    graph, ctx = _context_after_8_s()
    scene, route, p = ctx.require_scene(), ctx.route, ctx.params
    assert route is not None
    expected = []
    for i in scene.ahead.vertex_route_index.tolist():  # vertex by vertex: the form it replaces
        edge = graph.edges[route.edges[i]]
        mps = edge.max_speed_mps if edge.max_speed_mps is not None else p.default_speed_mps
        expected.append(max(mps - p.speed_limit_margin_mps, 0.5))
    got = ctx._limits_ahead(scene)
    assert got.dtype == np.float64 and got.tolist() == expected
