"""Policy names to factories: ``make_policy("fsm", **kwargs)``."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from policies.base import ActionType, Policy

PolicyFactory = Callable[..., Policy]

# name -> "module:Class"; imported on first use so that optional dependencies stay optional
_BUILTIN: dict[str, str] = {
    "fsm": "policies.fsm:FsmPolicy",
    "idm": "policies.idm:IdmPolicy",
    "random": "policies.random_policy:RandomPolicy",
}
_REGISTERED: dict[str, PolicyFactory] = {}


class UnknownPolicyError(ValueError):
    """A policy name that is not registered."""


def register_policy(name: str, factory: PolicyFactory) -> None:
    """Make ``factory`` available as ``name`` (replaces an earlier registration of that name)."""
    if not name or not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"policy name must be alphanumeric (with - or _), got {name!r}")
    _REGISTERED[name] = factory


def policy_names() -> list[str]:
    """Every registered policy name, sorted."""
    return sorted({*_BUILTIN, *_REGISTERED})


def policy_factory(name: str) -> PolicyFactory:
    """The factory behind ``name``; :class:`UnknownPolicyError` naming the known ones otherwise."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    target = _BUILTIN.get(name)
    if target is None:
        raise UnknownPolicyError(f"unknown policy {name!r} (known: {', '.join(policy_names())})")
    module_name, _, attr = target.partition(":")
    factory: PolicyFactory = getattr(importlib.import_module(module_name), attr)
    return factory


def policy_action_type(name: str) -> ActionType:
    """The action type a policy emits, without building it."""
    factory = policy_factory(name)
    action_type: ActionType = getattr(factory, "action_type", "trajectory")
    return action_type


def policy_env_defaults(name: str) -> dict[str, Any]:
    """The env config a policy is designed for (e.g. ``policy_frequency``), without building it."""
    return dict(getattr(policy_factory(name), "env_defaults", {}))


def make_policy(name: str, **kwargs: Any) -> Policy:
    """Build the policy registered as ``name`` with ``kwargs``."""
    return policy_factory(name)(**kwargs)
