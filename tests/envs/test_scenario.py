"""Scenario files: events as data, errors that name the file and the event."""

from __future__ import annotations

import pytest

from envs.scenario import PlaceBlockade, ScenarioError, SpawnVehicle, load_scenario
from tests.envs.helpers import make


def test_yaml_round_trip(tmp_path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text("name: demo\nevents:\n"
                    "  - {type: spawn_vehicle, time_s: 1.0, route: ['1.1.1->1.1.2'], speed_mps: 3}\n"
                    "  - {type: blockade, time_s: 0.0, edge: '1.1.2->1.1.3'}\n", encoding="utf-8")
    sc = load_scenario(path)
    assert sc.name == "demo"
    assert isinstance(sc.events[0], PlaceBlockade) and isinstance(sc.events[1], SpawnVehicle)


def test_bad_event_names_file_and_index(tmp_path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("events:\n  - {type: pause, time_s: 1}\n  - {type: teleport, time_s: 2}\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"bad.yaml: event 1: unknown event type 'teleport'"):
        load_scenario(path)
    path.write_text("events:\n  - {type: pause, time: 1}\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"event 0: unknown key 'time'"):
        load_scenario(path)


def test_missing_scenario_file() -> None:
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario("/nonexistent/s.yaml")


def test_unknown_edge_in_event_is_named() -> None:
    with pytest.raises(ValueError, match=r"9\.9\.9"):
        make("annieway/LaneChange-v0", scenario=[{"type": "blockade", "time_s": 0.0, "edge": "9.9.9->9.9.8"}])


def test_shipped_scenarios_load() -> None:
    from pathlib import Path

    import envs

    files = sorted((Path(envs.__file__).parent / "scenarios").glob("*.yaml"))
    assert files
    for f in files:
        sc = load_scenario(f)
        env = make(sc.config.get("env_id", "annieway/LaneChange-v0"), scenario=str(f))
        env.reset(seed=0)
        for _ in range(3):
            env.step(0)
