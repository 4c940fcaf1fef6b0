"""The evaluation loop and ``annieway evaluate``: both files, the required keys, JSON safety, user errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from experiments.cli import main
from experiments.evaluate import (
    EvaluationError,
    env_config_for,
    evaluate,
    json_safe,
    merge_config,
    parse_config_overrides,
)

ENV = "annieway/Intersection-v0"
EPISODE_KEYS = {"seed", "success", "route_completion", "collisions", "at_fault_collisions", "darpa",
                "states_visited", "env_id", "policy", "episode", "steps", "termination", "error", "judge_missing",
                "mean_cycle_time_ms", "env_success", "sim_time_s"}
SUMMARY_KEYS = {"policy", "env_id", "episodes", "seed", "seeds", "config", "success_rate", "env_success_rate",
                "mean_route_completion", "collisions", "at_fault_collisions", "criteria", "criteria_pass_rate",
                "mean_cycle_time_ms", "states_visited", "errors", "judge_missing", "wall_time_s"}


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.mark.parametrize("policy", ["fsm", "idm", "random"])
def test_two_episode_run_writes_both_files(policy: str, tmp_path: Path) -> None:
    summary = evaluate(policy, ENV, 2, 7, {"duration": 8.0}, tmp_path, progress=False)
    records = read_jsonl(tmp_path / "episodes.jsonl")
    assert len(records) == 2
    assert [r["seed"] for r in records] == [7, 8]
    for r in records:
        assert EPISODE_KEYS <= set(r), EPISODE_KEYS - set(r)
        assert r["policy"] == policy and r["env_id"] == ENV
        assert r["judge_missing"] is False and r["error"] is None
        assert isinstance(r["success"], bool)
        assert 0.0 <= r["route_completion"] <= 1.0
        assert isinstance(r["at_fault_collisions"], int)
        assert r["darpa"] and all(set(c) == {"value", "pass"} and c["pass"] in (True, False, None)
                                  for c in r["darpa"].values())
        assert isinstance(r["states_visited"], list)
        if policy == "fsm":
            assert "Active" in r["states_visited"]
        else:
            assert r["states_visited"] == []
    data = json.loads((tmp_path / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(data), SUMMARY_KEYS - set(data)
    assert data["episodes"] == 2 and data["seeds"] == [7, 8]
    assert data["config"]["action"]["type"] == ("meta" if policy == "random" else "trajectory")
    assert data["config"]["duration"] == 8.0
    assert summary.success_rate == data["success_rate"]
    wins = sum(r["success"] for r in records)
    assert data["success_rate"] == wins / 2
    for name, c in data["criteria"].items():
        exercised = [r["darpa"][name]["pass"] for r in records if r["darpa"][name]["pass"] is not None]
        assert c["exercised"] == len(exercised) and c["passed"] == sum(exercised)
        assert c["pass_rate"] == (sum(exercised) / len(exercised) if exercised else None)
    assert data["collisions"] == sum(r["collisions"] for r in records)


def test_the_same_seed_gives_the_same_records(tmp_path: Path) -> None:
    a = evaluate("idm", ENV, 1, 3, {"duration": 5.0}, tmp_path / "a", progress=False).records[0]
    b = evaluate("idm", ENV, 1, 3, {"duration": 5.0}, tmp_path / "b", progress=False).records[0]
    volatile = {"wall_time_s", "mean_cycle_time_ms", "max_cycle_time_ms"}
    assert {k: v for k, v in a.items() if k not in volatile} == {k: v for k, v in b.items() if k not in volatile}


def test_cli_evaluate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["evaluate", "--policy", "idm", "--env", ENV, "--episodes", "1", "--seed", "2", "--no-progress",
                 "--config", "duration=4", "vehicles_count=2", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "success rate" in out and "DARPA criteria" in out and "stop_line" in out
    assert (tmp_path / "episodes.jsonl").is_file() and (tmp_path / "summary.json").is_file()
    assert json.loads((tmp_path / "summary.json").read_text())["config"]["vehicles_count"] == 2


@pytest.mark.parametrize(("argv", "needle"), [
    (["--config", "no_such_key=1"], "no_such_key"),
    (["--config", "duration"], "'duration': expected KEY=VALUE"),
    (["--config", "=3"], "expected KEY=VALUE"),
    (["--config", "duration=-1"], "duration"),
    (["--config", "action.type=meta"], "action.type"),
    (["--policy", "nope"], "unknown policy 'nope'"),
    (["--env", "annieway/Nope-v0"], "unknown env id 'annieway/Nope-v0'"),
    (["--episodes", "0"], "--episodes"),
])
def test_cli_user_errors_exit_2(argv: list[str], needle: str, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    base = {"--policy": "idm", "--env": ENV, "--out": str(tmp_path)}
    for flag in ("--policy", "--env"):
        if flag in argv:
            base.pop(flag)
    args = ["evaluate", *[x for kv in base.items() for x in kv], "--no-progress", *argv]
    code = main(args)
    _, err = capsys.readouterr()
    assert code == 2
    assert err.startswith("error: ") and needle in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_parse_config_overrides() -> None:
    got = parse_config_overrides(["duration=20", "rndf=maps/a b.txt", "pauses=[[1, 2]]", "judge=false",
                                  "action.target_speeds=[0, 5]", "reward_weights.progress=2.5", "name=null"])
    assert got == {"duration": 20, "rndf": "maps/a b.txt", "pauses": [[1, 2]], "judge": False,
                   "action": {"target_speeds": [0, 5]}, "reward_weights": {"progress": 2.5}, "name": None}
    with pytest.raises(EvaluationError, match="already given a value"):
        parse_config_overrides(["a=1", "a.b=2"])


def test_env_config_merges_the_policy_action_type() -> None:
    assert env_config_for("random", {"action": {"target_speeds": [0, 4]}}) == {
        "action": {"type": "meta", "target_speeds": [0, 4]}}
    assert merge_config({"a": {"b": 1, "c": 2}}, {"a": {"c": 3}, "d": 4}) == {"a": {"b": 1, "c": 3}, "d": 4}


def test_json_safe() -> None:
    got = json_safe({"nan": math.nan, "inf": np.float64(math.inf), "i": np.int64(3), "b": np.bool_(True),
                     "arr": np.array([1.0, math.nan]), "t": (1, 2), "s": {"b", "a"}, "p": Path("x")})
    assert got == {"nan": None, "inf": None, "i": 3, "b": True, "arr": [1.0, None], "t": [1, 2], "s": ["a", "b"],
                   "p": "x"}
    json.dumps(got, allow_nan=False)


@pytest.mark.slow
def test_demo_evaluates_the_fsm_on_every_env(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["demo", "--out", str(tmp_path), "--episodes", "1"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "NQE area A" in out and "FSM policy on the annieway envs" in out
    for env in ("Intersection-v0", "LaneChange-v0", "Zone-v0", "Mission-v0"):
        assert f"annieway/{env}" in out
        summary = json.loads((tmp_path / "eval" / env / "summary.json").read_text())
        assert summary["policy"] == "fsm" and summary["episodes"] == 1 and summary["judge_missing"] == 0
