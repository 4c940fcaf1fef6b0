"""After the planner is built, its cycles compile nothing: every kernel of every planner kernel
module keeps the signatures it had after ``fsm_baseline.kernels.warm_up``, through a closed loop on
the NQE map with vehicles crossing and following (intersections, the moving traffic check, lane
searches, the collision check's stops and shifts, new route edges)."""

from __future__ import annotations

import importlib
import math

import numpy as np
from numba.core.registry import CPUDispatcher

from annieway_gym.types import Pose2D, TrackedObject
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from fsm_baseline import kernels
from fsm_baseline.planner import AnnieWayPlanner
from tests.conftest import NQE_MDFS, NQE_RNDF
from tests.fsm_baseline.planner_loop import run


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
    rng = np.random.default_rng(9)
    lanes = [m.edge for m in graph.nearest_edges(start, max_distance_m=150.0, heading_weight_m_per_rad=0.0)
             if graph.edges[m.edge].kind in (EdgeKind.LANE, EdgeKind.VIRTUAL) and graph.edges[m.edge].length_m > 10]
    picks = [(int(e), float(rng.uniform(0, graph.edges[e].length_m)), float(rng.uniform(1, 7)))
             for e in rng.choice(lanes, size=min(20, len(lanes)), replace=False)]

    def world(t: float) -> tuple[list[TrackedObject], list[object], None]:
        out = []
        for k, (edge, s0, v) in enumerate(picks):
            line = graph.edges[edge].polyline
            st = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
            s = (s0 + v * t) % float(st[-1])
            x, y = float(np.interp(s, st, line[:, 0])), float(np.interp(s, st, line[:, 1]))
            x2, y2 = float(np.interp(s + 0.5, st, line[:, 0])), float(np.interp(s + 0.5, st, line[:, 1]))
            out.append(TrackedObject(k + 1, Pose2D(x, y, math.atan2(y2 - y, x2 - x)), v))
        return out, [], None

    planner = AnnieWayPlanner()  # warms the kernels up
    before = _signatures()
    # the entry kernels are compiled (or loaded) already; helpers called only from kernels have none of
    # their own (they are compiled within their callers)
    assert sum(bool(sigs) for sigs in before.values()) >= 20
    result = run(graph, mission, start, world, duration_s=60.0, planner=planner)
    assert "Intersection" in " ".join(result.leaf) and result.leaf[-1] != "Error"
    assert _signatures() == before
