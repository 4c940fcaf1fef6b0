"""The evaluation loop: seeded episodes of one policy on one env, one JSON record each, and a summary.

``evaluate("fsm", "annieway/Intersection-v0", episodes=5, seed=0, config_overrides={}, out_dir=...)``
runs episodes with seeds ``seed, seed + 1, ...``, writes ``episodes.jsonl`` (one record per
episode, flushed as it ends) and ``summary.json`` to ``out_dir`` and returns a :class:`Summary`.
Every number comes from the env's judge report (``info["judge"]`` at the episode's end) or from
the env's and policy's info; a value the episode did not produce is ``null``, never a default.
The record format is documented in ``docs/evaluate.md``.
"""

from __future__ import annotations

import copy
import enum
import json
import math
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from policies.base import Policy
from policies.registry import UnknownPolicyError, make_policy, policy_action_type, policy_env_defaults

# judge keys lifted into their own record fields (everything else is copied as a metric)
_JUDGE_STRUCTURED = ("darpa", "darpa_events", "score", "collision_events")
# keys every record has, null where the episode did not give them
REQUIRED_METRICS = ("success", "route_completion", "collisions", "at_fault_collisions")
MAX_STEPS_PER_EPISODE = 100_000  # a guard against an env that never ends; the env's duration ends it first


class EvaluationError(ValueError):
    """A request the loop cannot run: unknown env or policy, bad config override, env without an EpisodeInit."""


@dataclass
class CriterionSummary:
    """How often a DARPA criterion was exercised and passed over the episodes."""

    exercised: int = 0
    passed: int = 0

    @property
    def failed(self) -> int:
        return self.exercised - self.passed

    @property
    def pass_rate(self) -> float | None:
        return self.passed / self.exercised if self.exercised else None

    def to_dict(self) -> dict[str, Any]:
        return {"exercised": self.exercised, "passed": self.passed, "failed": self.failed,
                "pass_rate": self.pass_rate}


@dataclass
class Summary:
    """The aggregate of one evaluation run (``summary.json``); ``records`` are the episode records."""

    policy: str
    env_id: str
    episodes: int
    seed: int
    config: dict[str, Any]
    success_rate: float | None  # successes / episodes (an episode without a judge report is no success)
    env_success_rate: float | None  # the env's own ``info["is_success"]`` at the episode's end, for comparison
    mean_route_completion: float | None
    collisions: int
    at_fault_collisions: int
    episodes_with_at_fault_collision: int
    criteria: dict[str, CriterionSummary]
    mean_cycle_time_ms: float | None
    max_cycle_time_ms: float | None
    states_visited: dict[str, int]  # state -> episodes that visited it
    errors: int  # episodes that ended in an env or policy error
    judge_missing: int  # episodes without a judge report
    wall_time_s: float
    out_dir: str
    records: list[dict[str, Any]] = field(default_factory=list, repr=False)

    @property
    def criteria_pass_rate(self) -> float | None:
        """Passed / exercised over every criterion and episode (``None`` if nothing was exercised)."""
        exercised = sum(c.exercised for c in self.criteria.values())
        return sum(c.passed for c in self.criteria.values()) / exercised if exercised else None

    def to_dict(self) -> dict[str, Any]:
        return json_safe({
            "policy": self.policy, "env_id": self.env_id, "episodes": self.episodes, "seed": self.seed,
            "seeds": list(range(self.seed, self.seed + self.episodes)), "config": self.config,
            "success_rate": self.success_rate,
            "env_success_rate": self.env_success_rate, "mean_route_completion": self.mean_route_completion,
            "collisions": self.collisions, "at_fault_collisions": self.at_fault_collisions,
            "episodes_with_at_fault_collision": self.episodes_with_at_fault_collision,
            "criteria_pass_rate": self.criteria_pass_rate,
            "criteria": {k: v.to_dict() for k, v in sorted(self.criteria.items())},
            "mean_cycle_time_ms": self.mean_cycle_time_ms, "max_cycle_time_ms": self.max_cycle_time_ms,
            "states_visited": dict(sorted(self.states_visited.items())), "errors": self.errors,
            "judge_missing": self.judge_missing, "wall_time_s": self.wall_time_s, "out_dir": self.out_dir,
        })


# --- config overrides -----------------------------------------------------------------------------
def parse_config_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["duration=20", "action.target_speeds=[0, 5]", "rndf=maps/x.txt"]`` -> a nested config dict.

    A value is read as JSON where it parses (numbers, true/false, null, lists, objects), otherwise
    kept as the string; a dotted key sets an entry of a nested mapping.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise EvaluationError(f"bad --config {item!r}: expected KEY=VALUE")
        try:
            value: Any = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise EvaluationError(f"bad --config {item!r}: {part!r} was already given a value")
            node = child
        node[parts[-1]] = value
    return out


