"""``Zone`` (paper Fig. 9, §IV-E): parking lots and obstacle fields, driven by the zone planner.

The state machine only controls the zone planner and watches its progress. ``Zone`` reads the
zone part of the route (the spots to park in, then the exit) into a list of targets and builds
the planner on the zone's perimeter joined with the route's connectors into and out of it and the
lane strips at their ends (so that a car still half on the entry lane can plan, and the exit goal
lies on the outbound lane however far the lane starts from the perimeter).

``ZoneApproach`` slows down and stops just inside the entry; ``ZoneEntering`` stops and gives the
planner the next checkpoint; ``ZoneParking`` / ``ZoneDriveToExit`` follow the planner's path until
the checkpoint is reached; ``ZoneParked`` stands 5 s in the spot, then gives the next checkpoint
(reversing out first); ``ZoneRecover`` skips a checkpoint the planner cannot reach. A path that
ends (or a segment the car stops beside) away from its goal is planned again from where the car
stands. The normal drive safety mechanisms are not active in a zone; the planner replans around
what it sees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely
from shapely.geometry import Point
from shapely.geometry.base import BaseGeometry

from annieway_gym.types import EgoState, Gear, Pose2D, StaticObstacle, TrackedObject, Trajectory
from annieway_gym.world.road_graph import EdgeKind, NodeKind, RoadGraph
from fsm_baseline.hsm.engine import Result, reacts
from fsm_baseline.hsm.events import EvProcess
from fsm_baseline.params import PlannerParams
from fsm_baseline.planning.costmap import PlanningInputError
from fsm_baseline.planning.params import VehicleParams, ZonePlannerParams
from fsm_baseline.planning.zone_map import ZoneMap, build_zone_map
from fsm_baseline.planning.zone_planner import PlannerStatus, ZoneGoal, ZoneGoalKind, ZonePlanner, ZoneProgress
from fsm_baseline.scene.route_tracker import EventKind
from fsm_baseline.states.free_space import (
    PathFollower,
    lane_strip,
    nearby_obstacles,
    planner_params,
    rear_axle_pose,
)
from fsm_baseline.states.top import Active, PlannerState

OBSTACLE_RADIUS_M = 80.0
MAX_OFF_PATH_REPLANS = 5  # plans from where the car stands after a path ended away from its goal
# weighted A* in zones: at weight 1 the search through a lot to a narrow exit 70-100 m away (NQE
# zones 43 and 44) runs out of its budget; at 1.5 every entry, spot and exit there plans in < 0.5 s
ZONE_SEARCH_WEIGHT = 1.5


def zone_planner_params(params: PlannerParams, ego: EgoState) -> ZonePlannerParams:
    """The zone planner's parameters for the ego in a zone (weighted search, zone speed)."""
    base = ZonePlannerParams()
    return planner_params(params, ego, replace(base, search=replace(base.search, heuristic_weight=ZONE_SEARCH_WEIGHT)))


@dataclass(frozen=True)
class ZoneTarget:
    """One checkpoint of the route inside the zone: a spot to park in, or the exit."""

    goal: ZoneGoal
    is_spot: bool
    label: str
    continue_index: int  # route edge the tracker goes on from once the target is done
    checkpoint_position: int | None  # route checkpoint position of a spot
    via: ZoneGoal | None = None  # first back out of the spot just left (DARPA: reverse out)


def _spot_pose(graph: RoadGraph, wp1: int, wp2: int, vehicle: VehicleParams) -> Pose2D:
    """Rear-axle pose parked by the DARPA rule: forward in, front bumper at the spot's checkpoint."""
    a, b = graph.nodes[wp1], graph.nodes[wp2]
    heading = math.atan2(b.y_m - a.y_m, b.x_m - a.x_m)
    back = vehicle.rear_axle_to_front_m
    return Pose2D(b.x_m - back * math.cos(heading), b.y_m - back * math.sin(heading), heading)


def _backed_out_pose(graph: RoadGraph, wp1: int, wp2: int, vehicle: VehicleParams, clear_m: float) -> Pose2D:
    """Rear-axle pose reversed straight out of a spot: the front bumper ``clear_m`` outside its entry."""
    a, b = graph.nodes[wp1], graph.nodes[wp2]
    heading = math.atan2(b.y_m - a.y_m, b.x_m - a.x_m)
    back = vehicle.rear_axle_to_front_m + clear_m
    return Pose2D(a.x_m - back * math.cos(heading), a.y_m - back * math.sin(heading), heading)


