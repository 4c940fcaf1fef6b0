"""``Drive`` (paper Fig. 5): driving on lanes, and the branches out of it.

``DriveStart`` analyses the situation and branches; ``DriveOnLane`` follows the lane with car
following and watches the route ahead for what needs another behaviour (intersections, zones,
lane changes, K-turns, stop points, blockades, a much slower lead); ``DriveStop`` handles a stop
line outside an intersection. ``Drive`` itself checks, for every substate, that the car is still
on its route (else ``Replan``/``GetBackOnTrack``).
"""

from __future__ import annotations

import math

from annieway_gym.world.geometry import project_on_polyline, wrap_angle
from fsm_baseline.context import PlannerContext
from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.managers.progress import ProgressMonitor
from fsm_baseline.scene.route_tracker import EventKind, RouteEvent
from fsm_baseline.scene.scene import Scene
from fsm_baseline.states.top import Active, PlannerState


def stop_is_intersection(scene: Scene, stop: RouteEvent) -> bool:
    """A stop line is part of an intersection when the route leaves it on a connector."""
    nxt = scene.next_event(EventKind.INTERSECTION, after_m=stop.distance_m - 0.5)
    return nxt is not None and abs(nxt.distance_m - stop.distance_m) < 1.0


def pending_stop(scene: Scene, handled: set[int]) -> RouteEvent | None:
    """The next stop line outside intersections not stopped at yet (``handled``: route indices)."""
    for e in scene.ahead.events:
        if e.kind is EventKind.STOP_LINE and e.route_index not in handled and e.distance_m > -1.0 \
                and not stop_is_intersection(scene, e):
            return e
    return None


def kturn_or_stop_ahead(ctx: PlannerContext, scene: Scene) -> tuple[str, str] | None:
    """(state, reason) when a K-turn or a stop point outside intersections is within its trigger."""
    p = ctx.params
    uturn = scene.next_event(EventKind.UTURN)
    if uturn is not None and uturn.distance_m <= p.kturn_trigger_m:
        return "DriveKTurn", "K-turn on the route"
    stop = pending_stop(scene, ctx.handled_stops)
    if stop is not None and stop.distance_m <= p.stopline_trigger_m:
        return "DriveStop", "stop point ahead"
    return None


def on_target_lane(ctx: PlannerContext, change: RouteEvent) -> bool:
    """The mission's lane change is done already: the ego is on the lane the change edge leads to."""
    graph = ctx.require_graph()
    if ctx.route is None:
        return False
    dst = graph.nodes[graph.edges[ctx.route.edges[change.route_index]].dst].waypoint_id
    ego = ctx.ego.pose
    distance, _, heading, _ = project_on_polyline(graph.lane_polyline((dst[0], dst[1])), ego.x_m, ego.y_m)
    return distance < 1.0 and abs(wrap_angle(ego.yaw_rad - heading)) < math.radians(30)


class Drive(PlannerState):
    parent = Active
    initial = "DriveStart"

    @reacts(EvProcess, targets=(("Replan", "off the route"),))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.require_scene()
        if scene.progress.distance_m > ctx.params.off_track_distance_m:
            ctx.extras["replan_reason"] = f"{scene.progress.distance_m:.1f} m off the route"
            return self.transit("Replan", reason=str(ctx.extras["replan_reason"]))
        return self.forward()


class DriveStart(PlannerState):
    """Analyse and branch (no motion of its own: the target state drives this cycle)."""

    parent = Drive

    @reacts(EvProcess, targets=(("DriveKTurn", "K-turn on the route"), ("DriveStop", "stop point ahead"),
                                "DriveOnLane"))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.require_scene()
        special = kturn_or_stop_ahead(ctx, scene)
        if special is not None:
            return self.transit(special[0], reason=special[1])
        return self.transit("DriveOnLane", reason="normal driving")


