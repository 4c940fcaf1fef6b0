"""The ``annieway`` command line: one subcommand per module in ``experiments.commands``.

Each command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
User mistakes (a bad file, an unknown id) are reported as one ``error:`` line and exit status 2,
never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType

from annieway_gym.world._lines import FormatError

# Order is the order of ``annieway --help``.
COMMAND_MODULES: tuple[str, ...] = (
    "experiments.commands.demo",
    "experiments.commands.map",
    "experiments.commands.route",
    "experiments.commands.statechart",
    "experiments.commands.envs",
    "experiments.commands.plan_zone",
    "experiments.commands.evaluate",
)


class UserError(Exception):
    """A mistake in what the user asked for; printed without a traceback."""


def _load(name: str) -> ModuleType:
    return importlib.import_module(name)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="annieway",
        description="The AnnieWAY behaviour planner, DARPA Urban Challenge route networks and urban driving "
                    "environments.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in COMMAND_MODULES:
        module = _load(module_name)
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except (FormatError, UserError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
