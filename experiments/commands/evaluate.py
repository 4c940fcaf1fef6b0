"""``annieway evaluate``: seeded episodes of one policy on one env, written as JSON lines and a summary.

    annieway evaluate --policy fsm --env annieway/Intersection-v0 --episodes 10 --seed 0 --out out/eval
    annieway evaluate --policy idm --env annieway/Mission-v0 --config rndf=nqe mdf=nqe-b1 duration=120

``--config KEY=VALUE`` sets an env config key (values are JSON where they parse, else strings;
``a.b=1`` sets a nested key); for ``rndf``/``mdf`` the shipped DARPA files may be named by their
short names (``nqe``, ``nqe-a``, ``sample``...). Record format: ``docs/evaluate.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console
from rich.table import Table

from experiments.cli import UserError
from experiments.commands._files import resolve
from experiments.evaluate import EvaluationError, Summary, evaluate, parse_config_overrides
from policies.registry import policy_names

NAME = "evaluate"
HELP = "run seeded episodes of a policy on an env; write episodes.jsonl and summary.json, print a summary"

FILE_KEYS = ("rndf", "mdf")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True, help=f"policy name ({', '.join(policy_names())})")
    parser.add_argument("--env", required=True, help="env id, e.g. annieway/Intersection-v0")
    parser.add_argument("--episodes", type=int, default=10, help="number of episodes (default: 10)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode; then seed+1, ... (default: 0)")
    parser.add_argument("--config", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                        help="env config overrides, e.g. duration=20 rndf=PATH mdf=PATH")
    parser.add_argument("--out", default=None, help="output folder (default: out/eval/POLICY-ENV)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    try:
        overrides = parse_config_overrides(args.config)
    except EvaluationError as exc:
        raise UserError(str(exc)) from None
    for key in FILE_KEYS:
        if isinstance(overrides.get(key), str):
            overrides[key] = str(resolve(overrides[key], f"--config {key}"))
    out = Path(args.out) if args.out else Path("out/eval") / f"{args.policy}-{args.env.replace('/', '_')}"
    try:
        summary = evaluate(args.policy, args.env, args.episodes, args.seed, overrides, out,
                           progress=not args.no_progress)
    except EvaluationError as exc:
        raise UserError(str(exc)) from None
    console = Console(width=max(Console().width, 100))
    console.print(summary_table(summary))
    console.print(criteria_table(summary))
    console.print(f"episodes: {out / 'episodes.jsonl'}  summary: {out / 'summary.json'}")
    return 0


def fmt(value: float | None, spec: str = ".2f", scale: float = 1.0, suffix: str = "") -> str:
    """A number for a table; ``-`` for None."""
    return "-" if value is None else f"{value * scale:{spec}}{suffix}"


def summary_table(s: Summary) -> Table:
    table = Table(title=f"{s.policy} on {s.env_id}: {s.episodes} episodes, seeds {s.seed}..{s.seed + s.episodes - 1}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    rows = [("success rate (judge)", fmt(s.success_rate, ".0%")),
            ("success rate (env)", fmt(s.env_success_rate, ".0%")),
            ("mean route completion", fmt(s.mean_route_completion, ".0%")),
            ("collisions / at fault", f"{s.collisions} / {s.at_fault_collisions}"),
            ("episodes with an at-fault collision", str(s.episodes_with_at_fault_collision)),
            ("DARPA criteria pass rate", fmt(s.criteria_pass_rate, ".0%")),
            ("mean / max policy cycle (ms)", f"{fmt(s.mean_cycle_time_ms)} / {fmt(s.max_cycle_time_ms)}"),
            ("episodes ended in an error", str(s.errors)),
            ("episodes without a judge report", str(s.judge_missing)),
            ("wall time (s)", f"{s.wall_time_s:.1f}")]
    for name, value in rows:
        table.add_row(name, value)
    return table


def criteria_table(s: Summary) -> Table:
    table = Table(title="DARPA criteria (exercised = episodes where the criterion applied)")
    for col in ("criterion", "exercised", "passed", "pass rate"):
        table.add_column(col, justify="left" if col == "criterion" else "right")
    for name, c in sorted(s.criteria.items()):
        table.add_row(name, str(c.exercised), str(c.passed), fmt(c.pass_rate, ".0%"))
    return table
