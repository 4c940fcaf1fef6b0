"""The planner facade: ``reset(EpisodeInit)``, then ``step(WorldSnapshot) -> Trajectory`` every cycle.

One cycle (paper Fig. 2): update the world model (locate the ego on its route, project the
objects), dispatch ``EvProcess`` to the state machine, take the trajectory the active states
emitted, pass it through the low-level collision check. Operator signals in the snapshot become
``EvPause``/``EvRun``. Input the planner cannot use (a NaN pose, no map) and any exception in a
state send the machine to ``Error``, which stops the car with a bounded deceleration; ``step``
itself never raises and never returns a trajectory with NaN in it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from annieway_gym.routing import MissionPlanner, RouteError
from annieway_gym.types import EpisodeInit, OperatorSignal, Trajectory, TurnSignal, WorldSnapshot
from fsm_baseline.context import PlannerContext, controlled_stop
from fsm_baseline.hsm.engine import Chart, Machine, TransitionRecord
from fsm_baseline.hsm.events import EvError, EvMissionLoaded, EvPause, EvProcess, EvRun
from fsm_baseline.kernels import warm_up
from fsm_baseline.managers.traffic import prepare_map
from fsm_baseline.params import PlannerParams
from fsm_baseline.scene.scene import build_scene

MAX_DISPATCH_PER_CYCLE = 4  # transient states (DriveStart, Reroute) hand over within the cycle

TrajectoryFilter = Callable[[Trajectory, WorldSnapshot, PlannerContext], Trajectory]


@dataclass
class CycleInfo:
    """What one cycle did: for evaluations and logs."""

    time_s: float
    active: tuple[str, ...]
    transitions: tuple[TransitionRecord, ...]
    status: str
    error: str | None = None
    collision_check: str = ""


@dataclass
class AnnieWayPlanner:
    """The AnnieWAY behaviour planner (see the module docstring)."""

    params: PlannerParams = field(default_factory=PlannerParams)
    chart: Chart | None = None
    autostart: bool = True  # send the run signal at the first cycle (simulation); vehicles wait for RUN
    collision_check: TrajectoryFilter | None = None  # default: the low-level collision check stage
    low_level_check: bool = True

    def __post_init__(self) -> None:
        warm_up()  # the compiled loops are ready before the first cycle (fsm_baseline.kernels)
        if self.collision_check is None and self.low_level_check:
            from fsm_baseline.safety import CollisionCheckStage

            self.collision_check = CollisionCheckStage()
        if self.chart is None:
            from fsm_baseline.chart import build_chart

            self.chart = build_chart()
        self.context = PlannerContext(self.params)
        self.machine = Machine(self.chart, self.context)
        self.cycle = 0
        self.last = CycleInfo(0.0, (), (), "")
        self._started = False

    # -- episode -------------------------------------------------------------------------------
    def reset(self, init: EpisodeInit) -> None:
        """Load the map and mission and route from the start pose. Problems end in Error, not raise."""
        self.context = PlannerContext(self.params)
        assert self.chart is not None
        self.machine = Machine(self.chart, self.context)
        self.machine.initiate(0.0)
        self.cycle = 0
        self._started = False
        ctx = self.context
        ctx.graph = init.road_graph
        ctx.mission = init.mission
        try:
            if init.road_graph is None:
                raise RouteError("no road graph in the episode")
            init.road_graph.apply_speed_limits(init.mission)
            prepare_map(init.road_graph)  # the lane index, before the first cycle rather than in it
            ctx.mission_planner = MissionPlanner(init.road_graph)
            ctx.set_route(ctx.mission_planner.plan(init.mission, init.start_pose))
        except (RouteError, ValueError, AttributeError) as exc:
            ctx.error_message = f"mission cannot be planned: {exc}"
            self.machine.process_event(EvError(0.0, ctx.error_message))
            return
        self.machine.process_event(EvMissionLoaded(0.0, init.mission))

    # -- cycle -----------------------------------------------------------------------------------
    def step(self, snapshot: WorldSnapshot) -> Trajectory:
        """One planning cycle."""
        ctx = self.context
        snapshot = _drop_broken_tracks(snapshot, ctx)
        ctx.snapshot = snapshot
        ctx.time_s = snapshot.time_s if math.isfinite(snapshot.time_s) else ctx.time_s
        ctx.output = None
        records: list[TransitionRecord] = []
        problem = _input_problem(snapshot, ctx)
        if problem is not None and not self.machine.is_in("Error"):
            ctx.error_message = problem
            records += self.machine.process_event(EvError(ctx.time_s, problem))
        if snapshot.operator is OperatorSignal.PAUSE:
            records += self.machine.process_event(EvPause(ctx.time_s))
        elif snapshot.operator is OperatorSignal.RUN or (self.autostart and not self._started):
            records += self.machine.process_event(EvRun(ctx.time_s))
        self._started = True
        ctx.scene = None
        if problem is None:
            records += self._rebuild_scene(snapshot)
        for _ in range(MAX_DISPATCH_PER_CYCLE):
            if ctx.scene_stale:
                self._rebuild_scene(snapshot)
            cycle_records = self.machine.process_event(EvProcess(ctx.time_s, self.cycle, snapshot))
            records += cycle_records
            if ctx.output is not None or not cycle_records:
                break
        self.cycle += 1
        out = ctx.output if ctx.output is not None else controlled_stop(
            snapshot.ego, ctx.time_s, ctx.params.error_decel_mps2, ctx.params.trajectory_dt_s, TurnSignal.HAZARD)
        check_note = ""
        # the check sees the trajectory, the snapshot and the context, not the machine: the
        # configuration it runs in is the one the cycle ends in, taken once
        active = self.machine.active_configuration()
        in_error = self.machine.is_in("Error")
        ctx.extras["active_states"] = active
        if self.collision_check is not None and not in_error:
            try:
                out = self.collision_check(out, snapshot, ctx)
            except Exception as exc:
                check_note = f"collision check failed: {exc}"
                out = controlled_stop(snapshot.ego, ctx.time_s, ctx.params.max_decel_mps2)
        self.last = CycleInfo(ctx.time_s, active, tuple(records), ctx.status,
                              ctx.error_message if in_error else None, check_note)
        return out

    def _rebuild_scene(self, snapshot: WorldSnapshot) -> tuple[TransitionRecord, ...]:
        """Build the cycle's scene (again, after a state replaced the route within the cycle)."""
        ctx = self.context
        ctx.scene_stale = False
        if ctx.tracker is None or ctx.graph is None:
            return ()
        try:
            ctx.scene = build_scene(snapshot, ctx.graph, ctx.tracker, ctx.params)
            ctx.update_checkpoint_progress()
        except Exception as exc:  # a world-model failure is a planner error, not a crash
            ctx.scene = None
            ctx.error_message = f"scene analysis failed: {type(exc).__name__}: {exc}"
            return self.machine.process_event(EvError(ctx.time_s, ctx.error_message))
        return ()

    # -- introspection -------------------------------------------------------------------------------
    @property
    def active_states(self) -> tuple[str, ...]:
        return self.machine.active_configuration()

    @property
    def active_leaf(self) -> str:
        leaves = self.machine.active_leaves()
        return leaves[-1] if leaves else ""


def _input_problem(snapshot: WorldSnapshot, ctx: PlannerContext) -> str | None:
    ego = snapshot.ego
    if not math.isfinite(snapshot.time_s):
        return "snapshot time is not finite"
    if not ego.pose.is_finite() or not math.isfinite(ego.speed_mps):
        return f"ego state is not finite (pose {ego.pose}, speed {ego.speed_mps})"
    if ctx.graph is None:
        return "no map loaded"
    return None


def _drop_broken_tracks(snapshot: WorldSnapshot, ctx: PlannerContext) -> WorldSnapshot:
    """A track with a non-finite state is a perception glitch: ignore it (and say so), keep driving."""
    broken = [o.object_id for o in snapshot.objects
              if not o.pose.is_finite() or not math.isfinite(o.speed_mps) or not math.isfinite(o.length_m)]
    if not broken:
        return snapshot
    ctx.say(f"ignoring tracks with non-finite state: {broken}")
    return dataclasses.replace(snapshot, objects=tuple(o for o in snapshot.objects if o.object_id not in broken))
