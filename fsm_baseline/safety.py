"""The low-level collision check stage of the planner cycle (paper Fig. 2).

Every trajectory the states emit is checked against the predicted motion of the objects around
the ego (:class:`fsm_baseline.planning.collision_check.LowLevelCollisionCheck`): along their lane
where the road graph knows it, else along their last heading. When a collision is probable within
the horizon, the cycle emits the check's alternative (a small lateral shift within the lane, or a
stop short of the conflict) instead. Zone and recovery manoeuvres already plan around obstacles
in free space and are left as they are; so is a stop.

Most objects near the ego cannot touch it within the horizon. An object too far from the
trajectory to reach it by any path is dropped before its lane is looked up; for the others, only
the (time, object) pairs whose footprints' covering discs come close go through the check's
rectangle test (:class:`TrajectoryOverlaps`), so the decision is the one the full test gives.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import Pose2D, TrackedObject, Trajectory, WorldSnapshot
from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline import safety_kernels as kernels
from fsm_baseline.context import PlannerContext, controlled_stop
from fsm_baseline.managers.traffic import predicted_path
from fsm_baseline.planning.collision_check import LowLevelCollisionCheck, shifted
from fsm_baseline.planning.params import LowLevelCheckParams, VehicleParams

FREE_SPACE_STATES = frozenset({"Zone", "DriveKTurn", "DriveRecover", "GetBackOnTrack", "GlobalRecover", "Goal",
                               "Pause", "Error"})
# free-space manoeuvres leave the lane by design (a K-turn crosses the road, a recovery goes round an
# obstacle, a zone path passes parked cars closely): their paths are planned around what stands, so the
# check looks only at moving objects there, and its only alternative is the stop (no lane to shift in)
STOP_ONLY_STATES = frozenset({"Zone", "DriveKTurn", "DriveRecover", "GetBackOnTrack", "GlobalRecover"})
MOVING_MPS = 0.5  # in the stop-only states an object slower than this is treated as standing


STOP_LINE_RADIUS_M = 2.5
LANE_REUSE_M = 0.5  # an object this close to its last predicted lane path is still on it
LANE_REUSE_AHEAD_M = 30.0  # predict this much further than needed, so the path lasts a few cycles
MAX_TRACKED_LANES = 64
CUT_PATH_RENEW_M = STOP_LINE_RADIUS_M  # a path cut at a stop line is searched anew this close to its end
BOUND_EPS_M = 1e-6  # float slack on the circle bound (box corners are computed with cos/sin)


def _until_stop_line(path: FloatArray, stops: FloatArray, stations_m: FloatArray | None = None) -> FloatArray:
    """A vehicle's predicted lane path ends at the first stop line more than a metre ahead of it.

    ``stations_m`` may give the path's :func:`cumulative_length` when known
    (:func:`fsm_baseline.safety_kernels.stop_line_cut`).
    """
    if not len(stops) or len(path) < 2:
        return path
    station = cumulative_length(path) if stations_m is None else stations_m
    keep = kernels.stop_line_cut(_f64(path), _f64(station), _f64(stops), STOP_LINE_RADIUS_M)
    return path[:keep] if keep < len(path) else path


@dataclass(frozen=True, slots=True)
class LanePath:
    """A predicted lane path (at least two vertices) with its tables made once
    (:func:`fsm_baseline.safety_kernels.lane_tables`).

    ``table`` holds in its rows the vertices' stations, x, y and the slopes of x and y by station
    towards the next vertex: what ``np.interp`` computes on every call, once per path;
    ``seg_table`` the segments' starts, vectors, squared lengths (at least 1e-12) and stations.
    """

    path: FloatArray
    stations: FloatArray
    table: FloatArray
    seg_table: FloatArray
    n_seg: int
    length_m: float
    signed_zero: bool  # a coordinate is -0.0: interpolate with np.interp itself (LaneTables)

    @classmethod
    def of(cls, path: FloatArray, stations_m: FloatArray | None = None) -> LanePath:
        """``stations_m``: the path's :func:`cumulative_length`, when known."""
        path = np.ascontiguousarray(path, dtype=np.float64)
        stations = cumulative_length(path) if stations_m is None else np.ascontiguousarray(stations_m,
                                                                                            dtype=np.float64)
        table, seg_table, signed_zero = kernels.lane_tables(path, stations)
        return cls(path, stations, table, seg_table, len(path) - 1, float(stations[-1]), signed_zero)

    def project(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        """(distance, station, heading) of the closest point: the arithmetic of
        :func:`annieway_gym.world.geometry.project_on_polyline`, the same floats
        (:func:`fsm_baseline.safety_kernels.project_lanes`)."""
        return kernels.project_lane(self.seg_table, 0, self.n_seg, x_m, y_m)

    def locate(self, x_m: float, y_m: float) -> float:
        """Arc length of the closest point (the first of equally near segments)."""
        if len(self.stations) and x_m == self.path[0, 0] and y_m == self.path[0, 1]:
            return 0.0  # on the first vertex: distance 0 there, the first segment's start
        return self.project(x_m, y_m)[1]


_last_segments: list[tuple[tuple[LanePath, ...], tuple[FloatArray, np.ndarray, np.ndarray]]] = []


def _segments_end_to_end(lanes: Sequence[LanePath]) -> tuple[FloatArray, np.ndarray, np.ndarray]:
    """The lanes' segment tables end to end and each lane's first and end column; those of the last
    call again when its lanes are the same objects (the cached lane paths last many cycles, and a
    :class:`LanePath` never changes)."""
    if _last_segments and len(_last_segments[0][0]) == len(lanes) and \
            all(a is b for a, b in zip(_last_segments[0][0], lanes, strict=True)):
        return _last_segments[0][1]
    counts = np.array([lane.n_seg for lane in lanes], dtype=np.int64)
    hi = np.cumsum(counts)
    out = (np.concatenate([lane.seg_table for lane in lanes], axis=1), hi - counts, hi)
    _last_segments[:] = [(tuple(lanes), out)]
    return out


def project_many(lanes: Sequence[LanePath], points: Sequence[tuple[float, float]]) -> list[tuple[float, float, float]]:
    """``lanes[k].project(*points[k])`` for every k, in one compiled call
    (:func:`fsm_baseline.safety_kernels.project_lanes`): the same floats."""
    if not lanes:
        return []
    if len(lanes) == 1:
        return [lanes[0].project(*points[0])]
    table, lo, hi = _segments_end_to_end(lanes)
    xy = np.array(points, dtype=np.float64)
    out = kernels.project_lanes(table, lo, hi, xy[:, 0].copy(), xy[:, 1].copy())
    return list(zip(*out.tolist(), strict=True))


class LaneTables:
    """Several lane paths' interpolation tables end to end (rows ``lo[n]:hi[n]`` for lane ``n``), for
    :func:`fsm_baseline.safety_kernels.predict`; kept while the lanes are the same objects.

    The kernel's ``slope * (s - station) + value`` is ``np.interp``'s arithmetic, the same float
    except where ``np.interp`` keeps the sign of a zero coordinate (a path through -0.0, ``exact``
    False): there :meth:`at` interpolates with ``np.interp`` itself.
    """

    def __init__(self, lanes: Sequence[LanePath]) -> None:
        self.lanes = tuple(lanes)
        self.exact = not any(lane.signed_zero for lane in lanes)
        counts = np.array([lane.n_seg + 1 for lane in lanes], dtype=np.int64)
        self.hi = np.cumsum(counts)
        self.lo = self.hi - counts
        self.table = lanes[0].table if len(lanes) == 1 else np.concatenate([lane.table for lane in lanes], axis=1)

    def same_lanes(self, lanes: Sequence[LanePath]) -> bool:
        return len(lanes) == len(self.lanes) and all(a is b for a, b in zip(lanes, self.lanes, strict=True))

    def at(self, lane: np.ndarray, station_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(x, y) at ``station_m`` (T, L) on the lanes ``lane`` (L,): ``np.interp`` per lane and coordinate."""
        x, y = np.empty(np.shape(station_m)), np.empty(np.shape(station_m))
        for c, k in enumerate(lane.tolist()):
            path, st = self.lanes[k].path, self.lanes[k].stations
            x[:, c] = np.interp(station_m[:, c], st, path[:, 0])
            y[:, c] = np.interp(station_m[:, c], st, path[:, 1])
        return x, y


def object_states(objects: Sequence[TrackedObject], lanes: Mapping[int, LanePath | FloatArray] | None = None,
                  stations_m: Mapping[int, float] | None = None) -> tuple[FloatArray, list[LanePath]]:
    """The objects' state table (rows ``safety_kernels.ST_*``) and the lane paths its lane rows index.

    A lane given as an array becomes a :class:`LanePath` (none under two vertices); an object's
    station on it is ``stations_m``'s, else located.
    """
    rows: list[float] = []
    paths: list[LanePath] = []
    for o in objects:
        lane = None if lanes is None else lanes.get(o.object_id)
        if lane is not None and not isinstance(lane, LanePath):
            lane = LanePath.of(lane) if len(lane) >= 2 else None
        k, s0 = -1.0, 0.0
        if lane is not None:
            k = float(len(paths))
            paths.append(lane)
            known = None if stations_m is None else stations_m.get(o.object_id)
            s0 = lane.locate(o.pose.x_m, o.pose.y_m) if known is None else known
        rows += (o.speed_mps, o.pose.x_m, o.pose.y_m, o.pose.yaw_rad, o.accel_mps2, k, s0, o.length_m, o.width_m)
    return np.array(rows, dtype=np.float64).reshape(-1, kernels.N_STATE).T.copy(), paths


class ObjectPrediction:
    """The predicted centres (``x``, ``y``, both (T, M)) of objects at every time, headings on demand.

    The motion model of :func:`fsm_baseline.planning.collision_check.predict_objects`: the
    distance travelled is ``v t`` (``max(0, v t + a t^2 / 2)`` when braking), along the lane from
    the object's projection on it, clamped to the lane's ends, heading towards the lane point
    half a metre further on; without a lane straight along the heading. Equal to it up to
    rounding (linear interpolation by arc length instead of the geometry library's), with per
    element the arithmetic of a per-object ``np.interp`` loop (:func:`fsm_baseline.safety_kernels.predict`).
    ``stations_m`` may give an object's station on its lane (:meth:`LanePath.locate`) when known.
    """

    def __init__(self, objects: Sequence[TrackedObject], times_s: FloatArray,
                 lanes: Mapping[int, LanePath | FloatArray] | None = None,
                 stations_m: Mapping[int, float] | None = None, tables: LaneTables | None = None) -> None:
        """``tables``: the :class:`LaneTables` of an earlier prediction, used again if its lanes are these."""
        self.state, paths = object_states(objects, lanes, stations_m)
        self.tables = tables
        if paths and (tables is None or not tables.same_lanes(paths)):
            self.tables = LaneTables(paths)
        self.exact = not paths or self._tables().exact
        t = np.ascontiguousarray(times_s, dtype=np.float64)
        table, lo, hi = (self._tables().table, self._tables().lo, self._tables().hi) if paths else \
            (_NO_TABLE, _NO_ROWS, _NO_ROWS)
        self.block = kernels.predict(t, self.state, table, lo, hi)
        self._yaw: FloatArray | None = None
        if not self.exact:
            # a lane coordinate of -0.0 (see :class:`LaneTables`): np.interp keeps its sign, the tables not
            state = self.state
            cols = np.flatnonzero(state[kernels.ST_LANE] >= 0)
            length = np.array([lane.length_m for lane in paths])
            dist = state[kernels.ST_SPEED, cols] * t[:, None]
            accel = state[kernels.ST_ACCEL, cols]
            if (accel < 0).any():
                dist = np.where(accel < 0, np.maximum(0.0, state[kernels.ST_SPEED, cols] * t[:, None]
                                                      + 0.5 * accel * t[:, None] * t[:, None]), dist)
            station = np.minimum(np.maximum(state[kernels.ST_START, cols] + dist, 0.0), length)
            lane = np.arange(len(cols))
            x, y = self._tables().at(lane, station)
            xa, ya = self._tables().at(lane, np.minimum(station + 0.5, length))
            self.block[kernels.P_X][:, cols], self.block[kernels.P_Y][:, cols] = x, y
            self.block[kernels.P_DX][:, cols], self.block[kernels.P_DY][:, cols] = xa - x, ya - y

    def _tables(self) -> LaneTables:
        assert self.tables is not None
        return self.tables

    @property
    def x(self) -> FloatArray:
        return self.block[kernels.P_X]

    @property
    def y(self) -> FloatArray:
        return self.block[kernels.P_Y]

    @property
    def yaw(self) -> FloatArray:
        """Headings (T, M), computed when first needed (:func:`fsm_baseline.safety_kernels.headings`)."""
        if self._yaw is None:
            self._yaw = kernels.headings(self.block, self.state)
        return self._yaw


_NO_TABLE = np.zeros((5, 0))
_NO_ROWS = np.zeros(0, dtype=np.int64)


def predict_objects(objects: Sequence[TrackedObject], times_s: FloatArray,
                    lanes: Mapping[int, LanePath | FloatArray] | None = None,
                    stations_m: Mapping[int, float] | None = None) -> FloatArray:
    """Predicted (x, y, yaw) of every object at every time, shape (T, M, 3) (:class:`ObjectPrediction`)."""
    pred = ObjectPrediction(objects, times_s, lanes, stations_m)
    return np.stack([pred.x, pred.y, pred.yaw], axis=-1)


def _standing(traj: Trajectory, pose: Pose2D) -> Trajectory:
    """``traj``'s timing with the car standing at ``pose`` throughout (what stopping now would be)."""
    n = len(traj.t_s)
    return Trajectory(t_s=traj.t_s.copy(), x_m=np.full(n, pose.x_m), y_m=np.full(n, pose.y_m),
                      yaw_rad=np.full(n, pose.yaw_rad), v_mps=np.zeros(n), a_mps2=np.zeros(n),
                      curvature_1pm=np.zeros(n), gear=traj.gear, turn_signal=traj.turn_signal,
                      start_time_s=traj.start_time_s)


_NO_SHIFTS = np.zeros(0)


def _f64(a: FloatArray) -> FloatArray:
    """As the kernels take arrays: float64, C-contiguous (no copy when it is already)."""
    return np.ascontiguousarray(a, dtype=np.float64)


class CollisionCheckStage:
    """Callable stage for :class:`fsm_baseline.planner.AnnieWayPlanner` (``collision_check=``).

    The decision is :meth:`LowLevelCollisionCheck.check`'s (keep; else the first lateral shift
    without a conflict; else a stop short of the first conflict), taken with
    :class:`TrajectoryOverlaps` on footprints predicted once per cycle by :class:`ObjectPrediction`.
    A checker with a drivable or lane area (not built here) goes through ``check`` itself.
    In ``STOP_ONLY_STATES`` only moving objects count and the alternative is a stop (see
    ``docs/planner.md``, the cycle's step 6).
    """

    def __init__(self, params: LowLevelCheckParams | None = None) -> None:
        self.params = params or LowLevelCheckParams()
        self._checker: LowLevelCollisionCheck | None = None
        self._stops: FloatArray | None = None
        self._lanes: dict[int, LanePath] = {}  # object id -> its last predicted lane path
        self._cut_at_stop: set[int] = set()  # object ids whose path ends at a stop line
        self._tables: LaneTables | None = None  # the last prediction's lanes, end to end
        self._last_prediction: tuple[tuple[tuple[TrackedObject, ...], tuple[LanePath, ...], tuple[float, ...]],
                                     ObjectPrediction] | None = None
        self._stops_graph: object | None = None
        self._times = np.arange(0.0, self.params.horizon_s + 1e-9, self.params.time_step_s)
        self._shifts = np.array(self.params.lateral_shifts_m, dtype=np.float64).reshape(-1)
        self._ego_base: tuple[LowLevelCollisionCheck, float] | None = None  # the ego's reach, less half a segment
        self.last_action = "keep"
        self.last_candidates = 0  # objects the reach filter let through this cycle (their lanes known)

    def _for(self, ctx: PlannerContext) -> LowLevelCollisionCheck:
        if self._checker is None:
            p = ctx.params
            # lane trajectories are poses of the car's centre: reference point = centre
            half = 0.5 * p.ego_length_m
            vehicle = VehicleParams(length_m=p.ego_length_m, width_m=p.ego_width_m, wheelbase_m=half,
                                    rear_overhang_m=half)
            self._checker = LowLevelCollisionCheck(vehicle, self.params)
        return self._checker

    def _stop_points(self, ctx: PlannerContext) -> FloatArray:
        if self._stops is None or self._stops_graph is not ctx.graph:
            graph = ctx.graph
            assert graph is not None
            self._stops = np.array([[n.x_m, n.y_m] for n in graph.nodes if n.is_stop]).reshape(-1, 2)
            self._stops_graph = graph
        return self._stops

    def __call__(self, traj: Trajectory, snapshot: WorldSnapshot, ctx: PlannerContext) -> Trajectory:
        self.last_action = "keep"
        self.last_candidates = 0
        if float(np.max(traj.v_mps)) < 0.05 or not snapshot.objects or ctx.graph is None:
            return traj
        states = ctx.extras.get("active_states", ())
        active = set(states) if isinstance(states, tuple) else set()
        stop_only = bool(active & FREE_SPACE_STATES)
        if stop_only and not active & STOP_ONLY_STATES:
            return traj  # Pause, Error, Goal: the trajectory is a stop already
        ego = snapshot.ego
        reach = (abs(ego.speed_mps) + 15.0) * self.params.horizon_s + 10.0
        c, s = math.cos(ego.pose.yaw_rad), math.sin(ego.pose.yaw_rad)
        ex, ey, eyaw, half_len = ego.pose.x_m, ego.pose.y_m, ego.pose.yaw_rad, 0.5 * ego.length_m
        near = []
        for o in snapshot.objects:
            dx, dy = o.pose.x_m - ex, o.pose.y_m - ey
            if math.hypot(dx, dy) >= reach:
                continue
            if dx * c + dy * s < -half_len and math.cos(o.pose.yaw_rad - eyaw) > 0.7:
                continue  # a follower closing in is its own driver's business: braking would not help
            if stop_only and abs(o.speed_mps) < MOVING_MPS:
                continue
            near.append(o)
        if not near:
            return traj
        checker = self._for(ctx)
        candidates, lanes, stations = self._in_reach(traj, near, checker, ctx)
        self.last_candidates = len(candidates)
        if not candidates:
            return traj  # the check of no objects keeps the trajectory
        if (checker.drivable is not None or checker.lane_area is not None) and not stop_only:
            result = checker.check(traj, candidates, {k: lane.path for k, lane in lanes.items()})
            action, out, conflict = result.action, result.trajectory, (result.conflict_time_s,
                                                                       result.conflict_object_id)
        else:
            action, out, conflict = self._decide(traj, candidates, lanes, stations, checker, allow_shift=not stop_only)
            if stop_only and action == "stop" and \
                    self._decide(out, candidates, lanes, stations, checker, allow_shift=False)[0] != "keep":
                # the stop short of the conflict still leaves the car in the other's way: brake where it is
                # if that is clear; if even that conflicts (it is in the other's way already), clearing the
                # way is better than stopping in it
                if self._decide(_standing(traj, ego.pose), candidates, lanes, stations, checker,
                                allow_shift=False)[0] == "keep":
                    out = controlled_stop(ego, ctx.time_s, ctx.params.max_decel_mps2, ctx.params.trajectory_dt_s,
                                          traj.turn_signal)
                else:
                    action, out = "keep", traj
        self.last_action = action
        if action != "keep":
            ctx.say(f"collision check: {action} for object {conflict[1]} "
                    f"in {conflict[0] if conflict[0] is not None else 0.0:.1f} s")
        return out

    def _decide(self, traj: Trajectory, objects: list[TrackedObject], lanes: Mapping[int, LanePath],
                stations: Mapping[int, float], checker: LowLevelCollisionCheck, allow_shift: bool = True
                ) -> tuple[str, Trajectory, tuple[float | None, int | None]]:
        """``check``'s decision without an area: keep, the first free shift, or a stop.

        The objects' footprints are predicted once per cycle (:class:`ObjectPrediction`), and one
        compiled pass (:func:`fsm_baseline.safety_kernels.decide`) finds the trajectory's first
        overlap, then, unless one of its overlaps survives every shift (a stop, see
        :func:`overlap_survives_shifts`), the first lateral shift without any: the decision of
        :class:`TrajectoryOverlaps` and ``check``'s box test on the same pairs.
        """
        times = self._times
        pred = self._prediction(objects, lanes, stations)
        params, margin = checker.vehicle, self.params.object_margin_m
        e_hl, e_hw = 0.5 * params.length_m + margin, 0.5 * params.width_m + margin
        x, y, yaw, plain = kernels.ego_samples(times, _f64(traj.t_s), _f64(traj.x_m), _f64(traj.y_m),
                                               _f64(traj.yaw_rad))
        if not plain:  # a heading step of pi or more: np.unwrap's corrections
            yaw = np.interp(times, traj.t_s, np.unwrap(traj.yaw_rad))
        shifts = self.params.lateral_shifts_m if allow_shift else ()
        k, m, free = kernels.decide(x, y, yaw, params.rear_axle_to_centre_m, e_hl, e_hw, pred.block, pred.state,
                                    self._shifts if allow_shift else _NO_SHIFTS, BOUND_EPS_M)
        if k < 0:
            return "keep", traj, (None, None)
        conflict = (float(times[k]), objects[m].object_id)
        if free >= 0:
            return "shift", shifted(traj, shifts[free]), conflict
        return "stop", checker.stop_profile(traj, conflict[0]), conflict

    def _prediction(self, objects: list[TrackedObject], lanes: Mapping[int, LanePath], stations: Mapping[int, float]
                    ) -> ObjectPrediction:
        """The objects' footprints over the horizon, once per cycle (the stop-only states check up to
        three trajectories against them)."""
        key = (tuple(objects), tuple(lanes.values()), tuple(stations.values()))
        last = self._last_prediction
        if last is not None and len(last[0][0]) == len(objects) and \
                all(a is b for a, b in zip(last[0][0], key[0], strict=True)) and \
                all(a is b for a, b in zip(last[0][1], key[1], strict=True)) and last[0][2] == key[2]:
            return last[1]
        pred = ObjectPrediction(objects, self._times, lanes, stations, self._tables)
        self._tables = pred.tables
        self._last_prediction = (key, pred)
        return pred

    def _lane_of(self, ctx: PlannerContext, obj: TrackedObject, reach_m: float, stops: FloatArray,
                 projected: tuple[LanePath, tuple[float, float, float]] | None = None) -> tuple[LanePath, float] | None:
        """The object's predicted lane path and its station on it, reused from an earlier cycle
        while it still follows it.

        A lane search per object per cycle dominated the cycle; an object that is still within
        ``LANE_REUSE_M`` of the path it was predicted on, heading along it, with enough path left
        or a path that ends at a stop line more than ``CUT_PATH_RENEW_M`` ahead (a new search would
        end there too), keeps that path
        (the prediction projects the object onto it each time anyway). None for
        a path of fewer than two vertices. ``projected`` is a projection of the object onto a
        cached lane made beforehand; it is used while that lane is still the cached one.
        """
        assert ctx.graph is not None
        x, y = obj.pose.x_m, obj.pose.y_m
        cached = self._lanes.get(obj.object_id)
        if cached is not None:
            dist, station, heading = projected[1] if projected is not None and projected[0] is cached \
                else cached.project(x, y)
            aligned = math.cos(obj.pose.yaw_rad - heading) > 0.9
            # a path cut at a stop line would end at that line again: it lasts while the object follows it,
            # but not into the last CUT_PATH_RENEW_M before its end, where a new search may go past the line
            # (one from within a metre of the line does): a car pulling out is predicted as a new search would
            left_m = cached.length_m - station
            enough = left_m >= reach_m or (obj.object_id in self._cut_at_stop and left_m > CUT_PATH_RENEW_M)
            if dist <= LANE_REUSE_M and aligned and enough:
                return cached, station
        path = np.ascontiguousarray(predicted_path(ctx.graph, obj, reach_m + LANE_REUSE_AHEAD_M), dtype=np.float64)
        keep, stations_m, table, seg_table, signed_zero = kernels.fresh_lane(path, stops, STOP_LINE_RADIUS_M)
        self._cut_at_stop.discard(obj.object_id)
        if keep < 2:
            self._lanes.pop(obj.object_id, None)
            return None
        if keep < len(path):
            self._cut_at_stop.add(obj.object_id)
        lane = self._lanes[obj.object_id] = LanePath(path[:keep] if keep < len(path) else path, stations_m, table,
                                                     seg_table, keep - 1, float(stations_m[-1]), signed_zero)
        if len(self._lanes) > 4 * MAX_TRACKED_LANES:
            self._lanes.clear()
            self._cut_at_stop.clear()
        return lane, lane.locate(x, y)

    def _in_reach(self, traj: Trajectory, near: list[TrackedObject], checker: LowLevelCollisionCheck,
                  ctx: PlannerContext) -> tuple[list[TrackedObject], dict[int, LanePath], dict[int, float]]:
        """The objects that could get near the ego's trajectory by any path, their lanes and stations.

        An object farther from every trajectory vertex than both footprints' circumradii (the
        ego's with the largest lateral shift and half the longest trajectory segment) plus what
        it can travel in the horizon plus a metre (its lane path starts within ``LANE_REUSE_M``
        of it) cannot reach any ego footprint, and needs no lane search. The lanes of the others
        are looked up (or reused) here, in the order of ``near``.
        """
        assert ctx.graph is not None
        p, v = self.params, checker.vehicle
        if self._ego_base is None or self._ego_base[0] is not checker:
            self._ego_base = (checker, math.hypot(0.5 * v.length_m + p.object_margin_m,
                                                  0.5 * v.width_m + p.object_margin_m)
                              + max((abs(x) for x in p.lateral_shifts_m), default=0.0) + abs(v.rear_axle_to_centre_m))
        ego_base = self._ego_base[1]
        reach = np.array([(o.pose.x_m, o.pose.y_m, math.hypot(0.5 * o.length_m, 0.5 * o.width_m),
                           abs(o.speed_mps) * p.horizon_s) for o in near]).T  # x, y, radius, travel
        far = kernels.beyond_reach(_f64(traj.x_m), _f64(traj.y_m), ego_base, reach.copy()).tolist()
        lanes: dict[int, LanePath] = {}
        stations: dict[int, float] = {}
        stops = self._stop_points(ctx)
        # the objects on a cached lane are projected onto theirs in one pass
        moving = [o for k, o in enumerate(near) if not far[k] and o.speed_mps > 0.3]
        cached = [(o, self._lanes[o.object_id]) for o in moving if o.object_id in self._lanes]
        projections = project_many([lane for _, lane in cached], [(o.pose.x_m, o.pose.y_m) for o, _ in cached])
        projected = {o.object_id: (lane, pr) for (o, lane), pr in zip(cached, projections, strict=True)}
        kept = []
        for k, obj in enumerate(near):
            if far[k]:  # cannot get there within the horizon by any path
                continue
            if obj.speed_mps > 0.3:
                found = self._lane_of(ctx, obj, max(obj.speed_mps * p.horizon_s, 5.0), stops,
                                      projected.get(obj.object_id))
                if found is not None:
                    lanes[obj.object_id], stations[obj.object_id] = found
            kept.append(obj)
        return kept, lanes, stations
