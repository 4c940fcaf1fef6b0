"""After the planner is built, its cycles compile nothing: every kernel of every planner kernel
module keeps the signatures it had after ``fsm_baseline.kernels.warm_up``, through a closed loop on
the NQE map with vehicles crossing and following (intersections, the moving traffic check, lane
searches, the collision check's stops and shifts, new route edges)."""

from __future__ import annotations

import importlib

from numba.core.registry import CPUDispatcher

from annieway_gym.types import Pose2D
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline import kernels
from fsm_baseline.planner import AnnieWayPlanner
from tests.conftest import NQE_MDFS, NQE_RNDF
from tests.fsm_baseline.planner_loop import lane_traffic, run


def _signatures() -> dict[str, list[object]]:
    out = {}
    for name in kernels.KERNEL_MODULES:
        for attr, value in vars(importlib.import_module(name)).items():
            if isinstance(value, CPUDispatcher):
                out[f"{name}.{attr}"] = list(value.signatures)
    return out


def test_no_cycle_compiles_after_the_warm_up() -> None:
    graph = RoadGraph.from_files(NQE_RNDF, NQE_MDFS["c"])
    mission = read_mdf(NQE_MDFS["c"], graph.rndf).to_mission()
    cp0 = graph.nodes[graph.checkpoint_node[mission.checkpoints[0]]]
    start = Pose2D(cp0.x_m, cp0.y_m, cp0.heading_rad)
    world = lane_traffic(graph, start, seed=9, count=20, radius_m=150.0)
    planner = AnnieWayPlanner()  # warms the kernels up
    before = _signatures()
    # the entry kernels are compiled (or loaded) already; helpers called only from kernels have none of
    # their own (they are compiled within their callers)
    assert sum(bool(sigs) for sigs in before.values()) >= 20
    result = run(graph, mission, start, world, duration_s=60.0, planner=planner)
    assert "Intersection" in " ".join(result.leaf) and result.leaf[-1] != "Error"
    assert _signatures() == before
