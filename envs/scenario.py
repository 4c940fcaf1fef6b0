"""Scenario events as data: spawn a vehicle, stall one, place a blockade, pause or resume the ego.

A scenario is a YAML file (or a dict, or a list of event dicts) like::

    name: blockade_on_route
    events:
      - {type: blockade, time_s: 0.0, edge: "1.1.2->1.1.3", station_m: 20.0, length_m: 2.0}
      - {type: spawn_vehicle, time_s: 3.0, route: ["1.2.1->1.2.2", "1.2.2->1.2.3"], speed_mps: 8.0}
      - {type: stall_vehicle, time_s: 10.0, vehicle_id: 1}
      - {type: pause, time_s: 20.0}
      - {type: resume, time_s: 25.0}

so that a suite is a list of scenario files, not code. Errors name the file and the event index.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class ScenarioError(ValueError):
    """A scenario that cannot be used: ``file: event N: what is wrong``."""


@dataclass(frozen=True, slots=True)
class SpawnVehicle:
    """An NPC appears at the start of ``route`` (edge names ``"a->b"``) at ``station_m``."""

    time_s: float
    route: tuple[str, ...]
    station_m: float = 0.0
    speed_mps: float | None = None
    desired_speed_mps: float | None = None


@dataclass(frozen=True, slots=True)
class StallVehicle:
    """NPC ``vehicle_id`` brakes to a standstill and stays there (a stalled car)."""

    time_s: float
    vehicle_id: int


@dataclass(frozen=True, slots=True)
class PlaceBlockade:
    """A blockade across edge ``edge`` (``"a->b"``) from ``station_m`` over ``length_m``."""

    time_s: float
    edge: str
    station_m: float = 10.0
    length_m: float = 1.5
    width_m: float | None = None  # None: the lane's width


@dataclass(frozen=True, slots=True)
class PauseEgo:
    """DARPA's pause radio: the ego brakes to a stop and the planner sees ``OperatorSignal.PAUSE``."""

    time_s: float


@dataclass(frozen=True, slots=True)
class ResumeEgo:
    time_s: float


Event = SpawnVehicle | StallVehicle | PlaceBlockade | PauseEgo | ResumeEgo
EVENT_TYPES: dict[str, type] = {"spawn_vehicle": SpawnVehicle, "stall_vehicle": StallVehicle,
                                "blockade": PlaceBlockade, "pause": PauseEgo, "resume": ResumeEgo}


@dataclass(frozen=True)
class Scenario:
    name: str
    events: tuple[Event, ...] = ()
    config: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<scenario>"


def _event(raw: Any, where: str) -> Event:  # noqa: C901  (one check per rule, each with its message)
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{where}: an event must be a mapping, got {type(raw).__name__}")
    kind = raw.get("type")
    if kind not in EVENT_TYPES:
        raise ScenarioError(f"{where}: unknown event type {kind!r} (expected one of {', '.join(EVENT_TYPES)})")
    cls = EVENT_TYPES[kind]
    fields = set(cls.__dataclass_fields__)  # type: ignore[attr-defined]
    args = {k: v for k, v in raw.items() if k != "type"}
    unknown = sorted(set(args) - fields)
    if unknown:
        raise ScenarioError(f"{where}: unknown key {unknown[0]!r} for event type {kind!r} "
                            f"(expected {', '.join(sorted(fields))})")
    if "time_s" not in args:
        raise ScenarioError(f"{where}: event {kind!r} needs 'time_s'")
    for key, value in args.items():
        if key in ("route", "edge"):
            continue
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise ScenarioError(f"{where}: {key} must be a number, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ScenarioError(f"{where}: {key} must be finite, got {value!r}")
    if args["time_s"] < 0:
        raise ScenarioError(f"{where}: time_s must be >= 0, got {args['time_s']!r}")
    if cls is SpawnVehicle:
        route = args.get("route")
        if not isinstance(route, Sequence) or isinstance(route, str) or not route or \
                not all(isinstance(r, str) and "->" in r for r in route):
            raise ScenarioError(f"{where}: spawn_vehicle needs 'route', a list of edge names 'a->b'")
        args["route"] = tuple(route)
    if cls is PlaceBlockade and not (isinstance(args.get("edge"), str) and "->" in args["edge"]):
        raise ScenarioError(f"{where}: blockade needs 'edge', an edge name 'a->b'")
    if cls is StallVehicle:
        if not isinstance(args.get("vehicle_id"), int):
            raise ScenarioError(f"{where}: stall_vehicle needs an integer 'vehicle_id'")
    if cls is PlaceBlockade and args.get("length_m", 1.5) <= 0:
        raise ScenarioError(f"{where}: length_m must be > 0")
    event: Event = cls(**args)
    return event


def parse_scenario(data: Any, source: str = "<scenario>") -> Scenario:
    """A scenario from parsed YAML: a mapping with ``events`` (and optional ``name``, ``config``)
    or a bare list of events."""
    if data is None:
        return Scenario(name="", source=source)
    if isinstance(data, Sequence) and not isinstance(data, str):
        data = {"events": list(data)}
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{source}: a scenario must be a mapping with 'events', got {type(data).__name__}")
    unknown = sorted(set(data) - {"name", "events", "config", "env", "description"})
    if unknown:
        raise ScenarioError(f"{source}: unknown scenario key {unknown[0]!r}")
    raw_events = data.get("events") or []
    if not isinstance(raw_events, Sequence) or isinstance(raw_events, str):
        raise ScenarioError(f"{source}: 'events' must be a list")
    events = tuple(_event(e, f"{source}: event {k}") for k, e in enumerate(raw_events))
    config = data.get("config") or {}
    if not isinstance(config, Mapping):
        raise ScenarioError(f"{source}: 'config' must be a mapping")
    return Scenario(name=str(data.get("name", Path(source).stem)), events=tuple(sorted(events, key=lambda e: e.time_s)),
                    config=dict(config), source=source)


def load_scenario(spec: str | Path | Mapping[str, Any] | Sequence[Any] | Scenario | None) -> Scenario:
    """From a file path, a mapping, a list of events or a :class:`Scenario`."""
    if spec is None:
        return Scenario(name="")
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, str | Path):
        path = Path(spec)
        if not path.is_file():
            raise ScenarioError(f"scenario file {str(path)!r} does not exist")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except yaml.YAMLError as exc:
            raise ScenarioError(f"{path}: not valid YAML: {exc}") from None
        return parse_scenario(data, str(path))
    return parse_scenario(spec)
