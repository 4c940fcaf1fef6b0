"""An AnnieWAY-shaped chart skeleton (43 states) for the engine's tests, diagrams and benchmark.

The states and transitions follow the paper's §IV (Figs. 4-9); each guard is one boolean flag of
:class:`SkeletonWorld`, named by the guard label, so the benchmark can build the same chart in other
statechart libraries from :data:`CHART`'s declared transitions. Every state reacts to ``EvProcess``
(a guard list, then forward) and counts its entries and exits, like the real chart will.
It is a stand-in until the planner's own chart exists; it plans nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from fsm_baseline.hsm.engine import Chart, Result, State, reacts
from fsm_baseline.hsm.events import EvError, EvMissionLoaded, EvMovedWhilePaused, EvPause, EvProcess, EvRun

__all__ = ["CHART", "CONSUMES_EVPROCESS", "SkeletonWorld", "build_chart"]


@dataclass
class SkeletonWorld:
    """The guard flags (all false: the car drives on its lane) and entry/exit counters."""

    lane_change: bool = False
    near_intersection: bool = False
    zone_ahead: bool = False
    stuck: bool = False
    replan: bool = False
    global_stuck: bool = False
    goal_reached: bool = False
    kturn: bool = False
    stop_point: bool = False
    done: bool = False
    pause_long: bool = False
    lc_danger: bool = False
    lc_left: bool = False
    lc_right: bool = False
    lc_opposite: bool = False
    lc_reason_gone: bool = False
    lc_impossible: bool = False
    vehicle_ahead: bool = False
    queue_clear: bool = False
    yield_road: bool = False
    prio_clear: bool = False
    prio_blocked: bool = False
    stopped: bool = False
    precedence_clear: bool = False
    oncoming: bool = False
    passed: bool = False
    int_stuck: bool = False
    recovered: bool = False
    recover_failed: bool = False
    zone_reached: bool = False
    zone_stuck: bool = False
    parking_next: bool = False
    exit_next: bool = False
    checkpoint_reached: bool = False
    parked_done: bool = False
    rerouted: bool = False
    on_track: bool = False
    entries: int = 0
    exits: int = 0

    def reset_flags(self) -> None:
        for f in fields(self):
            if f.type in ("bool", bool):
                setattr(self, f.name, False)


class _Counted(State):
    """Counts entries and exits, so every engine in the benchmark pays for entry/exit actions."""

    context: SkeletonWorld

    def on_entry(self) -> None:
        self.context.entries += 1

    def on_exit(self) -> None:
        self.context.exits += 1


class Top(State):
    """The root (Boost's state machine itself): never exited, so it counts nothing."""

    initial = "Pause"

    @reacts(EvError, targets=("Error",))
    def on_error(self, ev: EvError) -> Result:
        return self.transit(Error, reason=ev.message or "error reported")


class Pause(_Counted):
    parent = Top
    initial = "PauseShortTerm"

    @reacts(EvRun, targets=("Active",))
    def on_run(self, ev: EvRun) -> Result:
        return self.transit(Active, reason="start signal (resumes Active's history)")

    @reacts(EvMovedWhilePaused, EvMissionLoaded)
    def on_reset(self, ev: EvMovedWhilePaused | EvMissionLoaded) -> Result:
        self.clear_history(Active)
        return self.discard()


class PauseShortTerm(_Counted):
    parent = Pause

    @reacts(EvProcess, targets=(("PauseLongTerm", "pause_long"),))
    def on_process(self, ev: EvProcess) -> Result:
        return self.transit(PauseLongTerm) if self.context.pause_long else self.forward()


class PauseLongTerm(_Counted):
    parent = Pause


class Active(_Counted):
    parent = Top
    initial = "Drive"
    history = "deep"

    @reacts(EvProcess, targets=(("GlobalRecover", "global_stuck"), ("Goal", "goal_reached")))
    def on_process(self, ev: EvProcess) -> Result:
        w = self.context
        if w.global_stuck:
            return self.transit(GlobalRecover, reason="no progress for too long")
        if w.goal_reached:
            return self.transit(Goal)
        return self.discard()

    @reacts(EvPause, targets=("Pause",))
    def on_pause(self, ev: EvPause) -> Result:
        return self.transit(Pause, reason="pause signal")


class Error(_Counted):
    parent = Top

    @reacts(EvMissionLoaded, targets=("Pause",))
    def on_mission(self, ev: EvMissionLoaded) -> Result:
        self.clear_history(Active)
        return self.transit(Pause, reason="new mission")


def _guarded(*edges: tuple[str, str]) -> object:
    """An EvProcess reaction that tries ``(target, flag)`` in order, then forwards."""

    @reacts(EvProcess, targets=edges)
    def on_process(self: State, ev: EvProcess) -> Result:
        w = self.context
        for target, flag in edges:
            if getattr(w, flag):
                return self.transit(target)
        return self.forward()

    return on_process


# -- Drive (Fig. 5) ---------------------------------------------------------------------------------


class Drive(_Counted):
    parent = Active
    initial = "DriveStart"
    on_process = _guarded(("Replan", "replan"))


class DriveStart(_Counted):
    """Analyses the situation and branches (unconditionally to DriveOnLane if nothing special)."""

    parent = Drive

    @reacts(EvProcess, targets=(("DriveKTurn", "kturn"), ("DriveStop", "stop_point"), "DriveOnLane"))
    def on_process(self, ev: EvProcess) -> Result:
        w = self.context
        if w.kturn:
            return self.transit(DriveKTurn)
        if w.stop_point:
            return self.transit(DriveStop)
        return self.transit(DriveOnLane)


class DriveOnLane(_Counted):
    parent = Drive

    @reacts(EvProcess, targets=(("LaneChange", "lane_change"), ("Intersection", "near_intersection"),
                                ("Zone", "zone_ahead"), ("DriveRecover", "stuck")))
    def on_process(self, ev: EvProcess) -> Result:
        w = self.context
        if w.lane_change:
            return self.transit(LaneChange)
        if w.near_intersection:
            return self.transit(Intersection)
        if w.zone_ahead:
            return self.transit(Zone)
        if w.stuck:
            return self.transit(DriveRecover)
        return self.forward()


class DriveKTurn(_Counted):
    parent = Drive
    on_process = _guarded(("DriveOnLane", "done"), ("DriveRecover", "stuck"))


class DriveStop(_Counted):
    parent = Drive
    on_process = _guarded(("DriveOnLane", "done"))


class DriveRecover(_Counted):
    parent = Drive
    on_process = _guarded(("DriveOnLane", "done"))


# -- LaneChange (Fig. 6) ------------------------------------------------------------------------------


class LaneChange(_Counted):
    parent = Drive
    initial = "LaneChangePrepare"
    on_process = _guarded(("LaneChangeAbort", "lc_danger"))


class LaneChangePrepare(_Counted):
    parent = LaneChange
    on_process = _guarded(("ChangeToLeftLane", "lc_left"), ("ChangeToRightLane", "lc_right"),
                          ("ChangeToLeftOppositeLane", "lc_opposite"), ("DriveOnLane", "lc_reason_gone"),
                          ("Replan", "lc_impossible"))


class ChangeToLeftLane(_Counted):
    parent = LaneChange
    on_process = _guarded(("DriveOnLane", "done"))


class ChangeToRightLane(_Counted):
    parent = LaneChange
    on_process = _guarded(("DriveOnLane", "done"))


class ChangeToLeftOppositeLane(_Counted):
    parent = LaneChange
    on_process = _guarded(("DriveOnOppositeLane", "done"))


class DriveOnOppositeLane(_Counted):
    parent = LaneChange
    on_process = _guarded(("ChangeBackFromOppositeLane", "done"))


class ChangeBackFromOppositeLane(_Counted):
    parent = LaneChange
    on_process = _guarded(("DriveOnLane", "done"))


class LaneChangeAbort(_Counted):
    parent = LaneChange
    on_process = _guarded(("LaneChangeRecover", "done"))


class LaneChangeRecover(_Counted):
    parent = LaneChange
    on_process = _guarded(("LaneChangePrepare", "done"))


# -- Intersection (Fig. 8) ----------------------------------------------------------------------------


class Intersection(_Counted):
    parent = Active
    initial = "IntersectionApproach"
    on_process = _guarded(("IntersectionRecover", "int_stuck"))


class IntersectionApproach(_Counted):
    parent = Intersection
    on_process = _guarded(("IntersectionQueue", "vehicle_ahead"), ("IntersectionStop", "yield_road"),
                          ("IntersectionPrioDriveInside", "prio_clear"), ("IntersectionPrioStop", "prio_blocked"))


class IntersectionQueue(_Counted):
    parent = Intersection
    on_process = _guarded(("IntersectionApproach", "queue_clear"))


class IntersectionStop(_Counted):
    parent = Intersection
    on_process = _guarded(("IntersectionWait", "stopped"))


class IntersectionWait(_Counted):
    parent = Intersection
    on_process = _guarded(("IntersectionDriveInside", "precedence_clear"))


class IntersectionDriveInside(_Counted):
    parent = Intersection
    on_process = _guarded(("Drive", "passed"))


class IntersectionPrioDriveInside(_Counted):
    parent = Intersection
    on_process = _guarded(("IntersectionPrioStop", "oncoming"), ("Drive", "passed"))


class IntersectionPrioStop(_Counted):
    parent = Intersection
    on_process = _guarded(("IntersectionPrioWait", "stopped"))


class IntersectionPrioWait(_Counted):
    parent = Intersection
    on_process = _guarded(("IntersectionPrioDriveInside", "prio_clear"))


class IntersectionRecover(_Counted):
    parent = Intersection
    on_process = _guarded(("Drive", "recovered"), ("Replan", "recover_failed"))


# -- Zone (Fig. 9) ---------------------------------------------------------------------------------------


class Zone(_Counted):
    parent = Active
    initial = "ZoneApproach"
    on_process = _guarded(("ZoneRecover", "zone_stuck"))


class ZoneApproach(_Counted):
    parent = Zone
    on_process = _guarded(("ZoneEntering", "zone_reached"))


class ZoneEntering(_Counted):
    parent = Zone
    on_process = _guarded(("ZoneParking", "parking_next"), ("ZoneDriveToExit", "exit_next"))


class ZoneParking(_Counted):
    parent = Zone
    on_process = _guarded(("ZoneParked", "checkpoint_reached"))


class ZoneParked(_Counted):
    parent = Zone
    on_process = _guarded(("ZoneEntering", "parked_done"))


class ZoneDriveToExit(_Counted):
    parent = Zone
    on_process = _guarded(("Drive", "checkpoint_reached"))


class ZoneRecover(_Counted):
    parent = Zone
    on_process = _guarded(("ZoneEntering", "recovered"))


# -- Replan (Fig. 7), GlobalRecover, Goal -------------------------------------------------------------


class Replan(_Counted):
    parent = Active
    initial = "Reroute"


class Reroute(_Counted):
    parent = Replan
    on_process = _guarded(("GetBackOnTrack", "rerouted"))


class GetBackOnTrack(_Counted):
    parent = Replan
    on_process = _guarded(("Drive", "on_track"))


class GlobalRecover(_Counted):
    parent = Active

    @reacts(EvProcess, targets=(("Drive", "checkpoint_reached"),))
    def on_process(self, ev: EvProcess) -> Result:
        return self.transit(Drive) if self.context.checkpoint_reached else self.discard()


class Goal(_Counted):
    parent = Active

    @reacts(EvProcess)
    def on_process(self, ev: EvProcess) -> Result:
        return self.discard()


# States whose EvProcess reaction ends in discard although an enclosing state reacts to EvProcess:
# other engines need an explicit targetless transition there to block the enclosing state's guards.
CONSUMES_EVPROCESS: frozenset[str] = frozenset({"GlobalRecover", "Goal"})


def build_chart() -> Chart:
    """The skeleton chart (a fresh Chart object over the same state classes)."""
    return Chart(Top, error_state=Error, name="AnnieWAY skeleton")


CHART = build_chart()
