"""``annieway envs``: the registered environment ids, what each is, and its default action/observation."""

from __future__ import annotations

import argparse
import importlib

from annieway_gym.registration import ENVS

NAME = "envs"
HELP = "list the registered annieway gymnasium environments"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ids", action="store_true", help="print only the ids, one per line")


def run(args: argparse.Namespace) -> int:
    for env_id, (entry_point, description) in ENVS.items():
        if args.ids:
            print(env_id)
            continue
        module, _, cls_name = entry_point.partition(":")
        config = getattr(importlib.import_module(module), cls_name).default_config()
        print(f"{env_id:26s} {description}")
        print(f"{'':26s} action={config['action']['type']} observation={config['observation']['type']}")
    return 0
