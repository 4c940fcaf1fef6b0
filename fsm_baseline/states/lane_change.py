"""``LaneChange`` (paper Fig. 6, §IV-B2): changes to the left or right lane, overtaking on the oncoming lane.

Causes: the mission dictates a change (a lane-change edge on the route), the lane is blocked
(a standing vehicle or a blockade), or the lead is much slower than desired. ``LaneChangePrepare``
picks the lane (the mission's, else an adjacent lane that runs long enough, crosses no
intersection during the change and is not blocked: left before right, the left oncoming lane
last), computes the change point from the distance to the obstacle, the ramp and its end point
(and for an overtake the change-back points), and checks every vehicle's predicted motion
against the change area. Standing close behind a stopped car (DARPA: stop 5-10 m behind it), it
first backs up along the free lane behind, so that it leaves the lane with DARPA's 8 m fore
separation. It waits at the change point while a check fails, returns to ``Drive``
when the cause disappears, and goes to ``Replan`` when no lane is applicable and the change is
mandatory. The change itself follows one fixed path in map coordinates, so the ego's progress is
its station on that path. Acute danger (a vehicle out of a sight shadow on the oncoming lane, a
fast car closing in on the target lane) triggers ``LaneChangeAbort``, which plans a retreat to
the original lane, and ``LaneChangeRecover``, which drives there and retries once the lane is free.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import Gear, Maneuver, Trajectory, TurnSignal
from annieway_gym.world.geometry import FloatArray, cumulative_length, resample_polyline
from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.managers.lane_change import ChangeCheck, check_lane_change
from fsm_baseline.managers.progress import ProgressMonitor
from fsm_baseline.motion.paths import lane_change_path, trajectory_along
from fsm_baseline.motion.profile import SpeedPlan, integrate_profile
from fsm_baseline.scene.objects import (
    ObjectOnRoute,
    lead_vehicle,
    objects_on_route,
    obstacles_on_route,
    project_points,
)
from fsm_baseline.scene.route_tracker import EventKind, RouteAhead
from fsm_baseline.scene.scene import Scene
from fsm_baseline.states.drive import Drive
from fsm_baseline.states.top import PlannerState


class ChangeKind(enum.Enum):
    LEFT = "left"
    RIGHT = "right"
    OPPOSITE = "opposite"  # overtake on the left oncoming lane and change back


@dataclass(slots=True)
class LaneChangePlan:
    """One planned change: a fixed path in map metres and the stations where its phases begin."""

    kind: ChangeKind
    path: FloatArray  # the whole manoeuvre, from the ego's position at planning time
    stations: FloatArray
    start_m: float  # change point: the ramp begins (front bumper station on ``path``)
    ramp_end_m: float  # on the target lane
    back_start_m: float | None  # overtake: the ramp back begins
    back_end_m: float | None
    target_line: FloatArray  # the target lane's centre line, in our direction of travel
    base_line: FloatArray  # the lane we leave, in our direction of travel
    lane_width_m: float
    obstacle_gap_m: float | None  # at planning time, from the front bumper

    @property
    def signal(self) -> TurnSignal:
        return TurnSignal.RIGHT if self.kind is ChangeKind.RIGHT else TurnSignal.LEFT

    def station_of(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(station, lateral distance) of a point on the plan's path."""
        view = _view(self.path)
        station, offset, _ = project_points(view, np.array([[x_m, y_m]]))
        return float(station[0]), float(abs(offset[0]))


def _view(line: FloatArray) -> RouteAhead:
    return RouteAhead(0, line, cumulative_length(line), np.zeros(len(line), dtype=int), 0.0)


def _station_on(line: FloatArray, x_m: float, y_m: float) -> tuple[float, float]:
    station, offset, _ = project_points(_view(line), np.array([[x_m, y_m]]))
    return float(station[0]), float(offset[0])


def _lane_line(ctx_graph: object, lane_id: tuple[int, int], reverse: bool) -> FloatArray:
    line = ctx_graph.lane_polyline(lane_id)  # type: ignore[attr-defined]
    return line[::-1].copy() if reverse else line