def _exit_pose(graph: RoadGraph, lane_edge: int, clearance_m: float) -> Pose2D:
    """Rear-axle goal on the outbound lane, ``clearance_m`` along it, heading along it."""
    line = graph.edges[lane_edge].polyline
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    at = min(clearance_m, float(s[-1]) * 0.8)
    x, y = float(np.interp(at, s, line[:, 0])), float(np.interp(at, s, line[:, 1]))
    x2, y2 = float(np.interp(at + 0.5, s, line[:, 0])), float(np.interp(at + 0.5, s, line[:, 1]))
    if at + 0.5 > s[-1]:
        x2, y2 = float(line[-1, 0]) + (float(line[-1, 0]) - x), float(line[-1, 1]) + (float(line[-1, 1]) - y)
    return Pose2D(x, y, math.atan2(y2 - y, x2 - x))


def _connector_width(edge_width_m: float) -> float:
    """The width a perimeter connector is given (RNDF zone links carry no real lane width)."""
    return min(max(edge_width_m, 4.0), 6.0)


@dataclass(frozen=True)
class ZoneProblem:
    """A zone as the states drive it: the targets along the route and the area the planner may use."""

    zone_id: int
    zone_map: ZoneMap
    targets: tuple[ZoneTarget, ...]
    drivable: BaseGeometry


def zone_problem(graph: RoadGraph, route_edges: Sequence[int], enter_index: int,
                 checkpoint_edge_index: Sequence[int], params: PlannerParams, vehicle: VehicleParams) -> ZoneProblem:
    """Read the zone part of a route (from ``enter_index``) into targets and build the drivable area.

    The area is the perimeter, the route's connectors into and out of it in full (in the NQE RNDF
    a perimeter point and its lane waypoint are some 22 m apart), and the lanes within
    ``zone_port_reach_m`` of either end of those connectors, so that the exit goal on the
    outbound lane lies inside it whatever the connector's length.
    """
    zone_id = graph.nodes[graph.edges[route_edges[enter_index]].dst].waypoint_id[0]
    zone_map = build_zone_map(graph.rndf, zone_id)
    cp_pos = {idx: k for k, idx in enumerate(checkpoint_edge_index)}
    targets: list[ZoneTarget] = []
    ports: list[tuple[float, float]] = []
    connectors: list[int] = []
    reverse_next = False
    left_spot: tuple[int, int] | None = None
    for i in range(enter_index, len(route_edges)):
        edge = graph.edges[route_edges[i]]
        src, dst = graph.nodes[edge.src], graph.nodes[edge.dst]
        if i == enter_index:
            ports.append(dst.xy)
            if src.kind is NodeKind.LANE and dst.kind is not NodeKind.LANE:
                connectors.append(route_edges[i])
                ports.append(src.xy)
        via = None
        if reverse_next and left_spot is not None:
            via = ZoneGoal(ZoneGoalKind.POSE, _backed_out_pose(graph, *left_spot, vehicle, 1.0), final_direction=-1,
                           start_direction=-1, label="reverse out")
        if edge.kind is EdgeKind.SPOT and dst.kind is NodeKind.SPOT and dst.waypoint_id[2] == 2:
            goal = ZoneGoal(ZoneGoalKind.SPOT, _spot_pose(graph, edge.src, edge.dst, vehicle), final_direction=1,
                            start_direction=-1 if reverse_next else None, label=dst.name)
            targets.append(ZoneTarget(goal, True, dst.name, i + 1, cp_pos.get(i), via))
            reverse_next = False
        elif edge.kind is EdgeKind.SPOT:
            reverse_next = True  # leaving a spot: in reverse (DARPA: forward in, reverse out)
            left_spot = (edge.dst, edge.src)
        elif src.kind is not NodeKind.LANE and dst.kind is NodeKind.LANE:
            connectors.append(route_edges[i])
            ports.extend((src.xy, dst.xy))
            lane_edge = next(iter(route_edges[i + 1: i + 2]), None)
            if lane_edge is None:
                lane_edge = next((e for e in graph.out_edges[edge.dst] if graph.edges[e].kind is EdgeKind.LANE),
                                 None)
            pose = _exit_pose(graph, lane_edge, params.zone_exit_clearance_m) if lane_edge is not None \
                else Pose2D(dst.x_m, dst.y_m, dst.heading_rad)
            ports.append((pose.x_m, pose.y_m))
            kind = ZoneGoalKind.LEAVE_SPOT if reverse_next else ZoneGoalKind.EXIT
            goal = ZoneGoal(kind, pose, final_direction=1, start_direction=-1 if reverse_next else None,
                            label=f"exit {src.name}")
            targets.append(ZoneTarget(goal, False, f"exit {src.name}", i + 1, None, via))
            break
    # round caps close the slivers where a connector meets the perimeter or its lane at an angle
    strips: list[BaseGeometry] = [lane_strip(graph.edges[e].polyline, _connector_width(graph.edges[e].width_m),
                                             round_caps=True) for e in connectors]
    near = [Point(p).buffer(params.zone_port_reach_m) for p in ports]
    for e in graph.edges:
        if e.kind not in (EdgeKind.LANE, EdgeKind.ZONE) or len(e.polyline) < 2:
            continue
        if graph.nodes[e.src].kind is not NodeKind.LANE and graph.nodes[e.dst].kind is not NodeKind.LANE:
            continue  # inside the zone: the perimeter covers it
        strip = lane_strip(e.polyline, e.width_m if e.kind is EdgeKind.LANE else _connector_width(e.width_m),
                           round_caps=True)
        strips.extend(strip.intersection(disc) for disc in near if strip.intersects(disc))
    drivable = shapely.union_all([zone_map.perimeter, *strips]).buffer(1e-3).buffer(-1e-3)
    return ZoneProblem(zone_id, zone_map, tuple(targets), drivable)