def merge_config(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` applied, merging nested mappings key by key."""
    out = copy.deepcopy(dict(base))
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_config(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def env_config_for(policy_name: str, config_overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The env config an evaluation uses: the policy's needs (its action type, its cycle rate), then the
    overrides."""
    action_type = policy_action_type(policy_name)
    base = {"action": {"type": action_type}, **policy_env_defaults(policy_name)}
    config = merge_config(base, config_overrides)
    action = config.get("action")
    if not isinstance(action, Mapping) or action.get("type") != action_type:
        got = action.get("type") if isinstance(action, Mapping) else action
        raise EvaluationError(f"config key 'action.type' is {got!r}, but policy {policy_name!r} emits "
                              f"{action_type!r} actions")
    return config


def make_env(env_id: str, config: Mapping[str, Any]) -> Any:
    """``gymnasium.make`` with the config; unknown ids and config the env rejects raise EvaluationError."""
    import gymnasium

    import annieway_gym  # noqa: F401 - registers the annieway ids

    if env_id not in gymnasium.registry:
        known = ", ".join(sorted(k for k in gymnasium.registry if k.startswith("annieway/")))
        raise EvaluationError(f"unknown env id {env_id!r} (annieway envs: {known})")
    try:
        return gymnasium.make(env_id, config=dict(config))
    except (ValueError, TypeError, KeyError) as exc:
        raise EvaluationError(f"env {env_id} rejected the config: {exc}") from exc


# --- JSON ----------------------------------------------------------------------------------------
def json_safe(value: Any) -> Any:
    """Plain JSON values: NaN and inf become None, numpy scalars and arrays Python values, enums their value."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, enum.Enum):
        return json_safe(value.value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        items = sorted(value, key=str) if isinstance(value, set | frozenset) else value
        return [json_safe(v) for v in items]
    if isinstance(value, Path):
        return str(value)
    return str(value)


# --- one episode ---------------------------------------------------------------------------------
def run_episode(env: Any, policy: Policy, seed: int) -> dict[str, Any]:
    """One seeded episode; the record (see ``docs/evaluate.md``), not yet JSON-sanitised."""
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed)
    init = info.get("episode")
    if init is None:
        raise EvaluationError("the env's reset gave no EpisodeInit in info['episode']")
    world = info.get("world")
    if world is None:
        raise EvaluationError("the env's reset gave no WorldSnapshot in info['world']")
    policy.reset(init, seed=seed)
    steps = 0
    termination = "max_steps"
    error: str | None = None
    cycle_s: list[float] = []
    policy_info: dict[str, Any] = {}
    while steps < MAX_STEPS_PER_EPISODE:
        try:
            action = policy.act(obs, world)
        except Exception as exc:  # a policy crash ends the episode and is reported, not hidden
            termination, error = "error", f"policy raised {type(exc).__name__}: {exc}"
            break
        policy_info = policy.info()
        if isinstance(policy_info.get("cycle_time_s"), float):
            cycle_s.append(policy_info["cycle_time_s"])
        try:
            obs, _, terminated, truncated, info = env.step(action)
        except ValueError as exc:  # the env rejects an invalid action with ValueError
            termination, error = "error", f"env rejected the action: {exc}"
            break
        steps += 1
        world = info["world"]
        if terminated or truncated:
            termination = "terminated" if terminated else "truncated"
            break
    policy_info = policy.info() or policy_info
    record: dict[str, Any] = {"seed": seed, "steps": steps, "termination": termination, "error": error}
    judge = info.get("judge") if termination in ("terminated", "truncated") else None
    record["judge_missing"] = judge is None
    record["judge_error"] = info.get("judge_error")
    for key in REQUIRED_METRICS:
        record[key] = None
    record["darpa"] = {}
    if isinstance(judge, Mapping):
        for key, value in judge.items():
            if key not in _JUDGE_STRUCTURED and key not in ("seed", "steps", "termination", "error"):
                record[key] = value
        record["darpa"] = {name: {"value": c.get("value"), "pass": _pass_value(c.get("pass"))}
                           for name, c in dict(judge.get("darpa") or {}).items()}
        record["score"] = judge.get("score")
        record["collision_events"] = judge.get("collision_events")
        record["darpa_events"] = judge.get("darpa_events")
    record["env_success"] = info.get("is_success")
    record["checkpoints_reached"] = info.get("checkpoints_reached")
    record["checkpoints_total"] = info.get("checkpoints_total")
    record["sim_time_s"] = info.get("time_s")
    record["states_visited"] = list(policy_info.get("states_visited") or [])
    record["final_state"] = policy_info.get("active_state")
    record["policy_error"] = policy_info.get("error")
    record["policy_cycles"] = len(cycle_s)
    record["mean_cycle_time_ms"] = 1e3 * float(np.mean(cycle_s)) if cycle_s else None
    record["max_cycle_time_ms"] = 1e3 * float(np.max(cycle_s)) if cycle_s else None
    record["wall_time_s"] = time.perf_counter() - t0
    return record


def _pass_value(value: Any) -> bool | None:
    return None if value is None else bool(value)


# --- the loop ------------------------------------------------------------------------------------
def evaluate(policy_name: str, env_id: str, episodes: int, seed: int, config_overrides: Mapping[str, Any],
             out_dir: str | Path, progress: bool = True, policy_kwargs: Mapping[str, Any] | None = None
             ) -> Summary:
    """Run ``episodes`` seeded episodes and write ``episodes.jsonl`` and ``summary.json`` to ``out_dir``."""
    if episodes < 1:
        raise EvaluationError(f"episodes must be >= 1, got {episodes}")
    try:
        config = env_config_for(policy_name, config_overrides)
        policy = make_policy(policy_name, **dict(policy_kwargs or {}))
    except UnknownPolicyError as exc:
        raise EvaluationError(str(exc)) from exc
    env = make_env(env_id, config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    records: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    try:
        policy.attach(env.action_space)
        bar = tqdm(range(episodes), desc=f"{policy_name} on {env_id}", unit="ep", disable=not progress,
                   dynamic_ncols=True)
        with (out / "episodes.jsonl").open("w", encoding="utf-8") as fh:
            for i in bar:
                record = {"env_id": env_id, "policy": policy_name, "episode": i,
                          **run_episode(env, policy, seed + i)}
                record = json_safe(record)
                records.append(record)
                fh.write(json.dumps(record, allow_nan=False) + "\n")
                fh.flush()
                wins = sum(1 for r in records if r["success"])
                bar.set_postfix(success=f"{wins}/{len(records)}")
    finally:
        env.close()
    summary = summarise(policy_name, env_id, seed, config, records, time.perf_counter() - t0, str(out))
    (out / "summary.json").write_text(json.dumps(summary.to_dict(), indent=2, allow_nan=False) + "\n",
                                      encoding="utf-8")
    return summary


def summarise(policy_name: str, env_id: str, seed: int, config: Mapping[str, Any],
              records: Sequence[dict[str, Any]], wall_time_s: float, out_dir: str) -> Summary:
    """Aggregate episode records (as written to ``episodes.jsonl``)."""
    judged = [r for r in records if r.get("success") is not None]
    completions = [r["route_completion"] for r in records if r.get("route_completion") is not None]
    criteria: dict[str, CriterionSummary] = {}
    states: Counter[str] = Counter()
    cycles = [(r["mean_cycle_time_ms"], r["policy_cycles"]) for r in records
              if r.get("mean_cycle_time_ms") is not None and r.get("policy_cycles")]
    for r in records:
        for name, crit in (r.get("darpa") or {}).items():
            c = criteria.setdefault(name, CriterionSummary())
            if crit.get("pass") is not None:
                c.exercised += 1
                c.passed += int(bool(crit["pass"]))
        states.update(set(r.get("states_visited") or []))
    n_cycles = sum(n for _, n in cycles)
    max_cycle = [r["max_cycle_time_ms"] for r in records if r.get("max_cycle_time_ms") is not None]
    return Summary(
        policy=policy_name, env_id=env_id, episodes=len(records), seed=seed, config=json_safe(dict(config)),
        success_rate=sum(bool(r["success"]) for r in judged) / len(records) if judged else None,
        env_success_rate=sum(bool(r.get("env_success")) for r in records) / len(records) if records else None,
        mean_route_completion=float(np.mean(completions)) if completions else None,
        collisions=sum(int(r.get("collisions") or 0) for r in records),
        at_fault_collisions=sum(int(r.get("at_fault_collisions") or 0) for r in records),
        episodes_with_at_fault_collision=sum(1 for r in records if (r.get("at_fault_collisions") or 0) > 0),
        criteria=criteria,
        mean_cycle_time_ms=sum(m * n for m, n in cycles) / n_cycles if n_cycles else None,
        max_cycle_time_ms=max(max_cycle) if max_cycle else None,
        states_visited=dict(states), errors=sum(1 for r in records if r.get("termination") == "error"),
        judge_missing=sum(1 for r in records if r.get("judge_missing")), wall_time_s=wall_time_s,
        out_dir=out_dir, records=list(records))
