"""The top of the chart (paper Fig. 4): ``Pause`` (start state), ``Active``, ``Error``; ``Goal``.

``Active`` keeps deep history: a pause saves its whole configuration and the run signal restores
it; a move beyond ``pause_move_threshold_m`` while paused (localisation says the car was moved)
clears it, so the mission restarts from the current pose. ``Error`` stops the car with a bounded
deceleration and holds; only a new mission leaves it.
"""

from __future__ import annotations

import math

from annieway_gym.routing import RouteError
from annieway_gym.types import TurnSignal
from fsm_baseline.context import PlannerContext
from fsm_baseline.hsm.engine import Result, State, reacts
from fsm_baseline.hsm.events import EvError, EvMissionLoaded, EvMovedWhilePaused, EvPause, EvProcess, EvRun
from fsm_baseline.scene.route_tracker import EventKind


class PlannerState(State):
    """Base of the planner's states: typed access to the shared context."""

    context: PlannerContext

    @property
    def ctx(self) -> PlannerContext:
        return self.context

    def on_entry(self) -> None:
        self.entered_s = self.context.time_s

    def in_state_s(self) -> float:
        return self.context.time_s - self.entered_s


class AnnieWay(PlannerState):
    """The root: the planner itself."""

    initial = "Pause"

    @reacts(EvError, targets=("Error",))
    def on_error(self, ev: EvError) -> Result:
        self.ctx.error_message = ev.message or "error reported"
        return self.transit("Error", reason=self.ctx.error_message)


class Pause(PlannerState):
    """Brakes on. The start state; the run signal resumes Active where it was."""

    parent = AnnieWay
    initial = "PauseShortTerm"

    def on_entry(self) -> None:
        super().on_entry()
        snap = self.ctx.snapshot
        self.ctx.pause_pose = snap.ego.pose if snap is not None and snap.ego.pose.is_finite() else None

    @reacts(EvRun, targets=("Active",))
    def on_run(self, ev: EvRun) -> Result:
        return self.transit("Active", reason="run signal")

    @reacts(EvMovedWhilePaused, targets=())
    def on_moved(self, ev: EvMovedWhilePaused) -> Result:
        """Reinitialise: forget where in the chart we were and route again from where the car is now."""
        self.clear_history("Active")
        ctx = self.ctx
        ctx.say(f"moved {ev.distance_m:.1f} m while paused: mission state discarded")
        if ctx.mission_planner is not None and ctx.mission is not None and ctx.snapshot is not None:
            try:
                route = ctx.mission_planner.plan(ctx.mission, ctx.snapshot.ego.pose,
                                                 first_checkpoint=ctx.next_checkpoint)
            except RouteError as exc:
                ctx.say(f"no route from the new position yet: {exc}")
            else:
                ctx.set_route(route, first_checkpoint=ctx.next_checkpoint)
        return self.discard()

    @reacts(EvProcess, targets=())
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        ctx.output = ctx.stop_now(turn_signal=TurnSignal.HAZARD)
        pose, snap = ctx.pause_pose, ctx.snapshot
        if pose is not None and snap is not None and snap.ego.pose.is_finite():
            moved = pose.distance_to(snap.ego.pose)
            if moved > ctx.params.pause_move_threshold_m:
                ctx.pause_pose = snap.ego.pose
                self.post_event(EvMovedWhilePaused(ev.time_s, moved))
        return self.discard()


class PauseShortTerm(PlannerState):
    parent = Pause

    @reacts(EvProcess, targets=(("PauseLongTerm", "paused for long"),))
    def on_process(self, ev: EvProcess) -> Result:
        if self.in_state_s() >= self.ctx.params.long_term_pause_s:
            return self.transit("PauseLongTerm", reason="long pause")
        return self.forward()


class PauseLongTerm(PlannerState):
    parent = Pause


class Error(PlannerState):
    """Controlled stop with the cause logged; the process keeps running."""

    parent = AnnieWay

    def on_entry(self) -> None:
        super().on_entry()
        err = self.machine.last_error
        cause = self.ctx.error_message or (err.message if err is not None else "unknown error")
        self.ctx.error_message = cause
        self.ctx.say(f"ERROR: {cause}")

    @reacts(EvProcess, targets=())
    def on_process(self, ev: EvProcess) -> Result:
        self.ctx.output = self.ctx.stop_now(turn_signal=TurnSignal.HAZARD)
        return self.discard()

    @reacts(EvMissionLoaded, targets=("Pause",))
    def on_mission(self, ev: EvMissionLoaded) -> Result:
        self.clear_history("Active")
        self.ctx.error_message = None
        return self.transit("Pause", reason="new mission")


class Active(PlannerState):
    """Driving the mission. Children forward EvProcess here for the checks every state shares."""

    parent = AnnieWay
    initial = "Drive"
    history = "deep"

    @reacts(EvPause, targets=("Pause",))
    def on_pause(self, ev: EvPause) -> Result:
        return self.transit("Pause", reason="pause signal")

    @reacts(EvProcess, targets=(("Goal", "last checkpoint reached"),
                                ("GlobalRecover", "specific recoveries failed")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.scene
        if scene is not None:
            goal = scene.next_event(EventKind.GOAL)
            if goal is not None and goal.distance_m <= 0.0 \
                    and abs(scene.speed_mps) < ctx.params.stopped_speed_mps:
                return self.transit("Goal", reason="stopped at the last checkpoint")
        if ctx.recover_failures > ctx.params.recover_attempts:
            ctx.recover_failures = 0
            return self.transit("GlobalRecover", reason="repeated recovery failures")
        return self.discard()


class Goal(PlannerState):
    """Stop at the last checkpoint and remain."""

    parent = Active

    def on_entry(self) -> None:
        super().on_entry()
        self.ctx.say("goal reached")
        self.ctx.extras["goal_reached"] = True

    @reacts(EvProcess, targets=())
    def on_process(self, ev: EvProcess) -> Result:
        self.ctx.output = self.ctx.stop_now(self.ctx.params.comfort_decel_mps2)
        return self.discard()


def finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default