class Zone(PlannerState):
    """Builds the zone problem and the targets; children drive them."""

    parent = Active
    initial = "ZoneApproach"

    def on_entry(self) -> None:
        super().on_entry()
        ctx = self.ctx
        self.targets: list[ZoneTarget] = []
        self.target_index = 0
        self.planner: ZonePlanner | None = None
        self.params: ZonePlannerParams | None = None
        self.zone_map: ZoneMap | None = None
        self.enter_index: int | None = None
        self.problem = ""
        self.follower: PathFollower | None = None
        self.previous_skipped = False
        self.active_goal: ZoneGoal | None = None
        self.on_via = False
        self.via_done = False
        self.reached: list[tuple[str, float, float]] = []  # (label, position error m, heading error rad)
        self.window_back = ctx.tracker.window_back if ctx.tracker is not None else 2
        if ctx.tracker is not None:
            ctx.tracker.window_back = 0  # zone edges are abstract lines: never locate backwards in a zone
        try:
            self._build()
        except (PlanningInputError, KeyError, ValueError) as exc:
            self.problem = f"zone problem cannot be built: {exc}"
            ctx.say(self.problem)

    def on_exit(self) -> None:
        if self.ctx.tracker is not None:
            self.ctx.tracker.window_back = self.window_back

    def _build(self) -> None:
        ctx = self.ctx
        graph = ctx.require_graph()
        scene = ctx.require_scene()
        route = ctx.route
        zone_ev = scene.next_event(EventKind.ZONE)
        if route is None:
            raise ValueError("no route")
        # already inside (no zone entry ahead): start from the edge the car is on
        self.enter_index = zone_ev.route_index if zone_ev is not None else scene.progress.route_index
        self.params = zone_planner_params(ctx.params, ctx.ego)
        problem = zone_problem(graph, route.edges, self.enter_index, route.checkpoint_edge_index, ctx.params,
                               self.params.vehicle)
        self.zone_map = problem.zone_map
        self.targets = list(problem.targets)
        self.planner = ZonePlanner(problem.drivable, problem.zone_map.obstacles, self.params)
        ctx.say(f"zone {problem.zone_id}: targets {[t.label for t in self.targets]}")

    # -- helpers for the children ----------------------------------------------------------------
    @property
    def target(self) -> ZoneTarget | None:
        return self.targets[self.target_index] if self.target_index < len(self.targets) else None

    def obstacles(self) -> list[StaticObstacle | TrackedObject]:
        snap = self.ctx.snapshot
        if snap is None:
            return []
        return nearby_obstacles(snap.static_obstacles, snap.objects, snap.ego.pose, OBSTACLE_RADIUS_M)

    def rear(self) -> Pose2D:
        return rear_axle_pose(self.ctx.params, self.ctx.ego.pose)

    def start_target(self) -> ZoneProgress | None:
        """Give the planner the current target (the paper's "coordinates and direction of the next checkpoint")."""
        target = self.target
        if target is None or self.planner is None:
            return None
        goal = target.goal
        self.on_via = target.via is not None and not self.via_done and not self.previous_skipped
        if self.on_via:
            assert target.via is not None
            goal = target.via
        elif (self.previous_skipped or self.via_done) and goal.start_direction is not None:
            goal = replace(goal, start_direction=None)  # backed out already, or the skipped spot never entered
        progress = self.planner.set_goal(self.rear(), goal, self.ctx.time_s, self.obstacles())
        if self.on_via and progress.status is PlannerStatus.NO_PATH:  # no room to back straight out
            self.via_done = True
            return self.start_target()
        self.active_goal = goal
        self.follower = self._follower(progress)
        self.ctx.say(f"zone: goal {goal.label or target.label}: {progress.status.value} ({progress.reason})")
        return progress

    def _follower(self, progress: ZoneProgress) -> PathFollower | None:
        if progress.plan is None or not progress.plan.found or self.params is None:
            return None
        p = self.ctx.params
        return PathFollower(progress.plan, self.params.speed, p.free_space_ref_from_rear_axle_m,
                            p.free_space_segment_end_m)

    def target_done(self, skipped: bool) -> None:
        """The current target is reached (or skipped): the tracker goes on after it."""
        target = self.target
        if target is None:
            return
        if self.ctx.tracker is not None:
            self.ctx.tracker.continue_from(target.continue_index)
        if target.checkpoint_position is not None:  # the checkpoint is done: the next one is the one after it
            self.ctx.next_checkpoint = self.ctx.checkpoint_offset + target.checkpoint_position + 1
        self.target_index += 1
        self.previous_skipped = skipped
        self.via_done = False
        self.on_via = False
        self.follower = None

    def record_reached(self) -> tuple[float, float]:
        target = self.target
        assert target is not None
        rear = self.rear()
        err = rear.distance_to(target.goal.pose)
        yaw = abs(math.remainder(rear.yaw_rad - target.goal.pose.yaw_rad, 2 * math.pi))
        self.reached.append((target.label, err, yaw))
        self.ctx.extras["zone_reached"] = list(self.reached)
        return err, yaw

    def hold(self, gear: Gear = Gear.DRIVE) -> Trajectory:
        ego = self.ctx.ego
        if abs(ego.speed_mps) > self.ctx.params.stopped_speed_mps:
            return self.ctx.stop_now(self.ctx.params.comfort_decel_mps2)
        return Trajectory.standstill(ego.pose, gear=ego.gear if ego.gear in (Gear.DRIVE, Gear.REVERSE) else gear,
                                     start_time_s=self.ctx.time_s)