class DriveOnLane(PlannerState):
    """Lane following: speed from the limit and the lead vehicle (car following)."""

    parent = Drive

    def on_entry(self) -> None:
        super().on_entry()
        p = self.ctx.params
        self.progress = ProgressMonitor(p.drive_progress_timeout_s, p.recovery_progress_m)
        self.slow_since: float | None = None
        self.ctx.blockades.reset()

    @reacts(EvProcess, targets=(("Zone", "zone entry ahead"), ("Intersection", "intersection ahead"),
                                ("DriveKTurn", "K-turn ahead"), ("DriveStop", "stop point ahead"),
                                ("LaneChange", "mission lane change"), ("LaneChange", "lane blocked"),
                                ("LaneChange", "slow lead"), ("DriveRecover", "no progress")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.require_scene()
        p = ctx.params
        t = ctx.time_s
        zone = scene.next_event(EventKind.ZONE)
        if zone is not None and zone.distance_m <= p.zone_trigger_m:
            return self.transit("Zone", reason="zone entry ahead")
        inter = scene.next_event(EventKind.INTERSECTION)
        if inter is not None and inter.distance_m <= p.intersection_trigger_m:
            return self.transit("Intersection", reason="intersection ahead")
        special = kturn_or_stop_ahead(ctx, scene)
        if special is not None:
            return self.transit(special[0], reason=special[1])
        change = scene.next_event(EventKind.LANE_CHANGE)
        if change is not None and change.distance_m <= p.lane_change_trigger_m and not on_target_lane(ctx, change):
            ctx.extras["lane_change_cause"] = "mission"
            return self.transit("LaneChange", reason="mission lane change")
        blockade = ctx.blockades.update(t, scene.objects, scene.obstacles)
        if blockade is not None:
            ctx.extras["lane_change_cause"] = "blocked"
            ctx.extras["blockade"] = blockade
            return self.transit("LaneChange", reason=f"lane blocked: {blockade.reason}")
        lead = scene.lead
        slow = lead is not None and 0.5 < lead.along_speed_mps < p.slow_lead_ratio * scene.speed_limit_mps
        cooldown = ctx.extras.get("lane_change_cooldown_until", -math.inf)
        if lead is not None and slow and lead.gap_m < 40.0 and t >= float(cooldown):  # type: ignore[arg-type]
            self.slow_since = t if self.slow_since is None else self.slow_since
            if t - self.slow_since >= p.slow_lead_duration_s:
                ctx.extras["lane_change_cause"] = "slow lead"
                return self.transit("LaneChange", reason=f"lead {lead.obj.object_id} much slower than desired")
        else:
            self.slow_since = None
        self.progress.update(t, scene.progress.travelled_m)
        standing_behind = lead is not None and lead.gap_m < p.standstill_gap_m + 5.0
        if self.progress.stalled(t) and not standing_behind:
            return self.transit("DriveRecover", reason="no progress on a clear lane")
        if standing_behind:
            self.progress.reset(t, scene.progress.travelled_m)  # queueing behind a vehicle is not a failure
        ctx.output = ctx.drive()
        return self.forward()


class DriveStop(PlannerState):
    """A stop point outside an intersection: stop at it, wait briefly, then go on."""

    parent = Drive

    def on_entry(self) -> None:
        super().on_entry()
        self.stopped_at: float | None = None
        self.node: int | None = None

    @reacts(EvProcess, targets=(("DriveOnLane", "stopped and waited"), ("DriveOnLane", "stop gone"),
                                ("DriveRecover", "no progress")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.require_scene()
        p = ctx.params
        if self.in_state_s() > p.drive_stop_progress_timeout_s:
            return self.transit("DriveRecover", reason="stuck before a stop point")
        stop = pending_stop(scene, ctx.handled_stops)
        if stop is None:
            return self.transit("DriveOnLane", reason="stop gone")
        self.node = stop.node
        ctx.output = ctx.drive(stop_at_m=max(stop.distance_m, 0.0))
        if abs(scene.speed_mps) < p.stopped_speed_mps and stop.distance_m <= 1.0:
            self.stopped_at = ctx.time_s if self.stopped_at is None else self.stopped_at
            if ctx.time_s - self.stopped_at >= p.drive_stop_wait_s:
                ctx.handled_stops.add(stop.route_index)
                return self.transit("DriveOnLane", reason="stopped and waited")
        return self.forward()