class LaneChange(PlannerState):
    parent = Drive
    initial = "LaneChangePrepare"

    def on_entry(self) -> None:
        super().on_entry()
        ctx = self.ctx
        p = ctx.params
        self.cause = str(ctx.extras.pop("lane_change_cause", "mission"))
        self.plan: LaneChangePlan | None = None
        self.progress = ProgressMonitor(p.lane_change_progress_timeout_s, p.recovery_progress_m)
        self.aborts = 0
        self.abort_target: FloatArray | None = None

    @reacts(EvProcess, targets=(("DriveRecover", "no progress"),))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.require_scene()
        self.progress.update(ctx.time_s, scene.progress.travelled_m + self._plan_station())
        if self.progress.stalled(ctx.time_s):
            ctx.recover_failures += 1
            return self.transit("DriveRecover", reason="no progress during the lane change")
        return self.forward()

    def _plan_station(self) -> float:
        if self.plan is None:
            return 0.0
        ego = self.ctx.ego.pose
        return self.plan.station_of(ego.x_m, ego.y_m)[0]

    @property
    def mandatory(self) -> bool:
        return self.cause in ("mission", "blocked")


class _InLaneChange(PlannerState):
    """Behaviour shared by the LaneChange substates (each declares ``parent = LaneChange``)."""

    @property
    def lc(self) -> LaneChange:
        return self.outer(LaneChange)

    def front_station(self) -> float:
        plan = self.lc.plan
        assert plan is not None
        ego = self.ctx.ego
        c, s = math.cos(ego.pose.yaw_rad), math.sin(ego.pose.yaw_rad)
        fx = ego.pose.x_m + 0.5 * ego.length_m * c
        fy = ego.pose.y_m + 0.5 * ego.length_m * s
        return plan.station_of(fx, fy)[0]

    def follow_plan(self, stop_at_station_m: float | None = None, signal: TurnSignal | None = None,
                    lead: ObjectOnRoute | str | None = "path") -> None:
        """Drive along the plan's path (stations are front-bumper stations on it)."""
        ctx = self.ctx
        plan = self.lc.plan
        assert plan is not None
        ego = ctx.ego.pose
        centre, _ = plan.station_of(ego.x_m, ego.y_m)
        front = self.front_station()
        stop_at = None if stop_at_station_m is None else max(stop_at_station_m - front, 0.0)
        blocked = self.obstacle_on_path()
        if blocked is not None:  # never drive into a static obstacle on the path (e.g. when retreating)
            halt = max(blocked - ctx.params.pass_fore_gap_m, 0.0)
            stop_at = halt if stop_at is None else min(stop_at, halt)
        cap = ctx.params.overtake_speed_mps if plan.kind is ChangeKind.OPPOSITE else None
        leader = self.lead_on_path() if isinstance(lead, str) else lead
        ctx.output = ctx.drive(speed_cap_mps=cap, stop_at_m=stop_at, path=plan.path, path_station_m=centre,
                               lead=leader, turn_signal=plan.signal if signal is None else signal)

    def obstacle_on_path(self) -> float | None:
        """Front-bumper gap to the nearest static obstacle reaching into the plan's path, or None."""
        plan = self.lc.plan
        assert plan is not None
        snap = self.ctx.snapshot
        if snap is None or not snap.static_obstacles:
            return None
        hits = obstacles_on_route(_view(plan.path), snap.static_obstacles, plan.lane_width_m, self.front_station())
        gaps = [h.gap_m for h in hits if h.in_lane and h.gap_m > -1.0]
        return min(gaps) if gaps else None

    def lead_on_path(self) -> ObjectOnRoute | None:
        """The nearest vehicle on the plan's path ahead of the front bumper (not the route's lead)."""
        plan = self.lc.plan
        assert plan is not None
        snap = self.ctx.snapshot
        if snap is None or not snap.objects:
            return None
        objects = objects_on_route(_view(plan.path), snap.objects, plan.lane_width_m, self.front_station(),
                                   self.ctx.params.lead_lateral_margin_m)
        return lead_vehicle(objects)

    def danger(self) -> ChangeCheck | None:
        """Acute danger on the target lane right now (for the abort), or None."""
        ctx = self.ctx
        plan = self.lc.plan
        assert plan is not None
        p = ctx.params
        ego = ctx.ego
        snap = ctx.snapshot
        objects = snap.objects if snap is not None else ()
        front = self.front_station()
        if plan.kind is ChangeKind.OPPOSITE:
            back_end = plan.back_end_m if plan.back_end_m is not None else plan.ramp_end_m
            remaining = max(back_end - front, 0.0)
            leave = remaining / max(abs(ego.speed_mps), 2.0)
            window = leave + p.lane_change_abort_ttc_s
            check = check_lane_change(plan.target_line, plan.lane_width_m, objects, (ego.pose.x_m, ego.pose.y_m),
                                      max(abs(ego.speed_mps), 2.0), ego.length_m, 0.0, window, window,
                                      0.5 * p.lane_change_safety_m)
        else:
            check = check_lane_change(plan.target_line, plan.lane_width_m, objects, (ego.pose.x_m, ego.pose.y_m),
                                      abs(ego.speed_mps), ego.length_m, 0.0, p.lane_change_abort_ttc_s,
                                      p.lane_change_abort_ttc_s, 0.5 * p.lane_change_safety_m)
        return None if check.clear else check