class ZoneApproach(PlannerState):
    """Slow to the zone approach speed and stop just inside the perimeter entry."""

    parent = Zone

    @reacts(EvProcess, targets=(("ZoneEntering", "zone reached"), ("ZoneRecover", "zone problem cannot be built")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        p = ctx.params
        zone = self.outer(Zone)
        if zone.planner is None:
            return self.transit("ZoneRecover", reason=zone.problem or "no zone planner")
        scene = ctx.require_scene()
        zone_ev = scene.next_event(EventKind.ZONE, after_m=-30.0)
        if zone_ev is None or zone_ev.route_index != zone.enter_index:
            return self.transit("ZoneEntering", reason="zone reached")
        graph = ctx.require_graph()
        assert ctx.route is not None
        entry_len = graph.edges[ctx.route.edges[zone_ev.route_index]].length_m
        stop_at = zone_ev.distance_m + entry_len + p.zone_entry_inset_m
        ctx.output = ctx.drive(speed_cap_mps=p.zone_approach_speed_mps, stop_at_m=max(stop_at, 0.0))
        if stop_at <= 1.0 and abs(ctx.ego.speed_mps) < p.stopped_speed_mps:
            return self.transit("ZoneEntering", reason="zone reached")
        return self.discard()


class _GivesNextCheckpoint(PlannerState):
    """Shared by ZoneEntering and ZoneParked: stand, then hand the planner the next checkpoint."""

    def on_entry(self) -> None:
        super().on_entry()
        self.given = False
        self.last_try_s = -math.inf

    def give_next(self) -> Result:
        ctx = self.ctx
        p = ctx.params
        zone = self.outer(Zone)
        target = zone.target
        if target is None:
            return self.transit("Goal", reason="no zone checkpoint left") if self._route_ends() \
                else self.transit("Drive", reason="zone done")
        if ctx.time_s - self.last_try_s < p.free_space_retry_s:
            ctx.output = zone.hold()
            return self.discard()
        self.last_try_s = ctx.time_s
        progress = zone.start_target()
        ctx.output = zone.hold()
        if progress is not None and progress.status in (PlannerStatus.FOLLOWING, PlannerStatus.REPLANNED):
            if target.is_spot:
                return self.transit("ZoneParking", reason=f"park in {target.label}")
            return self.transit("ZoneDriveToExit", reason=f"drive to {target.label}")
        if self.in_state_s() > p.zone_progress_timeout_s:
            return self.transit("ZoneRecover", reason=f"no path to {target.label}")
        return self.discard()

    def _route_ends(self) -> bool:
        scene = self.ctx.scene
        return scene is not None and scene.next_event(EventKind.GOAL) is not None


class ZoneEntering(_GivesNextCheckpoint):
    """Stop inside the entry and give the planner the next checkpoint (a spot or the exit)."""

    parent = Zone

    @reacts(EvProcess, targets=(("ZoneParking", "next checkpoint is a spot"),
                                ("ZoneDriveToExit", "next checkpoint is the exit"),
                                ("ZoneRecover", "no path within the zone timeout"),
                                ("Drive", "no zone checkpoint left"), ("Goal", "mission ends in the zone")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        if abs(ctx.ego.speed_mps) > ctx.params.stopped_speed_mps:
            ctx.output = ctx.stop_now(ctx.params.comfort_decel_mps2)
            return self.discard()
        return self.give_next()


class _FollowsZonePlanner(PlannerState):
    """Shared by ZoneParking and ZoneDriveToExit: follow the planner, watch its progress."""

    def on_entry(self) -> None:
        super().on_entry()
        self.best_distance_m = math.inf
        self.last_progress_s = self.ctx.time_s
        self.off_path_replans = 0

    def follow(self) -> str:
        """One cycle; returns ``"reached"``, ``"stuck"`` or ``"driving"``."""
        ctx = self.ctx
        p = ctx.params
        zone = self.outer(Zone)
        target = zone.target
        if target is None or zone.planner is None:
            return "stuck"
        rear = zone.rear()
        progress = zone.planner.update(rear, ctx.time_s, zone.obstacles(), ctx.ego.gear)
        if progress.status is PlannerStatus.REPLANNED or (
                progress.plan is not None and zone.follower is not None and progress.plan is not zone.follower.plan):
            zone.follower = zone._follower(progress)
            ctx.say(f"zone: replanned ({progress.reason})")
        follower = zone.follower
        ctx.output = follower.step(ctx.ego, rear, ctx.time_s) if follower is not None else zone.hold()
        standing = abs(ctx.ego.speed_mps) < p.stopped_speed_mps
        goal = (zone.active_goal or target.goal).pose
        yaw_err = abs(math.remainder(rear.yaw_rad - goal.yaw_rad, 2 * math.pi))
        close = rear.distance_to(goal) <= p.checkpoint_reached_m and yaw_err <= p.zone_goal_heading_tolerance_rad
        if standing and (progress.status is PlannerStatus.REACHED
                         or (close and (follower is None or follower.finished))):
            if zone.on_via:  # backed out of the spot: now on to the checkpoint itself
                zone.via_done = True
                zone.start_target()
                self.best_distance_m = math.inf
                return "driving"
            return "reached"
        if follower is not None and standing and ((follower.finished and not close) or follower.off_end):
            # the path ended away from the goal, or the car stands off the end of a segment (it
            # could not track the path closely enough): plan again from here
            self.off_path_replans += 1
            if self.off_path_replans > MAX_OFF_PATH_REPLANS:
                ctx.say(f"zone: stuck on {target.label} (still off the path after {MAX_OFF_PATH_REPLANS} replans)")
                return "stuck"
            gap = rear.distance_to(follower.end_pose) if follower.finished and follower.end_pose is not None else 0.0
            ctx.say(f"zone: off the path ({'finished' if follower.finished else 'off a segment end'}"
                    f"{f', {gap:.1f} m from its end' if gap else ''}), planning again")
            zone.follower = None
            zone.start_target()
            return "driving"
        if progress.distance_to_goal_m < self.best_distance_m - p.recovery_progress_m \
                or (follower is not None and not follower.finished and abs(ctx.ego.speed_mps) > 0.2):
            self.best_distance_m = min(self.best_distance_m, progress.distance_to_goal_m)
            self.last_progress_s = ctx.time_s
        if progress.status is PlannerStatus.STUCK or ctx.time_s - self.last_progress_s > p.zone_progress_timeout_s:
            ctx.say(f"zone: stuck on {target.label} ({progress.reason})")
            return "stuck"
        return "driving"


class ZoneParking(_FollowsZonePlanner):
    """Drive into the spot, forward, until the front bumper is at its checkpoint."""

    parent = Zone

    @reacts(EvProcess, targets=(("ZoneParked", "spot checkpoint reached"), ("ZoneRecover", "planner stuck")))
    def on_process(self, ev: EvProcess) -> Result:
        zone = self.outer(Zone)
        outcome = self.follow()
        if outcome == "reached":
            err, yaw = zone.record_reached()
            return self.transit("ZoneParked", reason=f"parked ({err:.2f} m, {math.degrees(yaw):.1f} deg)")
        if outcome == "stuck":
            return self.transit("ZoneRecover", reason="zone planner stuck")
        return self.discard()


class ZoneParked(_GivesNextCheckpoint):
    """Stand in the spot for ``zone_parked_s``; then, as in ZoneEntering, give the next checkpoint."""

    parent = Zone

    def on_entry(self) -> None:
        super().on_entry()
        self.outer(Zone).target_done(skipped=False)

    @reacts(EvProcess, targets=(("ZoneParking", "next checkpoint is a spot"),
                                ("ZoneDriveToExit", "next checkpoint is the exit"),
                                ("ZoneRecover", "no path within the zone timeout"),
                                ("Drive", "no zone checkpoint left"), ("Goal", "mission ends in the spot")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        zone = self.outer(Zone)
        if self.in_state_s() < ctx.params.zone_parked_s:
            ctx.output = zone.hold()
            return self.discard()
        return self.give_next()


class ZoneDriveToExit(_FollowsZonePlanner):
    """Drive to the zone exit and onto the outbound lane; then normal driving."""

    parent = Zone

    @reacts(EvProcess, targets=(("Drive", "zone exit reached"), ("ZoneRecover", "planner stuck")))
    def on_process(self, ev: EvProcess) -> Result:
        zone = self.outer(Zone)
        outcome = self.follow()
        if outcome == "reached":
            zone.record_reached()
            zone.target_done(skipped=False)
            return self.transit("Drive", reason="zone exit reached")
        if outcome == "stuck":
            return self.transit("ZoneRecover", reason="zone planner stuck")
        return self.discard()


class ZoneRecover(PlannerState):
    """The planner stays stuck: skip the checkpoint (paper §IV-E) and go on with the next one.

    The exit cannot be skipped: then (or when the zone problem cannot be built) only the global
    recovery is left.
    """

    parent = Zone

    @reacts(EvProcess, targets=(("ZoneEntering", "checkpoint skipped"), ("GlobalRecover", "exit unreachable")))
    def on_process(self, ev: EvProcess) -> Result:
        ctx = self.ctx
        zone = self.outer(Zone)
        target = zone.target
        ctx.output = zone.hold()
        if abs(ctx.ego.speed_mps) > ctx.params.stopped_speed_mps:
            return self.discard()
        ctx.recover_failures += 1
        if target is None or not target.is_spot or zone.planner is None:
            return self.transit("GlobalRecover", reason="zone exit unreachable")
        skipped = ctx.extras.setdefault("skipped_checkpoints", [])
        if isinstance(skipped, list):
            skipped.append(target.label)
        ctx.say(f"zone: skipping checkpoint {target.label}")
        zone.target_done(skipped=True)
        return self.transit("ZoneEntering", reason=f"skipped {target.label}")


__all__ = ["Zone", "ZoneApproach", "ZoneDriveToExit", "ZoneEntering", "ZoneParked", "ZoneParking", "ZoneRecover"]
