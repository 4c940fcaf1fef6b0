"""The planner's events and the fixed-cycle clock that creates ``EvProcess``.

The paper runs its machine with a fixed cycle time so its run time is bounded: ``EvProcess`` is
created at a fixed frequency and every state reacts to it by analysing the scene. The other events
are the operator's and the mission's: start (run), pause, error, moved while paused, mission loaded.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

from fsm_baseline.hsm.engine import Event

__all__ = [
    "DEFAULT_CYCLE_HZ",
    "CycleClock",
    "EvError",
    "EvMissionLoaded",
    "EvMovedWhilePaused",
    "EvPause",
    "EvProcess",
    "EvRun",
]

DEFAULT_CYCLE_HZ = 10.0


class EvProcess(Event):
    """One planning cycle: ``cycle`` counts from 0; ``data`` is the cycle's input (e.g. a snapshot)."""

    __slots__ = ("cycle", "data")

    def __init__(self, time_s: float, cycle: int = 0, data: object | None = None) -> None:
        self.time_s = time_s
        self.cycle = cycle
        self.data = data


class EvRun(Event):
    """The start signal: leave Pause for Active."""

    __slots__ = ()


class EvPause(Event):
    """The pause signal: save Active's configuration and brake to a stop."""

    __slots__ = ()


class EvError(Event):
    """An error reported from outside the machine (e.g. a failed module); ``message`` says what."""

    __slots__ = ("message",)

    def __init__(self, time_s: float = math.nan, message: str = "") -> None:
        self.time_s = time_s
        self.message = message


class EvMovedWhilePaused(Event):
    """Localisation saw the car moved while paused: the saved configuration is void."""

    __slots__ = ("distance_m",)

    def __init__(self, time_s: float = math.nan, distance_m: float = 0.0) -> None:
        self.time_s = time_s
        self.distance_m = distance_m


class EvMissionLoaded(Event):
    """A new mission (MDF) was loaded; ``mission`` is opaque to the engine."""

    __slots__ = ("mission",)

    def __init__(self, time_s: float = math.nan, mission: object | None = None) -> None:
        self.time_s = time_s
        self.mission = mission


class CycleClock:
    """Creates ``EvProcess`` at a fixed frequency; times are ``start_s + cycle / frequency_hz``.

    Time is derived from the cycle count rather than accumulated, so it does not drift.
    """

    def __init__(self, frequency_hz: float = DEFAULT_CYCLE_HZ, start_s: float = 0.0) -> None:
        if not frequency_hz > 0:
            raise ValueError(f"frequency_hz must be positive, got {frequency_hz}")
        self.frequency_hz = frequency_hz
        self.start_s = start_s
        self.cycle = 0

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz

    def time_of(self, cycle: int) -> float:
        return self.start_s + cycle / self.frequency_hz

    def tick(self, data: object | None = None) -> EvProcess:
        """The next cycle's event."""
        ev = EvProcess(self.time_of(self.cycle), self.cycle, data)
        self.cycle += 1
        return ev

    def until(self, time_s: float) -> Iterator[EvProcess]:
        """Every cycle due up to and including ``time_s`` (to catch up with a simulation clock)."""
        while self.time_of(self.cycle) <= time_s + 1e-9:
            yield self.tick()