class LaneChangePrepare(_InLaneChange):
    parent = LaneChange

    def on_entry(self) -> None:
        super().on_entry()
        self.check: ChangeCheck | None = None
        self.backup_goal_gap_m: float | None = None  # reversing until the obstacle is this far ahead
        self.backup_done = False

    @reacts(EvProcess, targets=(("ChangeToLeftLane", "at the change point, left lane clear"),
                                ("ChangeToRightLane", "at the change point, right lane clear"),
                                ("ChangeToLeftOppositeLane", "at the change point, oncoming lane clear"),
                                ("DriveOnLane", "cause disappeared"), ("DriveOnLane", "no lane, optional"),
                                ("Replan", "no lane, mandatory")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.require_scene()
        lc = self.lc
        if lc.cause != "mission" and not self._cause_persists(scene):
            return self.transit("DriveOnLane", reason="the cause of the lane change disappeared")
        if lc.plan is None and lc.cause == "blocked" and self._backing_up(scene):
            return self.forward()
        if lc.plan is None:
            lc.plan = self._plan(scene)
            if lc.plan is None:
                if lc.cause == "blocked" and abs(ctx.ego.speed_mps) >= ctx.params.stopped_speed_mps:
                    # DARPA: stop behind the blockade first, then replan; a reroute while still moving
                    # leaves the car wherever its brakes stop it (on a curve, between the lanes), where
                    # no U-turn onto the oncoming lane can be planned
                    ctx.output = ctx.drive()
                    ctx.say("no lane to change to: stopping behind the blockade")
                    return self.forward()
                if lc.mandatory:
                    self._mark_blocked(scene)
                    ctx.extras["replan_reason"] = "lane blocked, no lane to change to"
                    return self.transit("Replan", reason="no applicable lane and the change is mandatory")
                ctx.extras["lane_change_cooldown_until"] = ctx.time_s + ctx.params.optional_change_cooldown_s
                return self.transit("DriveOnLane", reason="no applicable lane")
            ctx.say(f"lane change {lc.plan.kind.value} planned ({lc.cause})")
        plan = lc.plan
        front = self.front_station()
        self.check = self._check(plan, front)
        at_change_point = front >= plan.start_m - 1.0
        if self.check.clear and at_change_point:
            target = {ChangeKind.LEFT: "ChangeToLeftLane", ChangeKind.RIGHT: "ChangeToRightLane",
                      ChangeKind.OPPOSITE: "ChangeToLeftOppositeLane"}[plan.kind]
            return self.transit(target, reason=f"change point reached, {self.check.reason}")
        # approach the change point; stop there while the check fails, and never closer than the
        # standstill gap behind what is in front in our own lane (DARPA: 5-10 m behind a stopped car)
        self.follow_plan(stop_at_station_m=None if self.check.clear else plan.start_m,
                         signal=plan.signal, lead=scene.lead)
        if not self.check.clear:
            ctx.say(f"waiting at the change point: {self.check.reason}")
        return self.forward()

    # -- making room for a pass ----------------------------------------------------------------
    def _pass_gap_m(self) -> float:
        """The gap to a standing obstacle from which a pass leaves the lane with DARPA's fore separation.

        The ego's centre crosses the lane edge half-way along the ramp out; one metre more for the
        controller's lag behind the ramp.
        """
        p = self.ctx.params
        return p.pass_fore_separation_m + 0.5 * p.pass_ramp_length_m + 1.0

    def _backing_up(self, scene: Scene) -> bool:
        """Reverse along the lane until a pass of the standing obstacle keeps the fore separation.

        The ego stops 5-10 m behind a stopped vehicle (DARPA), closer than a pass out of the lane
        can start from; it backs up once, as far as the lane behind is free (never closer than
        ``backup_clearance_m`` to what stands there). True while it is reversing (output set).
        """
        ctx = self.ctx
        p = ctx.params
        if self.backup_done:
            return False
        obstacle = self._obstacle(scene)
        if obstacle is None:
            self.backup_done = True
            return False
        gap = obstacle[0]
        back = self._lane_behind(scene)
        room = self._room_behind(back) if back is not None else 0.0
        if self.backup_goal_gap_m is None:
            short = self._pass_gap_m() - gap
            if short <= 0.5 or abs(ctx.ego.speed_mps) > p.stopped_speed_mps:
                self.backup_done = True
                return False
            if room < 1.0:
                ctx.say(f"no room behind to back up for the pass ({room:.1f} m)")
                self.backup_done = True
                return False
            self.backup_goal_gap_m = gap + min(short, room)
            ctx.say(f"backing up {min(short, room):.1f} m to pass with {p.pass_fore_separation_m:.0f} m separation")
        remaining = min(self.backup_goal_gap_m - gap, room)
        if remaining <= 0.2 and abs(ctx.ego.speed_mps) < p.stopped_speed_mps:
            self.backup_done = True
            return False
        assert back is not None or remaining <= 0.2
        if back is None:
            ctx.output = ctx.stop_now()
            return True
        ctx.output = self._reverse_along(back, max(remaining, 0.0))
        return True

    def _lane_behind(self, scene: Scene) -> FloatArray | None:
        """The current lane's centre line from the ego's centre backwards (reversing direction), or None."""
        edge = scene.edge
        if edge.lane_id is None:
            return None
        line = self.ctx.require_graph().lane_polyline(edge.lane_id)
        if len(line) < 2:
            return None
        ego = self.ctx.ego.pose
        c, _ = _station_on(line, ego.x_m, ego.y_m)
        behind = line[cumulative_length(line) < c - 0.5]
        if len(behind) < 1:
            return None
        return resample_polyline(np.vstack([[ego.x_m, ego.y_m], behind[::-1]]), 1.0)

    def _room_behind(self, back: FloatArray) -> float:
        """How far the ego may reverse along ``back``: to the lane's start, or short of a vehicle there."""
        ctx = self.ctx
        p = ctx.params
        half = 0.5 * ctx.ego.length_m
        room = float(cumulative_length(back)[-1]) - half - 1.0
        snap = ctx.snapshot
        if snap is not None and snap.objects:
            width = ctx.require_scene().edge.width_m
            for o in objects_on_route(_view(back), snap.objects, width, half, p.lead_lateral_margin_m):
                if o.in_lane and o.gap_m > -1.0:
                    room = min(room, o.gap_m - p.backup_clearance_m)
                    break
        return max(room, 0.0)

    def _reverse_along(self, back: FloatArray, distance_m: float) -> Trajectory:
        ctx = self.ctx
        p = ctx.params
        plan = SpeedPlan(p.backup_speed_mps, stop_at_m=distance_m)
        profile = integrate_profile(abs(ctx.ego.speed_mps) if ctx.ego.gear is Gear.REVERSE else 0.0, plan,
                                    ctx.limits, p.trajectory_horizon_s, p.trajectory_dt_s)
        return trajectory_along(back, 0.0, profile, ctx.time_s, Gear.REVERSE, TurnSignal.HAZARD)

    # -- decisions -----------------------------------------------------------------------------
    def _cause_persists(self, scene: Scene) -> bool:
        ctx = self.ctx
        p = ctx.params
        lead = scene.lead
        if self.lc.cause == "slow lead":
            return lead is not None and lead.along_speed_mps < p.slow_lead_ratio * scene.speed_limit_mps \
                and lead.gap_m < 50.0
        if self.lc.cause == "blocked":
            if any(o.in_lane and 0 <= o.gap_m <= p.blockade_distance_m + 10 for o in scene.obstacles):
                return True
            return lead is not None and abs(lead.along_speed_mps) < 1.0 and lead.gap_m <= p.blockade_distance_m + 10
        return True

    def _obstacle(self, scene: Scene) -> tuple[float, float] | None:
        """(gap from the front bumper, length) of what we change lanes for."""
        candidates = [(o.gap_m, 1.0) for o in scene.obstacles if o.in_lane and o.gap_m >= -1.0]
        if scene.lead is not None:
            candidates.append((scene.lead.gap_m, scene.lead.obj.length_m))
        return min(candidates) if candidates else None

    def _plan(self, scene: Scene) -> LaneChangePlan | None:
        ctx = self.ctx
        graph = ctx.require_graph()
        p = ctx.params
        edge = scene.edge
        if edge.lane_id is None:
            return None
        ego = scene.ego
        if self.lc.cause == "mission":
            event = scene.next_event(EventKind.LANE_CHANGE)
            if event is None or ctx.route is None:
                return None
            lc_edge = graph.edges[ctx.route.edges[event.route_index]]
            target_lane = graph.nodes[lc_edge.dst].waypoint_id
            kind = ChangeKind.LEFT if event.maneuver is Maneuver.LANE_CHANGE_LEFT else ChangeKind.RIGHT
            base = graph.lane_polyline(edge.lane_id)
            target = graph.lane_polyline((target_lane[0], target_lane[1]))
            return self._make(kind, base, target, max(event.distance_m, 0.0), p.lane_change_length_m, None,
                              edge.width_m)
        obstacle = self._obstacle(scene)
        if obstacle is None:
            return None
        gap, length = obstacle
        base = scene.ahead.polyline
        # the ramp ends pass_fore_gap_m before the obstacle; standing close behind it, a shorter one now
        ramp = float(np.clip(gap - p.pass_fore_gap_m, 8.0, p.pass_ramp_length_m))
        d_start = max(gap - p.pass_fore_gap_m - ramp, 0.0)
        next_intersection = scene.distance_to(EventKind.INTERSECTION)
        options: list[tuple[ChangeKind, tuple[int, int], bool]] = []
        left = graph.edges[edge.left_neighbour] if edge.left_neighbour is not None else None
        right = graph.edges[edge.right_neighbour] if edge.right_neighbour is not None else None
        if left is not None and edge.can_change_left and left.lane_id is not None and not left.is_blocked:
            options.append((ChangeKind.LEFT, left.lane_id, False))
        if right is not None and edge.can_change_right and right.lane_id is not None and not right.is_blocked:
            options.append((ChangeKind.RIGHT, right.lane_id, False))
        # overtaking on the oncoming lane across a yellow line only to pass a standing obstacle
        yellow = edge.left_boundary in ("double_yellow", "solid_yellow")
        if edge.oncoming and (self.lc.cause == "blocked" or not yellow):
            onc = graph.edges[edge.oncoming[0]]
            if onc.lane_id is not None and not onc.is_blocked:
                options.append((ChangeKind.OPPOSITE, onc.lane_id, True))
        for kind, lane_id, reverse in options:
            target = _lane_line(graph, lane_id, reverse)
            back: tuple[float, float] | None = None
            end = d_start + ramp
            if kind is ChangeKind.OPPOSITE:
                # the centre crosses back into our lane half-way along the ramp back: there the rear
                # is change_back_gap past the obstacle (DARPA: 8 m aft), and the whole pass stays
                # within DARPA's 40 m
                d_back = max(gap + length + ego.length_m + p.change_back_gap_m - 0.5 * p.change_back_length_m,
                             d_start + ramp + 2.0)
                back = (d_back, p.change_back_length_m)
                end = d_back + p.change_back_length_m
                # AnnieWAY's merging length: that much of the oncoming lane must be free
                merging = 2 * p.lane_change_length_m + 2 * ego.length_m + 2 * p.lane_change_safety_m
                end = max(end, d_start + merging)
            if next_intersection < end + 5.0:
                continue  # the change would run into an intersection
            ramp_k, start_k = ramp, d_start
            if kind is not ChangeKind.OPPOSITE:
                # a change to a same-direction lane keeps its lateral acceleration comfortable:
                # smoothstep peak ~ 5.8 x offset x v^2 / L^2, so L grows with speed
                comfortable = 3.3 * max(abs(ego.speed_mps), p.turn_speed_mps)
                ramp_k = float(np.clip(comfortable, p.lane_change_length_m, 2.0 * p.lane_change_length_m))
                if self.lc.cause == "blocked" and abs(ego.speed_mps) < 1.0:
                    ramp_k = p.pass_ramp_length_m  # passing a standing obstacle from (almost) a standstill
                start_k = max(gap - p.pass_fore_gap_m - ramp_k, 0.0) if self.lc.cause == "blocked" else 0.0
            plan = self._make(kind, base, target, start_k, ramp_k, back, edge.width_m, gap)
            if plan is not None and self._long_enough(plan, target):
                return plan
        return None

    def _make(self, kind: ChangeKind, base: FloatArray, target: FloatArray, d_start_m: float, ramp_m: float,
              back: tuple[float, float] | None, lane_width_m: float, obstacle_gap_m: float | None = None
              ) -> LaneChangePlan | None:
        """The fixed path from the ego's position: ``d_start_m`` along ``base``, a ramp of ``ramp_m``
        onto ``target`` and, for an overtake, a ramp back ``back = (distance from now, length)``.

        Plan stations are front-bumper stations on the path (the centre follows the path, half a
        car length behind).
        """
        if len(base) < 2 or len(target) < 2:
            return None
        ego = self.ctx.ego
        c, _ = _station_on(base, ego.pose.x_m, ego.pose.y_m)
        rest = base[cumulative_length(base) > c + 1.0]
        if len(rest) < 1:
            return None
        view = _view(np.vstack([[ego.pose.x_m, ego.pose.y_m], rest]))
        if back is None:
            path = lane_change_path(view, target, d_start_m, ramp_m)
        else:
            path = lane_change_path(view, target, d_start_m, ramp_m, back_line=base, back_start_m=back[0],
                                    back_length_m=back[1])
        path = resample_polyline(path, 1.0)
        half = 0.5 * ego.length_m
        return LaneChangePlan(kind, path, cumulative_length(path), d_start_m + half, d_start_m + ramp_m + half,
                              None if back is None else back[0] + half,
                              None if back is None else back[0] + back[1] + half,
                              target, base, lane_width_m, obstacle_gap_m)

    def _long_enough(self, plan: LaneChangePlan, target: FloatArray) -> bool:
        """The target lane runs alongside for the whole change (plus a margin)."""
        end = plan.back_end_m if plan.back_end_m is not None else plan.ramp_end_m + 10.0
        end = min(end, float(plan.stations[-1]))
        i = int(np.searchsorted(plan.stations, end))
        i = min(i, len(plan.path) - 1)
        s, off = _station_on(target, float(plan.path[i, 0]), float(plan.path[i, 1]))
        total = float(cumulative_length(target)[-1])
        return s < total - 1.0 and abs(off) < 2.0 * plan.lane_width_m

    def _check(self, plan: LaneChangePlan, front_m: float) -> ChangeCheck:
        ctx = self.ctx
        p = ctx.params
        ego = ctx.ego
        speed = max(abs(ego.speed_mps), 0.5 * p.turn_speed_mps)
        enter = max(plan.start_m - front_m, 0.0) / speed
        snap = ctx.snapshot
        objects = snap.objects if snap is not None else ()
        lead = ctx.require_scene().lead
        blocker = {lead.obj.object_id} if lead is not None else set()  # what we pass is not traffic
        if plan.kind is ChangeKind.OPPOSITE:
            leave = max((plan.back_end_m or plan.ramp_end_m) - front_m, 0.0) / speed
            return check_lane_change(plan.target_line, plan.lane_width_m, objects, (ego.pose.x_m, ego.pose.y_m),
                                     speed, ego.length_m, enter, leave + p.overtake_min_free_s - 8.0,
                                     max(p.lane_change_check_horizon_s, leave + 4.0), p.lane_change_safety_m,
                                     ignore=blocker)
        return check_lane_change(plan.target_line, plan.lane_width_m, objects, (ego.pose.x_m, ego.pose.y_m), speed,
                                 ego.length_m, enter, None, p.lane_change_check_horizon_s, p.lane_change_safety_m,
                                 ignore=blocker)

    def _mark_blocked(self, scene: Scene) -> None:
        ctx = self.ctx
        if ctx.route is None:
            return
        obstacle = self._obstacle(scene)
        station = scene.ego_front_m + (obstacle[0] if obstacle else 0.0)
        i = int(np.clip(np.searchsorted(scene.ahead.stations, station), 0, len(scene.ahead.stations) - 1))
        route_index = int(scene.ahead.vertex_route_index[i])
        ctx.extras["blocked_edge"] = ctx.route.edges[route_index]


class _Changing(_InLaneChange):
    """A change in progress: follow the path, watch for danger, finish at the ramp end."""

    finish_target = "Drive"

    def phase_end(self) -> float:
        plan = self.lc.plan
        assert plan is not None
        return plan.ramp_end_m

    def step(self) -> Result:
        ctx = self.ctx
        danger = self.danger()
        if danger is not None:
            ctx.extras["abort_reason"] = danger.reason
            return self.transit("LaneChangeAbort", reason=f"acute danger: {danger.reason}")
        if self.front_station() >= self.phase_end():
            return self.finished()
        self.follow_plan()
        return self.forward()

    def finished(self) -> Result:
        return self.transit(self.finish_target, reason="on the new lane")

    def reroute_from_here(self) -> None:
        """Adjust the mission graph after the change (paper §IV-B2): route on from the new lane.

        Also after a change the mission asked for: the route's lane-change edge joins two sparse
        waypoints, the change itself happened wherever the check allowed it.
        """
        ctx = self.ctx
        if ctx.mission_planner is None or ctx.mission is None:
            return
        try:
            route = ctx.mission_planner.plan(ctx.mission, ctx.ego.pose, first_checkpoint=ctx.next_checkpoint)
        except Exception as exc:  # no route from the new lane: Drive's off-track check will replan
            ctx.say(f"no route from the new lane: {exc}")
            return
        ctx.set_route(route, first_checkpoint=ctx.next_checkpoint)


class _ChangeToNeighbour(_Changing):
    """A change onto a same-direction lane: afterwards the route is adjusted from the new lane."""

    @reacts(EvProcess, targets=(("LaneChangeAbort", "acute danger"), ("Drive", "on the new lane")))
    def on_process(self, ev: EvProcess) -> Result:
        return self.step()

    def finished(self) -> Result:
        self.reroute_from_here()
        return super().finished()


class ChangeToLeftLane(_ChangeToNeighbour):
    parent = LaneChange


class ChangeToRightLane(_ChangeToNeighbour):
    parent = LaneChange


class ChangeToLeftOppositeLane(_Changing):
    parent = LaneChange

    @reacts(EvProcess, targets=(("LaneChangeAbort", "oncoming vehicle"),
                                ("DriveOnOppositeLane", "on the oncoming lane")))
    def on_process(self, ev: EvProcess) -> Result:
        return self.step()

    def finished(self) -> Result:
        return self.transit("DriveOnOppositeLane", reason="on the oncoming lane")


class DriveOnOppositeLane(_Changing):
    parent = LaneChange

    def phase_end(self) -> float:
        plan = self.lc.plan
        assert plan is not None and plan.back_start_m is not None
        return plan.back_start_m

    @reacts(EvProcess, targets=(("LaneChangeAbort", "oncoming vehicle"),
                                ("ChangeBackFromOppositeLane", "passed the obstacle")))
    def on_process(self, ev: EvProcess) -> Result:
        return self.step()

    def finished(self) -> Result:
        return self.transit("ChangeBackFromOppositeLane", reason="passed the obstacle")


class ChangeBackFromOppositeLane(_Changing):
    parent = LaneChange

    def phase_end(self) -> float:
        plan = self.lc.plan
        assert plan is not None and plan.back_end_m is not None
        return plan.back_end_m

    def danger(self) -> ChangeCheck | None:
        return None  # changing back is the way out of danger

    @reacts(EvProcess, targets=(("Drive", "back on the own lane"),))
    def on_process(self, ev: EvProcess) -> Result:
        return self.step()


class LaneChangeAbort(_InLaneChange):
    """Plan a safe abortion: a short ramp back to the lane we came from (the retreat point)."""

    parent = LaneChange

    @reacts(EvProcess, targets=(("LaneChangeRecover", "retreat planned"),))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        lc = self.lc
        plan = lc.plan
        assert plan is not None
        ego = ctx.ego
        lc.aborts += 1
        lc.abort_target = plan.target_line  # the lane that was not free: retry once it is
        base = plan.base_line
        s, off = _station_on(base, ego.pose.x_m, ego.pose.y_m)
        length = float(np.clip(abs(ego.speed_mps) * 2.5, 8.0, 20.0))
        # a ramp from where we are back onto the base lane, built like any change
        here = np.array([[ego.pose.x_m, ego.pose.y_m]])
        view = _view(np.vstack([here, base[cumulative_length(base) > s + 1.0]]))
        shifted = _shift_line(view.polyline, off)
        retreat = lane_change_path(_view(shifted), base, 0.0, length)
        retreat = resample_polyline(retreat, 1.0)
        half = 0.5 * ego.length_m
        gap = plan.obstacle_gap_m
        lc.plan = LaneChangePlan(ChangeKind.RIGHT if plan.kind is not ChangeKind.RIGHT else ChangeKind.LEFT, retreat,
                                 cumulative_length(retreat), half, half + length, None, None, base, plan.base_line,
                                 plan.lane_width_m, gap)
        ctx.say(f"lane change aborted: {ctx.extras.pop('abort_reason', 'danger')}")
        self.follow_plan()
        return self.transit("LaneChangeRecover", reason="retreat to the original lane")


class LaneChangeRecover(_InLaneChange):
    """Execute the abortion to the retreat point, then retry when the lane is free."""

    parent = LaneChange

    def _abandoned_lane_free(self) -> bool:
        lc = self.lc
        plan = lc.plan
        if lc.abort_target is None or plan is None:
            return True
        p = self.ctx.params
        return _free_for(self.ctx, lc.abort_target, plan.lane_width_m, p.overtake_min_free_s, p.lane_change_safety_m)

    @reacts(EvProcess, targets=(("LaneChangePrepare", "back on the lane, retry"),))
    def on_process(self, ev: EvProcess) -> Result:
        lc = self.lc
        plan = lc.plan
        assert plan is not None
        front = self.front_station()
        ctx = self.ctx
        held = abs(ctx.ego.speed_mps) < ctx.params.stopped_speed_mps and self.in_state_s() > 1.0
        if front >= plan.ramp_end_m or (held and self._abandoned_lane_free()):
            lc.plan = None  # plan afresh from where we are
            return self.transit("LaneChangePrepare", reason="at the retreat point: retry when the lane is free")
        self.follow_plan()
        return self.forward()


def _free_for(ctx: object, line: FloatArray, lane_width_m: float, horizon_s: float, safety_m: float) -> bool:
    """No vehicle on ``line`` comes within ``safety_m`` of the ego during ``horizon_s`` (ego standing)."""
    snap = getattr(ctx, "snapshot", None)
    if snap is None:
        return True
    ego = snap.ego
    check = check_lane_change(line, lane_width_m, snap.objects, (ego.pose.x_m, ego.pose.y_m), 0.0, ego.length_m,
                              0.0, horizon_s, horizon_s, safety_m)
    return check.clear


def _shift_line(line: FloatArray, offset_m: float) -> FloatArray:
    """The polyline moved sideways by ``offset_m`` (left positive)."""
    if len(line) < 2:
        return line
    d = np.gradient(line, axis=0)
    n = np.column_stack([-d[:, 1], d[:, 0]])
    n /= np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-9)[:, None]
    return line + offset_m * n
