"""The planner's shared data (what every state reaches as ``self.context``) and its motion helpers.

States decide; the helpers here turn a decision ("follow the lane, stop at the line, keep the
gap") into the cycle's :class:`Trajectory`, so that all states produce motion the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from annieway_gym.routing import MissionPlanner, Route
from annieway_gym.types import EgoState, Gear, Mission, Pose2D, Trajectory, TurnSignal, WorldSnapshot
from annieway_gym.world.road_graph import RoadGraph
from fsm_baseline.managers.blockade import BlockadeManager
from fsm_baseline.motion.paths import PathGeometry, path_curvature, path_geometry, profile_along
from fsm_baseline.motion.profile import ProfileLimits, SpeedPlan, curve_speed_limits
from fsm_baseline.params import PlannerParams
from fsm_baseline.scene.objects import ObjectOnRoute
from fsm_baseline.scene.route_tracker import EventKind, RouteTracker
from fsm_baseline.scene.scene import Scene


class PlannerInputError(ValueError):
    """Input the planner cannot work with (NaN pose, no map): sends the machine to Error."""


@dataclass
class PlannerContext:
    """Everything the states share. ``output`` is the trajectory the active states emit this cycle."""

    params: PlannerParams
    graph: RoadGraph | None = None
    mission: Mission | None = None
    mission_planner: MissionPlanner | None = None
    route: Route | None = None
    tracker: RouteTracker | None = None
    snapshot: WorldSnapshot | None = None
    scene: Scene | None = None
    time_s: float = 0.0
    next_checkpoint: int = 0  # mission position of the next checkpoint to visit
    checkpoint_offset: int = 0  # mission position of the route's first checkpoint
    output: Trajectory | None = None
    status: str = ""
    error_message: str | None = None
    blockades: BlockadeManager = field(init=False)
    handled_stops: set[int] = field(default_factory=set)  # route indices of stop lines already stopped at
    recover_failures: int = 0
    log: list[str] = field(default_factory=list)
    pause_pose: Pose2D | None = None
    scene_stale: bool = False
    extras: dict[str, object] = field(default_factory=dict)
    _curve_cache: dict[tuple[int, int, float, bool], tuple[np.ndarray, Route | None, np.ndarray]] = field(
        default_factory=dict, init=False, repr=False, compare=False)
    _limits: tuple[PlannerParams, ProfileLimits] | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p = self.params
        self.blockades = BlockadeManager(p.blockade_standstill_s, p.blockade_distance_m, p.stopped_speed_mps)

    # -- route -------------------------------------------------------------------------------
    def set_route(self, route: Route, first_checkpoint: int = 0) -> None:
        """Follow ``route`` (which starts at mission position ``first_checkpoint``) from now on."""
        graph = self.require_graph()
        self.route = route
        self.checkpoint_offset = first_checkpoint
        if self.tracker is None:
            self.tracker = RouteTracker(graph, route)
        else:
            self.tracker.rebase(route)
        self.handled_stops.clear()
        self.scene_stale = True  # the scene of this cycle describes the old route

    def update_checkpoint_progress(self) -> None:
        """The next mission checkpoint is the first one still ahead on the route."""
        if self.scene is None or self.route is None:
            return
        for e in self.scene.ahead.events:
            if e.kind is EventKind.CHECKPOINT and e.checkpoint_position is not None and e.distance_m > 0:
                self.next_checkpoint = self.checkpoint_offset + e.checkpoint_position
                return
        if not any(e.kind is EventKind.GOAL for e in self.scene.ahead.events):
            return  # the rest of the route lies beyond the horizon: unchanged
        self.next_checkpoint = self.checkpoint_offset + len(self.route.checkpoints)

    # -- convenience -------------------------------------------------------------------------
    def require_scene(self) -> Scene:
        if self.scene is None:
            raise PlannerInputError("no scene this cycle (no map, route or snapshot)")
        return self.scene

    def require_graph(self) -> RoadGraph:
        if self.graph is None:
            raise PlannerInputError("no road graph loaded")
        return self.graph

    @property
    def ego(self) -> EgoState:
        if self.snapshot is None:
            raise PlannerInputError("no world snapshot this cycle")
        return self.snapshot.ego

    def say(self, message: str) -> None:
        """Record a human-readable status line (the state machine's log)."""
        self.status = message
        self.log.append(f"{self.time_s:8.2f} {message}")
        if len(self.log) > 2000:
            del self.log[:1000]

    @property
    def limits(self) -> ProfileLimits:
        """The speed-profile limits of ``params``, kept while ``params`` is the same (frozen) object."""
        p = self.params
        kept = self._limits
        if kept is None or kept[0] is not p:
            kept = self._limits = (p, ProfileLimits(p.max_accel_mps2, p.comfort_decel_mps2, p.max_decel_mps2,
                                                    p.standstill_gap_m, p.time_gap_s, p.curve_lateral_accel_mps2))
        return kept[1]

    # -- motion ------------------------------------------------------------------------------
    def drive(self, speed_cap_mps: float | None = None, stop_at_m: float | None = None, follow_lead: bool = True,
              turn_signal: TurnSignal = TurnSignal.NONE, path: np.ndarray | None = None,
              path_station_m: float | None = None, lead: ObjectOnRoute | str | None = "scene") -> Trajectory:
        """Follow the route ahead (or ``path``): limit, curves, lead vehicle, optional stop point.

        ``stop_at_m`` is the distance from the ego's front bumper to the point it must stop at.
        ``lead`` is the vehicle to follow: the scene's lead on the route by default, or one found
        on ``path`` by the caller (None: nobody ahead).
        """
        scene = self.require_scene()
        p = self.params
        line = scene.ahead.polyline if path is None else path
        start = scene.ahead.ego_station_m if path_station_m is None else path_station_m
        target = scene.speed_limit_mps if speed_cap_mps is None else min(scene.speed_limit_mps, speed_cap_mps)
        goal = scene.next_event(EventKind.GOAL) if path is None else None
        if goal is not None:  # the front bumper must cross the last checkpoint: stop just beyond it
            beyond = goal.distance_m + p.goal_overrun_m
            stop_at_m = beyond if stop_at_m is None else min(stop_at_m, beyond)
        lead_gap = lead_speed = None
        leader = scene.lead if isinstance(lead, str) else lead
        if follow_lead and leader is not None and leader.gap_m < p.lead_search_distance_m:
            lead = leader
            lead_speed = max(lead.along_speed_mps, 0.0)
            if lead_speed < 0.5:  # a standing lead is a stop point: keep the standstill gap
                stop = max(lead.gap_m - p.standstill_gap_m, 0.0)
                stop_at_m = stop if stop_at_m is None else min(stop_at_m, stop)
            else:
                lead_gap = lead.gap_m
        if path is None:  # a static obstacle in the lane ahead is a stop point: never drive into it
            ahead = [o.gap_m for o in scene.obstacles if o.in_lane and o.gap_m >= -1.0]
            if ahead:
                stop = max(min(ahead) - p.standstill_gap_m, 0.0)
                stop_at_m = stop if stop_at_m is None else min(stop_at_m, stop)
        geometry = path_geometry(line) if len(line) > 1 else None
        line_end = float(geometry.stations[-1]) if geometry is not None else 0.0
        path_end = float(line_end - start - 0.5 * self.ego.length_m)
        curve_v = self._curve_speeds(scene, line, geometry, target, path is None)
        plan = SpeedPlan(target, stop_at_m, lead_gap, lead_speed or 0.0,
                         path_end_m=path_end if path_end < p.lead_search_distance_m else None)
        return profile_along(line, start, abs(self.ego.speed_mps), plan, self.limits, p.trajectory_horizon_s,
                             p.trajectory_dt_s, curve_v, self.time_s, Gear.DRIVE, turn_signal, geometry)

    def _curve_speeds(self, scene: Scene, line: np.ndarray, geometry: PathGeometry | None, target: float,
                      route_ahead: bool) -> np.ndarray:
        """The allowed speed at each vertex of ``line`` (curves, the cap, on the route ahead also the
        limits of the lanes ahead), braked back to earlier vertices.

        It depends only on the line, the cap and (on the route ahead) the route's speed limits, so
        it is kept per read-only line (the route-ahead polylines stay the same array while the car
        is on the same edges) and cap; a line that may change in place is computed afresh.
        """
        p = self.params
        key = (id(line), id(self.route), target, route_ahead)
        cached = self._curve_cache.get(key)
        if cached is not None and cached[0] is line and cached[1] is self.route:
            return cached[2]
        curvature = geometry.curvature if geometry is not None else path_curvature(line)
        stations = geometry.stations if geometry is not None else np.zeros(1)
        cap: float | np.ndarray = max(target, 0.1)
        if route_ahead:  # slow down before a lane with a lower limit, not on it
            cap = np.minimum(cap, self._limits_ahead(scene))
        curve_v = curve_speed_limits(curvature, stations, p.curve_lateral_accel_mps2, p.comfort_decel_mps2, cap)
        if not line.flags.writeable:
            if len(self._curve_cache) >= 16:
                self._curve_cache.clear()
            self._curve_cache[key] = (line, self.route, curve_v)
        return curve_v

    def _limits_ahead(self, scene: Scene) -> np.ndarray:
        """The speed limit (less the margin) at each vertex of the route-ahead polyline."""
        graph, route, p = self.require_graph(), self.route, self.params
        if route is None:
            return np.full(len(scene.ahead.polyline), scene.speed_limit_mps)
        owners = scene.ahead.vertex_route_index
        if not len(owners):
            return np.empty(0)
        first, last = int(owners.min()), int(owners.max())
        by_index = []  # the limit of each route edge first..last; the vertices pick theirs (no loop over vertices)
        for i in range(first, last + 1):
            edge = graph.edges[route.edges[i]]
            mps = edge.max_speed_mps if edge.max_speed_mps is not None else p.default_speed_mps
            by_index.append(max(mps - p.speed_limit_margin_mps, 0.5))
        return np.array(by_index, dtype=np.float64)[owners - first]

    def stop_now(self, decel_mps2: float | None = None, turn_signal: TurnSignal = TurnSignal.NONE) -> Trajectory:
        """Brake to a standstill straight ahead with a bounded deceleration (Pause, Error, Goal)."""
        return controlled_stop(self.ego, self.time_s, decel_mps2 or self.params.error_decel_mps2,
                               self.params.trajectory_dt_s, turn_signal)


def controlled_stop(ego: EgoState, time_s: float, decel_mps2: float, dt_s: float = 0.2,
                    turn_signal: TurnSignal = TurnSignal.NONE) -> Trajectory:
    """A trajectory that brakes from the current speed to zero along the current heading.

    It needs nothing but a finite pose; with a non-finite pose it holds still at the origin of
    the last finite values the caller can give (the controller then stops the car by itself).
    """
    pose = ego.pose
    if not pose.is_finite():
        return Trajectory.standstill(Pose2D(0.0, 0.0, 0.0), start_time_s=time_s if math.isfinite(time_s) else 0.0,
                                     turn_signal=TurnSignal.HAZARD)
    v0 = abs(ego.speed_mps) if math.isfinite(ego.speed_mps) else 0.0
    t_stop = v0 / decel_mps2
    n = max(math.ceil(t_stop / dt_s) + 2, 2)
    t = np.arange(n, dtype=np.float64) * dt_s
    v = np.maximum(v0 - decel_mps2 * t, 0.0)
    s = np.where(t < t_stop, v0 * t - 0.5 * decel_mps2 * t * t, v0 * t_stop - 0.5 * decel_mps2 * t_stop**2)
    direction = -1.0 if ego.gear is Gear.REVERSE else 1.0
    x = pose.x_m + direction * s * math.cos(pose.yaw_rad)
    y = pose.y_m + direction * s * math.sin(pose.yaw_rad)
    a = np.where(v > 0, -decel_mps2, 0.0)
    gear = Gear.REVERSE if ego.gear is Gear.REVERSE else Gear.DRIVE
    return Trajectory(t_s=t, x_m=x, y_m=y, yaw_rad=np.full(n, pose.yaw_rad), v_mps=v, a_mps2=a,
                      curvature_1pm=np.zeros(n), gear=gear, turn_signal=turn_signal,
                      start_time_s=time_s if math.isfinite(time_s) else 0.0)

