"""Free-space behaviours: ``DriveKTurn``, ``DriveRecover``, ``GetBackOnTrack``, ``GlobalRecover``.

All four stop the car, plan a path with the free-space planners (paper §IV-B3, §IV-B5, §IV-C,
§IV-A) and follow it gear segment by gear segment (:class:`PathFollower`). A plan that cannot be
found is retried a few times; then the state counts a recovery failure and hands over to the
next, more general fallback, up to ``GlobalRecover``, which only gives up its checkpoint when
its timeout runs out. None of them raises on a planner failure.

During these manoeuvres the car legitimately leaves its lane (a K-turn crosses the road, a
recovery circumnavigates an obstacle), so they do not forward ``EvProcess`` to ``Drive``'s
off-track check; each handles escalation itself.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import LineString, Point

from annieway_gym.routing import RouteError
from annieway_gym.types import FloatArray, Pose2D, StaticObstacle, TrackedObject, TurnSignal
from annieway_gym.world.road_graph import Edge, EdgeKind, NodeKind
from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.planning.free_navigation import FreeNavigator, reentry_pose
from fsm_baseline.planning.kturn import kturn_params, plan_kturn
from fsm_baseline.planning.zone_planner import ZonePlan
from fsm_baseline.scene.route_tracker import EventKind
from fsm_baseline.states.drive import Drive
from fsm_baseline.states.free_space import (
    PathFollower,
    nearby_obstacles,
    planner_params,
    rear_axle_pose,
    road_area,
    vehicle_params,
)
from fsm_baseline.states.replan import Replan
from fsm_baseline.states.top import Active, PlannerState

OBSTACLE_RADIUS_M = 60.0  # obstacles and objects this close to the car matter to a free-space plan


class FreeSpaceManoeuvre(PlannerState):
    """Shared mechanics: stop, plan (with retries), follow, detect blocked paths and lost progress.

    Subclasses give ``make_plan`` (``None`` result = nothing to do) and react to the outcome of
    :meth:`advance`: ``"driving"``, ``"planning"``, ``"done"`` or ``"failed"``.
    """

    def on_entry(self) -> None:
        super().on_entry()
        self.follower: PathFollower | None = None
        self.navigator: FreeNavigator | None = None
        self.failed_plans = 0
        self.next_try_s = -math.inf
        self.best_remaining_m = math.inf
        self.last_progress_s = self.ctx.time_s
        self.last_reason = ""
        self.plans = 0

    # -- to override --------------------------------------------------------------------------
    def make_plan(self, rear: Pose2D) -> ZonePlan | None:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- shared -------------------------------------------------------------------------------
    def obstacles(self) -> tuple[list[StaticObstacle], list[TrackedObject]]:
        snap = self.ctx.snapshot
        if snap is None:
            return [], []
        near = nearby_obstacles(snap.static_obstacles, snap.objects, snap.ego.pose, OBSTACLE_RADIUS_M)
        static = [o for o in near if isinstance(o, StaticObstacle)]
        objects = [o for o in near if isinstance(o, TrackedObject)]
        return static, objects

    def standing(self) -> bool:
        return abs(self.ctx.ego.speed_mps) < self.ctx.params.stopped_speed_mps

    def advance(self, turn_signal: TurnSignal = TurnSignal.NONE) -> str:
        """One cycle of stop / plan / follow; sets ``ctx.output``."""
        ctx = self.ctx
        p = ctx.params
        rear = rear_axle_pose(p, ctx.ego.pose)
        if self.follower is not None and self._path_blocked():
            ctx.say(f"{self.name}: path blocked, replanning")
            self.follower = None
        if self.follower is None:
            ctx.output = ctx.stop_now(p.comfort_decel_mps2, turn_signal)
            if not self.standing() or ctx.time_s < self.next_try_s:
                return "planning"
            plan = self.make_plan(rear)
            self.plans += 1
            if plan is None:
                return "done"
            if not plan.found:
                self.failed_plans += 1
                self.last_reason = plan.reason
                self.next_try_s = ctx.time_s + p.free_space_retry_s
                ctx.say(f"{self.name}: no path ({plan.reason}), attempt {self.failed_plans}")
                return "failed" if self.failed_plans >= p.free_space_attempts else "planning"
            self.failed_plans = 0
            self.follower = PathFollower(plan, planner_params(p, ctx.ego).speed, p.free_space_ref_from_rear_axle_m,
                                         p.free_space_segment_end_m)
            self.best_remaining_m = math.inf
            self.last_progress_s = ctx.time_s
            ctx.say(f"{self.name}: path of {plan.length_m:.1f} m, {plan.direction_changes} direction changes")
        follower = self.follower
        ctx.output = follower.step(ctx.ego, rear, ctx.time_s, turn_signal)
        if follower.finished:
            return "done"
        remaining = follower.remaining_m()
        if remaining < self.best_remaining_m - p.recovery_progress_m:
            self.best_remaining_m = remaining
            self.last_progress_s = ctx.time_s
        if ctx.time_s - self.last_progress_s > p.free_space_progress_timeout_s:
            self.last_reason = "no progress along the path"
            self.follower = None
            self.failed_plans += 1
            return "failed" if self.failed_plans >= p.free_space_attempts else "planning"
        return "driving"

    def _path_blocked(self) -> bool:
        if self.navigator is None or self.follower is None:
            return False
        static, objects = self.obstacles()
        if not static and not objects:
            return False
        checker = self.navigator.planner.checker_for(self.navigator.obstacles(static, objects))
        rest = self.follower.remaining_poses()
        return rest.shape[0] > 0 and not checker.all_free(rest[:: 2])

    def navigate(self, rear: Pose2D, goal: Pose2D | None, lane_xy_m: FloatArray | None = None,
                 min_ahead_m: float = 10.0) -> ZonePlan:
        """Free navigation to ``goal``, or onto ``lane_xy_m`` at least ``min_ahead_m`` along it."""
        ctx = self.ctx
        p = ctx.params
        graph = ctx.require_graph()
        pts = [(rear.x_m, rear.y_m)]
        if goal is not None:
            pts.append((goal.x_m, goal.y_m))
        if lane_xy_m is not None:
            lane = LineString(lane_xy_m)
            s0 = lane.project(Point(rear.x_m, rear.y_m))
            far = lane.interpolate(min(lane.length, s0 + min_ahead_m + 30.0))
            pts.append((float(far.x), float(far.y)))
        area = road_area(graph, pts, p.free_space_margin_m)
        car = Point(rear.x_m, rear.y_m)
        if not area.is_empty and not area.buffer(-0.5 * ctx.ego.width_m).contains(car):
            # off the road (displaced, or beside it after a manoeuvre): the ground the car stands on and a
            # corridor from there to the nearest road count as drivable, or it could never come back
            nearest = shapely.ops.nearest_points(area, car)[0]
            corridor = LineString([(car.x, car.y), (nearest.x, nearest.y)]).buffer(0.5 * ctx.ego.width_m + 1.5)
            area = shapely.union_all([area, car.buffer(ctx.ego.length_m + 1.0), corridor]).buffer(1e-3).buffer(-1e-3)
        if area.is_empty:
            return ZonePlan(False, "no road around the car")
        self.navigator = FreeNavigator(area, planner_params(p, ctx.ego))
        static, objects = self.obstacles()
        if goal is not None:
            return self.navigator.plan(rear, goal, static, objects)
        assert lane_xy_m is not None
        return self.navigator.plan_to_lane(rear, lane_xy_m, static, objects, min_ahead_m)

    def kturn(self, rear: Pose2D, before: Edge, after: Edge) -> ZonePlan:
        """A K-turn from ``before``'s lane onto ``after``'s (its oncoming lane), planned in the B-shaped
        space of the two lane strips (paper §IV-B4)."""
        ctx = self.ctx
        graph = ctx.require_graph()
        cur = graph.lane_polyline(before.lane_id) if before.lane_id is not None else before.polyline
        onc = graph.lane_polyline(after.lane_id) if after.lane_id is not None else after.polyline
        w_cur, w_onc = before.width_m, after.width_m
        # the B-shaped space is the union of the two lane strips: where the RNDF leaves a gap between
        # the centre lines (a median, or coarse geometry), widen both strips until they meet
        gap = LineString(onc).distance(Point(rear.x_m, rear.y_m))
        if gap > 0.5 * (w_cur + w_onc) - 0.2:
            w_cur = w_onc = gap + 0.4
        static, objects = self.obstacles()
        params = kturn_params(planner_params(ctx.params, ctx.ego))
        return plan_kturn(rear, cur, onc, w_cur, w_onc, [*static, *objects], params=params,
                          goal_ahead_m=0.5 * ctx.ego.length_m)

    def count_failure(self) -> bool:
        """Count a failed recovery; true when the specific recoveries are exhausted."""
        ctx = self.ctx
        ctx.recover_failures += 1
        return ctx.recover_failures > ctx.params.recover_attempts


class DriveKTurn(FreeSpaceManoeuvre):
    """A K-turn the mission schedules (a U-turn edge): stop before the U-turn point, plan the turn onto
    the oncoming lane with the zone planner in the B-shaped space of the two lanes, drive it."""

    parent = Drive

    def on_entry(self) -> None:
        super().on_entry()
        self.uturn_index: int | None = None
        self.approaching = True

    @reacts(EvProcess, targets=(("DriveStart", "no U-turn ahead"), ("DriveStart", "K-turn done"),
                                ("Replan", "K-turn impossible"),
                                ("GlobalRecover", "K-turn impossible, recoveries failed")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        p = ctx.params
        scene = ctx.require_scene()
        if self.approaching:
            uturn = scene.next_event(EventKind.UTURN)
            if uturn is None:
                return self.transit("DriveStart", reason="no U-turn ahead")
            self.uturn_index = uturn.route_index
            stop_at = max(uturn.distance_m - p.kturn_stop_before_m, 0.0)
            ctx.output = ctx.drive(speed_cap_mps=p.zone_approach_speed_mps, stop_at_m=stop_at,
                                   turn_signal=TurnSignal.LEFT)
            if self.standing() and stop_at <= 1.5:
                self.approaching = False
                ctx.say("K-turn: stopped, planning the turn")
            return self.discard()
        outcome = self.advance(TurnSignal.LEFT)
        if outcome == "done":
            assert ctx.tracker is not None and self.uturn_index is not None
            ctx.tracker.continue_from(self.uturn_index + 1)
            ctx.recover_failures = 0
            gears = self.follower.gear_changes if self.follower is not None else 0
            return self.transit("DriveStart", reason=f"K-turn done ({gears} gear changes)")
        if outcome == "failed":
            if self.uturn_index is not None and ctx.route is not None:
                ctx.extras["blocked_edge"] = ctx.route.edges[self.uturn_index]
            if self.count_failure():
                return self.transit("GlobalRecover", reason=f"K-turn impossible: {self.last_reason}")
            return self.transit("Replan", reason=f"K-turn impossible: {self.last_reason}")
        return self.discard()

    def make_plan(self, rear: Pose2D) -> ZonePlan | None:
        ctx = self.ctx
        graph = ctx.require_graph()
        route = ctx.route
        if route is None or self.uturn_index is None or not 0 < self.uturn_index < len(route.edges) - 1:
            return ZonePlan(False, "the U-turn has no lane before or after it on the route")
        before = graph.edges[route.edges[self.uturn_index - 1]]
        after = graph.edges[route.edges[self.uturn_index + 1]]
        return self.kturn(rear, before, after)


class DriveRecover(FreeSpaceManoeuvre):
    """No progress in a Drive state: free navigation to the first free pose ``recover_distance_m``
    further along the mission (paper §IV-B5), then normal driving again."""

    parent = Drive

    @reacts(EvProcess, targets=(("DriveStart", "recovered"), ("DriveStart", "recovery failed, retry lane"),
                                ("GlobalRecover", "recoveries failed")))
    def on_process(self, ev: EvProcess) -> Result:
        outcome = self.advance(TurnSignal.HAZARD)
        if outcome == "done":
            self.ctx.recover_failures = 0
            return self.transit("DriveStart", reason="recovered")
        if outcome == "failed":
            if self.count_failure():
                return self.transit("GlobalRecover", reason=f"drive recovery failed: {self.last_reason}")
            return self.transit("DriveStart", reason=f"drive recovery failed: {self.last_reason}")
        return self.discard()

    def make_plan(self, rear: Pose2D) -> ZonePlan | None:
        scene = self.ctx.require_scene()
        return self.navigate(rear, None, scene.ahead.polyline, self.ctx.params.recover_distance_m)


UTURN_HEADING_RAD = 2.3  # the route's first lane runs this far against the car's heading: a U-turn
UTURN_ROUTE_EDGES = 3  # an oncoming lane beside the car among the route's first edges: a U-turn onto it


class GetBackOnTrack(FreeSpaceManoeuvre):
    """Off the route (after a reroute, a missed lane change, a displacement): free navigation to the
    best reentry point on the next lane of the mission (paper §IV-C), then normal driving."""

    parent = Replan

    @reacts(EvProcess, targets=(("Drive", "back on track"), ("Reroute", "reentry failed, reroute"),
                                ("GlobalRecover", "recoveries failed")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        scene = ctx.require_scene()
        if self.follower is None and scene.progress.distance_m < 1.0 \
                and abs(scene.progress.heading_error_rad) < 0.3:
            return self.transit("Drive", reason="back on track")
        outcome = self.advance(TurnSignal.HAZARD)
        if outcome == "done":
            ctx.recover_failures = 0
            return self.transit("Drive", reason="back on track")
        if outcome == "failed":
            if self.count_failure():
                return self.transit("GlobalRecover", reason=f"no way back on track: {self.last_reason}")
            return self.transit("Reroute", reason=f"no way back on track: {self.last_reason}")
        return self.discard()

    def make_plan(self, rear: Pose2D) -> ZonePlan | None:
        ctx = self.ctx
        scene = ctx.require_scene()
        uturn = self.uturn_lanes()
        if uturn is not None:  # the new route starts on the oncoming lane beside the car: a U-turn
            return self.kturn(rear, *uturn)
        ahead = ctx.params.reentry_ahead_m * (1.0 + 0.5 * self.failed_plans)  # further out on every retry
        return self.navigate(rear, None, scene.ahead.polyline, ahead)

    def uturn_lanes(self) -> tuple[Edge, Edge] | None:
        """(the car's lane, the route's first lane) when that lane runs against the car right beside it.

        A reroute around a blockade typically starts on the oncoming lane: turning there is the
        K-turn planner's job (two lane strips), which free navigation over the whole road area does
        not find within its budget.
        """
        ctx = self.ctx
        graph = ctx.require_graph()
        route = ctx.route
        if route is None or not route.edges:
            return None
        first = graph.edges[route.edges[0]]
        matches = graph.nearest_edges(ctx.ego.pose, max_distance_m=2.0 * first.width_m)
        own = next((graph.edges[m.edge] for m in matches if m.heading_error_rad < 0.6
                    and graph.edges[m.edge].kind is EdgeKind.LANE), None)
        if own is None:
            return None
        # the start edge is picked by distance and heading: on a curve it can be the edge before the
        # one beside the car, so the route's first few edges count
        soon = route.edges[:UTURN_ROUTE_EDGES]
        beside = next((graph.edges[o] for o in own.oncoming if o in soon), None)
        if beside is not None:
            return own, beside
        on_first = next((m for m in matches if m.edge == first.index), None)
        if first.kind is not EdgeKind.LANE or on_first is None or on_first.heading_error_rad < UTURN_HEADING_RAD \
                or first.index == own.index:
            return None
        if on_first.distance_m > 0.5 * (own.width_m + first.width_m) + own.width_m:
            return None
        return own, first


class GlobalRecover(FreeSpaceManoeuvre):
    """Every specific recovery failed: free navigation to the next checkpoint ignoring traffic rules
    (only the outer road boundaries count; paper §IV-A), in legs of ``global_recover_leg_m``. At the
    checkpoint a new route is planned from there and normal driving resumes."""

    parent = Active

    def on_entry(self) -> None:
        super().on_entry()
        self.leg_goal: Pose2D | None = None
        self.target_checkpoint = self.ctx.next_checkpoint
        self.ctx.say(f"global recovery towards checkpoint {self.ctx.next_checkpoint + 1}")

    @reacts(EvProcess, targets=(("Drive", "checkpoint reached"), ("Goal", "last checkpoint reached"),
                                ("Replan", "global recovery timed out"), ("Replan", "no route from the checkpoint")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        p = ctx.params
        if self.in_state_s() > p.global_recovery_timeout_s:
            return self.transit("Replan", reason="global recovery timed out")
        if ctx.next_checkpoint > self.target_checkpoint:  # driven over it on the way (the scene saw it pass)
            return self.finish_checkpoint()
        goal = self.checkpoint_goal()
        if goal is None:
            return self.transit("Goal", reason="no checkpoint left")
        rear = rear_axle_pose(p, ctx.ego.pose)
        if self.reached(rear, goal) and self.standing():
            return self.finish_checkpoint()
        outcome = self.advance(TurnSignal.HAZARD)
        if outcome == "done":
            self.follower = None  # that leg is done: plan the next one (or finish next cycle)
        return self.discard()

    def checkpoint_goal(self) -> Pose2D | None:
        """Rear-axle goal pose at the next checkpoint: centred over a lane checkpoint, parked at a spot's."""
        ctx = self.ctx
        if ctx.mission is None or ctx.next_checkpoint >= len(ctx.mission.checkpoints):
            return None
        graph = ctx.require_graph()
        node = graph.nodes[graph.checkpoint_node[ctx.mission.checkpoints[ctx.next_checkpoint]]]
        heading = node.heading_rad
        if node.kind is NodeKind.SPOT:
            zone = graph.zones.get(node.waypoint_id[0])
            spot = zone.spots.get(node.waypoint_id[1]) if zone is not None else None
            if spot is not None:
                a = graph.nodes[spot[0]]
                heading = math.atan2(node.y_m - a.y_m, node.x_m - a.x_m)
            back = vehicle_params(ctx.params, ctx.ego).rear_axle_to_front_m
        else:
            back = ctx.params.free_space_ref_from_rear_axle_m
        return Pose2D(node.x_m - back * math.cos(heading), node.y_m - back * math.sin(heading), heading)

    def reached(self, rear: Pose2D, goal: Pose2D) -> bool:
        p = self.ctx.params
        return rear.distance_to(goal) <= p.checkpoint_reached_m \
            and abs(math.remainder(rear.yaw_rad - goal.yaw_rad, 2 * math.pi)) <= p.zone_goal_heading_tolerance_rad

    def make_plan(self, rear: Pose2D) -> ZonePlan | None:
        ctx = self.ctx
        goal = self.checkpoint_goal()
        assert goal is not None
        self.leg_goal = goal
        if rear.distance_to(goal) > ctx.params.global_recover_leg_m and ctx.scene is not None:
            leg = self.intermediate_goal(rear, ctx.scene.ahead.polyline)
            if leg is not None:
                self.leg_goal = leg
        plan = self.navigate(rear, self.leg_goal)
        if not plan.found and self.leg_goal is not goal:
            plan = self.navigate(rear, goal)
        return plan

    def intermediate_goal(self, rear: Pose2D, lane_xy_m: FloatArray) -> Pose2D | None:
        """A free pose on the route ahead, most of a leg away: long recoveries go in legs."""
        ctx = self.ctx
        leg = ctx.params.global_recover_leg_m
        area = road_area(ctx.require_graph(), [(rear.x_m, rear.y_m)], leg)
        nav = FreeNavigator(area, planner_params(ctx.params, ctx.ego))
        static, objects = self.obstacles()
        checker = nav.planner.checker_for(nav.obstacles(static, objects))
        return reentry_pose(np.asarray(lane_xy_m), rear, checker, min_ahead_m=0.6 * leg, max_ahead_m=0.9 * leg)

    def finish_checkpoint(self) -> Result:
        ctx = self.ctx
        assert ctx.mission is not None
        done = self.target_checkpoint + 1
        ctx.say(f"global recovery reached checkpoint {done}")
        ctx.recover_failures = 0
        if done >= len(ctx.mission.checkpoints):
            ctx.next_checkpoint = done
            return self.transit("Goal", reason="last checkpoint reached")
        if ctx.mission_planner is None:
            return self.transit("Replan", reason="no route from the checkpoint")
        try:
            route = ctx.mission_planner.plan(ctx.mission, ctx.ego.pose, first_checkpoint=done)
        except RouteError as exc:
            ctx.say(f"no route from the checkpoint: {exc}")
            return self.transit("Replan", reason="no route from the checkpoint")
        ctx.set_route(route, first_checkpoint=done)
        ctx.next_checkpoint = done
        return self.transit("Drive", reason=f"checkpoint {done} reached")
