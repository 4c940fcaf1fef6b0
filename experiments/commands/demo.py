"""``annieway demo``: the main job that exists so far, end to end on the shipped NQE files and the envs.

Plans the NQE area A mission over the NQE route network and plots the map with the route, then
evaluates the FSM reference policy on every annieway env (a few seeded episodes each) and prints
the results table (each env's ``episodes.jsonl`` and ``summary.json`` under ``OUT/eval/``).
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

from rich.console import Console
from rich.table import Table

from annieway_gym import DARPA_DIR
from annieway_gym.registration import ENVS
from annieway_gym.routing import MissionPlanner
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.plot import save_map
from annieway_gym.world.road_graph import RoadGraph
from experiments.commands.evaluate import fmt
from experiments.evaluate import evaluate

NAME = "demo"
HELP = "plan the NQE missions, plot the area A route, evaluate the FSM policy on every env, print the tables"

NQE_RNDF = DARPA_DIR / "nqe_rndf_2007-10-15.txt"
NQE_AREAS = ("a", "b1", "b2", "c")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/demo", help="folder for the plots and evaluations (default: out/demo)")
    parser.add_argument("--episodes", type=int, default=3,
                        help="FSM episodes per env (default: 3; 0 skips the evaluation)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode (default: 0)")


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    table = Table(title="NQE missions routed by the A* mission planner")
    for col in ("mission", "checkpoints", "edges", "expected time (min)", "turns L/R/straight", "zone/park",
                "lane changes", "u-turns"):
        table.add_column(col, justify="right" if col != "mission" else "left")
    area_a_edges: list[int] = []
    graph = RoadGraph.from_files(NQE_RNDF)
    for area in NQE_AREAS:
        mdf = read_mdf(DARPA_DIR / f"nqe_area_{area}_mdf.txt", graph.rndf)
        mission = mdf.to_mission()
        graph.apply_speed_limits(mission)
        route = MissionPlanner(graph).plan(mission)
        c = Counter(m.value for _, m in route.maneuvers)
        table.add_row(f"NQE area {area.upper()}", str(len(route.checkpoints)), str(len(route.edges)),
                      f"{route.expected_time_s / 60:.1f}",
                      f"{c['turn_left']}/{c['turn_right']}/{c['straight']}",
                      str(c["enter_zone"] + c["park"] + c["leave_spot"] + c["exit_zone"]),
                      str(c["lane_change_left"] + c["lane_change_right"]), str(c["u_turn"]))
        if area == "a":
            area_a_edges = route.edges
            map_path = save_map(graph, out / "nqe_area_a_route.png", area_a_edges, title="NQE area A mission")
    console = Console(width=max(Console().width, 120))
    console.print(table)
    console.print(f"map with the area A route: {map_path}")
    if args.episodes > 0:
        console.print(evaluation_table(out / "eval", args.episodes, args.seed))
    return 0


# Mission-v0's default mission (NQE area A, 81 checkpoints) takes over half an hour of simulated
# driving; the demo drives the shorter area C mission (9 checkpoints, about 7 minutes).
DEMO_CONFIG: dict[str, dict[str, object]] = {"annieway/Mission-v0": {"mdf": str(DARPA_DIR / "nqe_area_c_mdf.txt")}}


def evaluation_table(out: Path, episodes: int, seed: int) -> Table:
    """The FSM policy on every registered env: ``episodes`` seeded episodes each."""
    seeds = f"seeds {seed}..{seed + episodes - 1}"
    table = Table(title=f"FSM policy on the annieway envs ({episodes} episodes each, {seeds})")
    table.add_column("env", no_wrap=True)
    for col in ("episodes", "success rate", "route completion", "at-fault collisions", "DARPA criteria pass rate",
                "mean planner cycle (ms)"):
        table.add_column(col, justify="right")
    for env_id in ENVS:
        config = DEMO_CONFIG.get(env_id, {})
        s = evaluate("fsm", env_id, episodes, seed, config, out / env_id.split("/")[-1], progress=True)
        table.add_row(env_id, str(s.episodes), fmt(s.success_rate, ".0%"), fmt(s.mean_route_completion, ".0%"),
                      str(s.at_fault_collisions), fmt(s.criteria_pass_rate, ".0%"), fmt(s.mean_cycle_time_ms))
    return table
