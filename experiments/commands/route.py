"""``annieway route RNDF MDF [--json]``: plan a mission with the A* mission planner."""

from __future__ import annotations

import argparse
import json
from collections import Counter
from itertools import groupby

from annieway_gym.routing import MissionPlanner, Route, RouteError
from annieway_gym.types import Maneuver
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import RoadGraph
from experiments.cli import UserError
from experiments.commands._files import resolve

NAME = "route"
HELP = "route an MDF's checkpoints over its RNDF: edges, expected time, maneuvers"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rndf", help="RNDF file (or a shipped name: nqe, sample)")
    parser.add_argument("mdf", help="MDF file (or a shipped name: nqe-a, nqe-b1, nqe-b2, nqe-c, sample-mdf)")
    parser.add_argument("--json", action="store_true", help="print a JSON object instead of text")
    parser.add_argument("--block", action="append", default=[], metavar="FROM->TO",
                        help="mark an edge blocked before routing, e.g. 1.1.1->1.1.2 (repeatable)")
    parser.add_argument("--lenient", action="store_true", help="warn instead of failing on inconsistencies")


def plan_route(args: argparse.Namespace) -> tuple[RoadGraph, Route]:
    rndf_path, mdf_path = resolve(args.rndf, "RNDF"), resolve(args.mdf, "MDF")
    graph = RoadGraph.from_files(rndf_path, mdf_path, strict=not args.lenient)
    mission = read_mdf(mdf_path, graph.rndf, strict=not args.lenient).to_mission()
    for name in args.block:
        src, _, dst = name.partition("->")
        try:
            graph.mark_blocked(graph.edge_between(src.strip(), dst.strip()).index)
        except KeyError as exc:
            raise UserError(f"--block {name}: {exc.args[0]}") from None
    try:
        return graph, MissionPlanner(graph).plan(mission)
    except RouteError as exc:
        raise UserError(f"{mdf_path}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    graph, route = plan_route(args)
    if args.json:
        print(json.dumps(route.to_json(graph), indent=2))
        return 0
    print(f"{len(route.checkpoints)} checkpoints, {len(route.edges)} edges, "
          f"expected time {route.expected_time_s:.1f} s ({route.expected_time_s / 60:.1f} min)")
    counts = Counter(m.value for _, m in route.maneuvers)
    print("maneuvers: " + ", ".join(f"{k} {v}" for k, v in counts.most_common()))
    print("route:")
    for maneuver, group in groupby(route.maneuvers, key=lambda em: em[1]):
        items = [e for e, _ in group]
        first, last = graph.edge_name(items[0]), graph.edge_name(items[-1])
        span = first if len(items) == 1 else f"{first} .. {last} ({len(items)} edges)"
        marker = "  " if maneuver is Maneuver.FOLLOW_LANE else "* "
        print(f"  {marker}{maneuver.value:<18} {span}")
    return 0
