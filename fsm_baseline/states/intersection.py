"""``Intersection`` (paper Fig. 8, §IV-D): approach, queue, stop, precedence, merge, drive through.

On entering, the state fixes the crossing ahead (the route's next connector edge, its entry and
exit, the intersection object). ``IntersectionApproach`` branches near the entry on the type of
entry: a stop line (``IntersectionStop`` -> ``IntersectionWait``: 4-way precedence, then the moving
traffic check), a priority entry that is free (``IntersectionPrioDriveInside``) or one that must
yield, e.g. a left turn across oncoming priority traffic (``IntersectionPrioStop`` -> ``PrioWait``).
``IntersectionRecover`` repositions after no progress, then marks the connector blocked and replans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import EgoState, Gear, Maneuver, TrackedObject, Trajectory, TurnSignal
from annieway_gym.world.geometry import FloatArray, cumulative_length, wrap_angle
from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from annieway_gym.world.road_graph import Intersection as IntersectionInfo
from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.managers.precedence import PrecedenceRegistry
from fsm_baseline.managers.progress import ProgressMonitor
from fsm_baseline.managers.traffic import MovingTrafficCheck, MtcResult, ego_clear_time, ego_clear_times
from fsm_baseline.motion.paths import trajectory_along
from fsm_baseline.motion.profile import SpeedPlan, integrate_profile, stopping_distance_m
from fsm_baseline.scene.route_tracker import EventKind
from fsm_baseline.scene.scene import Scene
from fsm_baseline.states.top import Active, PlannerState

BRANCH_DISTANCE_M = 12.0  # decide how to enter this far before the entry (or the stopping distance)


@dataclass(frozen=True, slots=True)
class Crossing:
    """The ego's passage through one intersection, fixed when Intersection is entered."""

    route_index: int  # index in the route of the connector edge
    entry_node: int
    exit_node: int
    info: IntersectionInfo | None
    has_stop: bool
    maneuver: Maneuver | None
    through_m: float  # the intersection ends this far along the crossing edge
    @property
    def signal(self) -> TurnSignal:
        if self.maneuver is Maneuver.TURN_LEFT:
            return TurnSignal.LEFT
        if self.maneuver is Maneuver.TURN_RIGHT:
            return TurnSignal.RIGHT
        return TurnSignal.NONE


def entry_distance(scene: Scene, crossing: Crossing) -> float:
    """Front bumper to the intersection entry along the route (negative once inside)."""
    for e in scene.ahead.events:
        if e.kind is EventKind.INTERSECTION and e.route_index == crossing.route_index:
            return e.distance_m
    return -math.inf if scene.progress.route_index > crossing.route_index else math.inf


def passed(scene: Scene, crossing: Crossing) -> bool:
    """The whole car is beyond the intersection (the connector, or the crossing part of a lane)."""
    index, station, half = scene.progress.route_index, scene.progress.station_m, 0.5 * scene.ego.length_m
    if index == crossing.route_index:
        return station > crossing.through_m + half
    return index > crossing.route_index and (index > crossing.route_index + 1 or station > half)


