"""``annieway map RNDF --out map.png``: plot a route network (and optionally a routed mission)."""

from __future__ import annotations

import argparse

from annieway_gym.routing import MissionPlanner
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.plot import save_map
from annieway_gym.world.road_graph import RoadGraph
from experiments.commands._files import resolve

NAME = "map"
HELP = "plot an RNDF's lanes, stop lines, checkpoints, zones and spots (with --mdf, also the route)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rndf", help="RNDF file (or a shipped name: nqe, sample)")
    parser.add_argument("--out", required=True, help="image file to write (.png, .svg, .pdf)")
    parser.add_argument("--mdf", help="MDF whose route is drawn over the map")
    parser.add_argument("--lenient", action="store_true", help="warn instead of failing on inconsistencies")


def run(args: argparse.Namespace) -> int:
    rndf_path = resolve(args.rndf, "RNDF")
    mdf_path = resolve(args.mdf, "MDF") if args.mdf else None
    graph = RoadGraph.from_files(rndf_path, mdf_path, strict=not args.lenient)
    route_edges = None
    if mdf_path is not None:
        mission = read_mdf(mdf_path, graph.rndf, strict=not args.lenient).to_mission()
        route_edges = MissionPlanner(graph).plan(mission).edges
    out = save_map(graph, args.out, route_edges)
    s = graph.summary()
    print(f"wrote {out}: {s['nodes']} nodes, {s['edges']} edges, {s['intersections']} intersections, "
          f"{s['zones']} zones" + (f", route of {len(route_edges)} edges" if route_edges else ""))
    return 0
