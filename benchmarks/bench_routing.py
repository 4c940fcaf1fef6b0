"""Routing benchmark: our A* against ``networkx.astar_path`` on the same graph and weights.

Routes every NQE mission (areas A, B1, B2, C) leg by leg with both searches in the same run,
checks that every leg costs the same, and prints the time per mission and the ratio. Also times
parsing the NQE RNDF (target: under 50 ms) and building its road graph.
"""

from __future__ import annotations

import itertools
import math
import statistics
import sys
import time
from collections.abc import Callable

import networkx as nx

from annieway_gym import DARPA_DIR
from annieway_gym.routing import MissionPlanner
from annieway_gym.world.graph_builder import build_road_graph
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.rndf import read_rndf

NQE_RNDF = DARPA_DIR / "nqe_rndf_2007-10-15.txt"
AREAS = ("a", "b1", "b2", "c")
REPEATS = 15


def best_of(fn: Callable[[], object], repeats: int = REPEATS) -> float:
    """Median wall time of ``fn`` in seconds over ``repeats`` runs (one warm-up first)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    parse_s = best_of(lambda: read_rndf(NQE_RNDF))
    rndf = read_rndf(NQE_RNDF)
    build_s = best_of(lambda: build_road_graph(rndf), repeats=5)
    graph = build_road_graph(rndf)
    print(f"parse NQE RNDF: {parse_s * 1e3:.1f} ms (target < 50 ms: {'ok' if parse_s < 0.05 else 'MISSED'})")
    print(f"build NQE road graph: {build_s * 1e3:.1f} ms ({len(graph.nodes)} nodes, {len(graph.edges)} edges)")
    print()
    print(f"{'mission':<10}{'legs':>6}{'ours [ms]':>12}{'networkx [ms]':>15}{'ratio':>8}  costs")
    failed = False
    ratios = []
    for area in AREAS:
        mission = read_mdf(DARPA_DIR / f"nqe_area_{area}_mdf.txt", rndf).to_mission()
        graph.apply_speed_limits(mission)
        planner = MissionPlanner(graph)
        nxg = graph.to_networkx(planner.costs)
        targets = [graph.checkpoint_node[c] for c in mission.checkpoints]
        legs = [(a, b) for a, b in itertools.pairwise(targets) if a != b]

        def ours(legs: list[tuple[int, int]] = legs, planner: MissionPlanner = planner) -> list[float]:
            out = []
            for a, b in legs:
                found = planner.shortest_path(a, b)
                out.append(math.inf if found is None else found[0])
            return out

        def peer(legs: list[tuple[int, int]] = legs, nxg: nx.DiGraph = nxg,
                 planner: MissionPlanner = planner) -> list[float]:
            out = []
            for a, b in legs:
                path = nx.astar_path(nxg, a, b, heuristic=planner.heuristic, weight="weight")
                out.append(sum(nxg[u][v]["weight"] for u, v in itertools.pairwise(path)))
            return out

        ours_costs, peer_costs = ours(), peer()
        same = all(math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-9) for x, y in zip(ours_costs, peer_costs, strict=True))
        failed |= not same
        t_ours, t_peer = best_of(ours), best_of(peer)
        ratios.append(t_peer / t_ours)
        print(f"NQE {area.upper():<6}{len(legs):>6}{t_ours * 1e3:>12.2f}{t_peer * 1e3:>15.2f}{t_peer / t_ours:>7.1f}x  "
              f"{'identical' if same else 'DIFFER'} ({sum(ours_costs):.1f} s)")
    worst = min(ratios)
    print()
    print(f"speed-up over networkx.astar_path: min {worst:.1f}x, median {statistics.median(ratios):.1f}x "
          f"(target >= 2x: {'ok' if worst >= 2 else 'MISSED'})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