class Intersection(PlannerState):
    parent = Active
    initial = "IntersectionApproach"

    def on_entry(self) -> None:
        super().on_entry()
        ctx = self.ctx
        scene = ctx.require_scene()
        graph = ctx.require_graph()
        event = scene.next_event(EventKind.INTERSECTION)
        self.crossing: Crossing | None = None
        if event is None or ctx.route is None:
            return  # nothing ahead after all (the route changed): on_process hands back to Drive
        edge = graph.edges[ctx.route.edges[event.route_index]]
        index = edge.intersection if edge.kind is EdgeKind.VIRTUAL else ctx.tracker.entry_intersection.get(edge.src) \
            if ctx.tracker is not None else None
        info = graph.intersections[index] if index is not None else None
        through = edge.length_m if edge.kind is EdgeKind.VIRTUAL else min(edge.length_m,
                                                                          ctx.params.intersection_through_m)
        self.crossing = Crossing(event.route_index, edge.src, edge.dst, info, graph.nodes[edge.src].is_stop,
                                 event.maneuver, through)
        p = ctx.params
        self.progress = ProgressMonitor(p.intersection_progress_timeout_s, p.recovery_progress_m)
        self.mtc = MovingTrafficCheck(p.merge_gap_s, p.merge_spacing_m, p.mtc_hysteresis_s, p.mtc_horizon_s,
                                      p.mtc_conflict_radius_m, p.mtc_clear_margin_s)
        self.recover_attempts = 0
        self.backed_off = False  # the one back-off out of a mutual block (IntersectionDriveInside) is used
        self.arrivals_s: dict[int, float] = {}  # when vehicles came to a stop at the other stop lines
        self.ego_arrival_s: float | None = None
        self.observer = PrecedenceRegistry(graph, info, edge.src, p.stopline_register_radius_m) \
            if info is not None and self.crossing.has_stop else None
        self._stops_xy: FloatArray | None = None
        self._clear_memo: tuple[tuple[object, ...], FloatArray] | None = None

    @reacts(EvProcess, targets=(("IntersectionRecover", "no progress"), ("Drive", "through the intersection"),
                                ("Drive", "no intersection ahead"), ("LaneChange", "lane blocked before the entry")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.require_scene()
        if self.crossing is None:
            return self.transit("Drive", reason="no intersection ahead on the route")
        if passed(scene, self.crossing):
            return self.transit("Drive", reason="through the intersection")
        # a static obstacle in the lane before the entry: get past it (or replan) as on any lane; a
        # vehicle standing there is a queue, the intersection states' business
        blockade = ctx.blockades.update(ctx.time_s, scene.objects, scene.obstacles)
        static = blockade is not None and blockade.object_id is None
        if blockade is not None and static and blockade.gap_m < entry_distance(scene, self.crossing):
            ctx.extras["lane_change_cause"] = "blocked"
            ctx.extras["blockade"] = blockade
            return self.transit("LaneChange", reason=f"lane blocked before the intersection: {blockade.reason}")
        if self.observer is not None and ctx.snapshot is not None:
            self.observer.observe_arrivals(ctx.snapshot.objects, ctx.time_s, self.arrivals_s)
        self.progress.update(ctx.time_s, scene.progress.travelled_m)
        if self.progress.stalled(ctx.time_s):
            return self.transit("IntersectionRecover", reason="no progress at the intersection")
        return self.forward()

    # -- shared by the substates ------------------------------------------------------------------
    def mtc_check(self) -> MtcResult:
        """The moving traffic check along the ego's path through the connector and a little beyond."""
        ctx = self.ctx
        scene = ctx.require_scene()
        p = ctx.params
        crossing = self.crossing
        assert crossing is not None
        d_entry = entry_distance(scene, crossing)
        entry_station = scene.ego_front_m + (d_entry if math.isfinite(d_entry) else 0.0)
        graph = ctx.require_graph()
        connector = graph.edges[ctx.route.edges[crossing.route_index]] if ctx.route else None
        length = connector.length_m if connector is not None else 20.0
        s = scene.ahead.stations
        keep = (s >= entry_station - 2.0) & (s <= entry_station + length + 15.0)
        path = scene.ahead.polyline[keep]
        if len(path) < 2:
            path = scene.ahead.polyline[-2:]
        clear = self._clear_times(path, d_entry, abs(scene.speed_mps), scene.ego.length_m)
        exclude = same_lane_vehicles(ctx, scene)
        stops = self._other_stop_lines(graph)
        # the centre enters the connector after driving d_entry plus half a car length
        # (ego_clear_time measures the rear: ego length further than its argument)
        d_centre = max(d_entry, 0.0) if math.isfinite(d_entry) else 0.0
        entry = ego_clear_time(d_centre - 0.5 * scene.ego.length_m, abs(scene.speed_mps), 0.7 * p.max_accel_mps2,
                               p.turn_speed_mps, scene.ego.length_m)
        return self.mtc.check(ctx.time_s, graph, path, clear, ctx.snapshot.objects if ctx.snapshot else (),
                              exclude, stops, ego_entry_s=entry + p.mtc_gap_margin_s)

    def _clear_times(self, path: FloatArray, d_entry_m: float, speed_mps: float, ego_length_m: float) -> FloatArray:
        """When the ego's rear passes each vertex of ``path`` (``ego_clear_times``); the same array as
        last time for the same path, entry distance and speed (the ego waiting at its line)."""
        p = self.ctx.params
        accel_mps2, cruise_mps = 0.7 * p.max_accel_mps2, p.turn_speed_mps
        key = (path.shape, path.tobytes(), d_entry_m, speed_mps, ego_length_m, accel_mps2, cruise_mps)
        if self._clear_memo is None or self._clear_memo[0] != key:
            s = cumulative_length(path)
            stations = s + max(d_entry_m, 0.0) if math.isfinite(d_entry_m) else s
            clear = ego_clear_times(stations, speed_mps, accel_mps2, cruise_mps, ego_length_m)
            self._clear_memo = (key, clear)
        return self._clear_memo[1]

    def _other_stop_lines(self, graph: RoadGraph) -> FloatArray | None:
        """The stop lines of the crossing's intersection but the ego's own (made once per crossing)."""
        crossing = self.crossing
        assert crossing is not None
        if crossing.info is None:
            return None
        if self._stops_xy is None:
            self._stops_xy = np.array([[graph.nodes[n].x_m, graph.nodes[n].y_m] for n in crossing.info.stop_entries
                                       if n != crossing.entry_node]).reshape(-1, 2)
        return self._stops_xy


def same_lane_vehicles(ctx: object, scene: Scene) -> set[int]:
    """Vehicles ahead of or behind the ego in its own lane, moving its way: not cross traffic."""
    out = set()
    for o in scene.objects:
        if o.in_lane and abs(wrap_angle(o.heading_error_rad)) < SAME_WAY_RAD \
                and (o.gap_m > 0 or o.gap_m < -scene.ego.length_m):
            out.add(o.obj.object_id)
    snap = getattr(ctx, "snapshot", None)
    if snap is not None:
        ego = scene.ego.pose
        x0, y0, yaw0 = ego.x_m, ego.y_m, ego.yaw_rad
        c, s = math.cos(yaw0), math.sin(yaw0)
        half_lane = 0.5 * scene.lane_width_m
        for obj in snap.objects:  # directly behind on the approach lane
            dx, dy = obj.pose.x_m - x0, obj.pose.y_m - y0
            if dx * c + dy * s < 0 and abs(-dx * s + dy * c) < half_lane and \
                    abs(wrap_angle(obj.pose.yaw_rad - yaw0)) < SAME_WAY_RAD:
                out.add(obj.object_id)
    return out


SAME_WAY_RAD = math.radians(35)  # a vehicle heading within this of the ego's lane moves its way


class _InIntersection(PlannerState):
    """Behaviour shared by the Intersection substates (each declares ``parent = Intersection``)."""

    @property
    def inter(self) -> Intersection:
        return self.outer(Intersection)

    @property
    def crossing(self) -> Crossing:
        crossing = self.inter.crossing
        assert crossing is not None, "every reaction checks has_crossing() first"
        return crossing

    def has_crossing(self) -> bool:
        """False when the Intersection found nothing ahead on entry: let it hand back to Drive."""
        return self.inter.crossing is not None

    def drive_to_entry(self, stop: bool, stop_offset_m: float = 0.0) -> float:
        ctx = self.ctx
        scene = ctx.require_scene()
        d = entry_distance(scene, self.crossing)
        stop_at = max(d - stop_offset_m, 0.0) if stop and math.isfinite(d) else None
        ctx.output = ctx.drive(speed_cap_mps=None if d > 30.0 else max(ctx.params.turn_speed_mps, 0.5 * d),
                               stop_at_m=stop_at, turn_signal=self.crossing.signal)
        return d

    def drive_through(self) -> None:
        ctx = self.ctx
        ctx.output = ctx.drive(speed_cap_mps=self._through_speed(), turn_signal=self.crossing.signal)

    def _through_speed(self) -> float:
        m = self.crossing.maneuver
        p = self.ctx.params
        return p.turn_speed_mps if m in (Maneuver.TURN_LEFT, Maneuver.TURN_RIGHT) else 2.0 * p.turn_speed_mps

    def stopped_at(self, d_m: float) -> bool:
        p = self.ctx.params
        return abs(self.ctx.require_scene().speed_mps) < p.stopped_speed_mps and d_m <= 1.0


class IntersectionApproach(_InIntersection):
    parent = Intersection

    @reacts(EvProcess, targets=(("IntersectionQueue", "vehicle in front"), ("IntersectionStop", "yield road"),
                                ("IntersectionPrioDriveInside", "priority road, free"),
                                ("IntersectionPrioStop", "priority road, must yield")))
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        ctx = self.ctx
        scene = ctx.require_scene()
        crossing = self.crossing
        d = entry_distance(scene, crossing)
        lead = scene.lead
        if lead is not None and math.isfinite(d) and 0 < lead.gap_m < d:
            return self.transit("IntersectionQueue", reason=f"vehicle {lead.obj.object_id} in front")
        branch = max(BRANCH_DISTANCE_M, 1.5 * stopping_distance_m(abs(scene.speed_mps), ctx.params.comfort_decel_mps2))
        if d <= branch:
            if crossing.has_stop:
                return self.transit("IntersectionStop", reason="stop line at the entry")
            mtc = self.inter.mtc_check()
            if mtc.free:
                return self.transit("IntersectionPrioDriveInside", reason="priority entry, traffic clear")
            return self.transit("IntersectionPrioStop", reason=f"priority entry, yield: {mtc.reason}")
        self.drive_to_entry(stop=crossing.has_stop)
        return self.forward()


class IntersectionQueue(_InIntersection):
    parent = Intersection

    @reacts(EvProcess, targets=(("IntersectionApproach", "queue moved on"),))
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        scene = self.ctx.require_scene()
        d = entry_distance(scene, self.crossing)
        lead = scene.lead
        if lead is None or not (0 < lead.gap_m < d) or d <= BRANCH_DISTANCE_M:
            return self.transit("IntersectionApproach", reason="no vehicle in front before the entry")
        self.drive_to_entry(stop=self.crossing.has_stop)
        return self.forward()


class IntersectionStop(_InIntersection):
    """Yield road: stop with the front bumper at the line."""
    parent = Intersection


    @reacts(EvProcess, targets=(("IntersectionWait", "stopped at the line"),))
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        d = self.drive_to_entry(stop=True)
        if self.stopped_at(d):
            self.inter.ego_arrival_s = self.ctx.time_s
            return self.transit("IntersectionWait", reason=f"stopped {max(d, 0.0):.2f} m before the line")
        return self.forward()


class IntersectionWait(_InIntersection):
    """Register the vehicles at the other stop lines (they go first), then the moving traffic check."""
    parent = Intersection

    def on_entry(self) -> None:
        super().on_entry()
        ctx = self.ctx
        inter = self.inter
        self.registry = None
        info = inter.crossing.info if inter.crossing is not None else None
        if info is not None and inter.crossing is not None:
            p = ctx.params
            self.registry = PrecedenceRegistry(ctx.require_graph(), info, inter.crossing.entry_node,
                                               p.stopline_register_radius_m)
            self.registry.register(ctx.snapshot.objects if ctx.snapshot else (), inter.arrivals_s, inter.ego_arrival_s)
            if self.registry.waiting:
                ctx.say(f"precedence: waiting for {sorted(self.registry.waiting)}")
        inter.mtc.reset()

    @reacts(EvProcess, targets=(("IntersectionDriveInside", "our turn and traffic clear"),))
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        ctx = self.ctx
        p = ctx.params
        inter = self.inter
        inter.progress.reset(ctx.time_s, inter.progress.best)  # waiting for precedence is progress
        self.drive_to_entry(stop=True)
        objects = ctx.snapshot.objects if ctx.snapshot else ()
        if self.registry is not None:
            self.registry.update(objects)
        waited = self.in_state_s()
        if waited < p.min_wait_stopline_s:
            return self.forward()
        if self.registry is not None and not self.registry.ego_has_precedence and waited < p.max_intersection_wait_s:
            return self.forward()
        mtc = inter.mtc_check()
        if mtc.go or (waited >= p.max_intersection_wait_s and mtc.free):
            return self.transit("IntersectionDriveInside", reason=f"precedence ours, {mtc.reason}")
        return self.forward()


class IntersectionDriveInside(_InIntersection):
    """Drive through; resolve a standstill where the ego and a crossing vehicle block each other.

    Two cars that entered together can end up standing inside the intersection, each in the
    other's way: the ego's corner reaches into the lane of a car that waits for it, and the
    collision check holds the ego for that car. After ``intersection_deadlock_s`` of this the ego
    backs off up to ``intersection_backoff_m`` straight behind it (once per crossing) to clear the
    other's lane, then drives on when the other has passed.
    """

    parent = Intersection

    def on_entry(self) -> None:
        super().on_entry()
        self.deadlock_since_s: float | None = None
        self.backoff_start: tuple[float, float] | None = None
        self.backoff_since_s = -math.inf
        self.backoff_from: TrackedObject | None = None
        self.backoff_limit_m = 0.0

    @reacts(EvProcess, targets=())
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        if self._backing_off():
            return self.forward()
        self.drive_through()
        return self.forward()

    def _backing_off(self) -> bool:
        """True while reversing out of a mutual block (output set)."""
        ctx = self.ctx
        p = ctx.params
        ego = ctx.ego
        if self.backoff_start is not None:
            left_m = self.backoff_limit_m - math.dist(self.backoff_start, (ego.pose.x_m, ego.pose.y_m))
            # out of its way with a margin (its driver keeps one too), or as far as allowed (the profile's
            # last few centimetres are below what the controller moves the car for), or out of time
            blocker = self.backoff_from
            clear = blocker is None or not in_way_of(ego, blocker, CLEAR_MARGIN_M)
            done = clear or left_m <= 0.3 or ctx.time_s - self.backoff_since_s > BACKOFF_TIMEOUT_S
            if not done and self._room_behind_m() > 0.2:
                ctx.output = self._reverse(left_m)
                return True
            if abs(ego.speed_mps) >= p.stopped_speed_mps:
                ctx.output = ctx.stop_now(p.comfort_decel_mps2, TurnSignal.HAZARD)
                return True
            self.backoff_start = None
            return False
        if self.inter.backed_off or abs(ego.speed_mps) >= p.stopped_speed_mps or ctx.snapshot is None:
            self.deadlock_since_s = None
            return False
        scene = ctx.require_scene()
        blocker = next((o for o in ctx.snapshot.objects if mutual_block(ego, scene.ahead.polyline, o)), None)
        if blocker is None:
            self.deadlock_since_s = None
            return False
        if self.deadlock_since_s is None:
            self.deadlock_since_s = ctx.time_s
        if ctx.time_s - self.deadlock_since_s < p.intersection_deadlock_s:
            return False
        # never back out over the stop line: behind it the car would be a new arrival there
        limit = min(p.intersection_backoff_m, self._room_behind_m(), self._past_entry_m(scene) - ENTRY_KEEP_M)
        if limit < 0.5:
            return False
        ctx.say(f"standing in vehicle {blocker.object_id}'s way while it waits for us: backing off up to {limit:.1f} m")
        self.inter.backed_off = True
        self.backoff_start = (ego.pose.x_m, ego.pose.y_m)
        self.backoff_since_s = ctx.time_s
        self.backoff_from = blocker
        self.backoff_limit_m = limit
        ctx.output = self._reverse(limit)
        return True

    def _past_entry_m(self, scene: Scene) -> float:
        """How far the front bumper is past the intersection entry (the stop line) along the route."""
        index, crossing = scene.progress.route_index, self.crossing
        if index < crossing.route_index:
            return 0.0
        if index > crossing.route_index:
            return math.inf
        return scene.progress.station_m + 0.5 * scene.ego.length_m

    def _reverse(self, distance_m: float) -> Trajectory:
        ctx = self.ctx
        p = ctx.params
        ego = ctx.ego.pose
        c, s = math.cos(ego.yaw_rad), math.sin(ego.yaw_rad)
        back = np.array([[ego.x_m - d * c, ego.y_m - d * s] for d in np.arange(0.0, 10.0, 1.0)])
        plan = SpeedPlan(p.backup_speed_mps, stop_at_m=max(distance_m, 0.0))
        v0 = abs(ctx.ego.speed_mps) if ctx.ego.gear is Gear.REVERSE else 0.0
        profile = integrate_profile(v0, plan, ctx.limits, p.trajectory_horizon_s, p.trajectory_dt_s)
        return trajectory_along(back, 0.0, profile, ctx.time_s, Gear.REVERSE, TurnSignal.HAZARD)

    def _room_behind_m(self) -> float:
        """Free distance straight behind the ego's rear bumper (objects within the ego's width + 0.5 m)."""
        ctx = self.ctx
        ego = ctx.ego
        c, s = math.cos(ego.pose.yaw_rad), math.sin(ego.pose.yaw_rad)
        room = ctx.params.intersection_backoff_m + 1.0
        for o in ctx.snapshot.objects if ctx.snapshot is not None else ():
            dx, dy = o.pose.x_m - ego.pose.x_m, o.pose.y_m - ego.pose.y_m
            along, across = dx * c + dy * s, -dx * s + dy * c
            if along < 0 and abs(across) < 0.5 * (ego.width_m + o.width_m) + 0.5:
                room = min(room, -along - 0.5 * (ego.length_m + o.length_m) - 1.0)
        return max(room, 0.0)


ENTRY_KEEP_M = 0.5  # a back-off keeps the front bumper this far past the entry
BACKOFF_TIMEOUT_S = 8.0  # a back-off that has not covered its distance by then is over
MUTUAL_BLOCK_AHEAD_M = 12.0  # how far ahead on its path (the ego's, or the other's heading) a block counts
MUTUAL_BLOCK_MARGIN_M = 0.3
CLEAR_MARGIN_M = 0.8  # a back-off ends when no ego corner is this close to the other's way ahead


def mutual_block(ego: EgoState, path_xy_m: FloatArray, obj: TrackedObject) -> bool:
    """Does standing ``obj`` stand on the ego's path ahead while a corner of the ego stands in the way
    straight ahead of it (so each waits for the other)?

    Only crossing traffic (headings more than 45 degrees apart) counts: a car ahead in the ego's
    direction is a queue.
    """
    if abs(obj.speed_mps) > 0.3 or abs(wrap_angle(obj.pose.yaw_rad - ego.pose.yaw_rad)) < math.radians(45):
        return False
    ex, ey = ego.pose.x_m, ego.pose.y_m
    if math.hypot(obj.pose.x_m - ex, obj.pose.y_m - ey) > MUTUAL_BLOCK_AHEAD_M + ego.length_m:
        return False
    # its box on the ego's path ahead: a path vertex at most 12 m ahead within the ego's half width of it
    pts = np.asarray(path_xy_m, dtype=float)
    if len(pts) == 0:
        return False
    d_ego = np.hypot(pts[:, 0] - ex, pts[:, 1] - ey)
    ahead = pts[d_ego <= MUTUAL_BLOCK_AHEAD_M + 0.5 * ego.length_m]
    if not len(ahead):
        return False
    c, s = math.cos(obj.pose.yaw_rad), math.sin(obj.pose.yaw_rad)
    rx, ry = ahead[:, 0] - obj.pose.x_m, ahead[:, 1] - obj.pose.y_m
    out_lon = np.maximum(np.abs(rx * c + ry * s) - 0.5 * obj.length_m, 0.0)
    out_lat = np.maximum(np.abs(-rx * s + ry * c) - 0.5 * obj.width_m, 0.0)
    if float(np.min(np.hypot(out_lon, out_lat))) > 0.5 * ego.width_m + MUTUAL_BLOCK_MARGIN_M:
        return False
    return in_way_of(ego, obj, MUTUAL_BLOCK_MARGIN_M)


def in_way_of(ego: EgoState, obj: TrackedObject, margin_m: float) -> bool:
    """Is a corner of the ego straight ahead of ``obj`` (in its frame: ahead of its front, within its
    half width plus ``margin_m``)?"""
    c, s = math.cos(obj.pose.yaw_rad), math.sin(obj.pose.yaw_rad)
    ce, se = math.cos(ego.pose.yaw_rad), math.sin(ego.pose.yaw_rad)
    hl, hw = 0.5 * ego.length_m, 0.5 * ego.width_m
    for lon, lat in ((hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)):
        x = ego.pose.x_m + lon * ce - lat * se - obj.pose.x_m
        y = ego.pose.y_m + lon * se + lat * ce - obj.pose.y_m
        along, across = x * c + y * s, -x * s + y * c
        if 0.5 * obj.length_m <= along <= 0.5 * obj.length_m + MUTUAL_BLOCK_AHEAD_M \
                and abs(across) <= 0.5 * obj.width_m + margin_m:
            return True
    return False


class IntersectionPrioDriveInside(_InIntersection):
    """Priority road: pass; stop if near the entry a new vehicle on a priority road conflicts."""
    parent = Intersection


    @reacts(EvProcess, targets=(("IntersectionPrioStop", "new conflicting vehicle"),))
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        scene = self.ctx.require_scene()
        d = entry_distance(scene, self.crossing)
        must_yield = self.crossing.maneuver is not Maneuver.STRAIGHT or self.crossing.info is not None
        if must_yield and d > stopping_distance_m(abs(scene.speed_mps), self.ctx.params.comfort_decel_mps2):
            mtc = self.inter.mtc_check()
            if not mtc.free:
                return self.transit("IntersectionPrioStop", reason=mtc.reason)
        self.drive_through()
        return self.forward()


class IntersectionPrioStop(_InIntersection):
    """Stop at the line of sight before the conflict, then wait."""
    parent = Intersection


    @reacts(EvProcess, targets=(("IntersectionPrioWait", "stopped at the line of sight"),))
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        d = self.drive_to_entry(stop=True)
        if self.stopped_at(d) or abs(self.ctx.require_scene().speed_mps) < self.ctx.params.stopped_speed_mps:
            return self.transit("IntersectionPrioWait", reason="stopped before the priority road")
        return self.forward()


class IntersectionPrioWait(_InIntersection):
    parent = Intersection

    def on_entry(self) -> None:
        super().on_entry()
        self.inter.mtc.reset()

    @reacts(EvProcess, targets=(("IntersectionPrioDriveInside", "gap in the priority traffic"),))
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        ctx = self.ctx
        inter = self.inter
        inter.progress.reset(ctx.time_s, inter.progress.best)  # yielding is progress
        self.drive_to_entry(stop=True)
        mtc = inter.mtc_check()
        if mtc.go:
            return self.transit("IntersectionPrioDriveInside", reason=mtc.reason)
        return self.forward()


class IntersectionRecover(_InIntersection):
    """No progress: try the entry again once; then mark the connector blocked and replan."""
    parent = Intersection


    @reacts(EvProcess, targets=(("IntersectionApproach", "retry"), ("Replan", "intersection blocked")))
    def on_process(self, ev: EvProcess) -> Result:
        if not self.has_crossing():
            return self.forward()
        ctx = self.ctx
        inter = self.inter
        inter.recover_attempts += 1
        if inter.recover_attempts <= 1:
            inter.progress.reset(ctx.time_s, inter.progress.best)
            return self.transit("IntersectionApproach", reason="repositioning: approach again")
        if ctx.route is not None:
            ctx.extras["blocked_edge"] = ctx.route.edges[self.crossing.route_index]
        ctx.recover_failures += 1
        ctx.extras["replan_reason"] = "intersection blocked"
        return self.transit("Replan", reason="intersection blocked: replanning")

