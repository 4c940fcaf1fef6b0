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
rectangle test (:func:`first_overlap`), so the decision is the one the full test gives.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import Pose2D, TrackedObject, Trajectory, WorldSnapshot
from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline.context import PlannerContext, controlled_stop
from fsm_baseline.managers.traffic import predicted_path
from fsm_baseline.planning.collision_check import LowLevelCollisionCheck, _boxes, boxes_overlap, shifted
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
BOUND_EPS_M = 1e-6  # float slack on the circle bound (box corners are computed with cos/sin)


def _until_stop_line(path: FloatArray, stops: FloatArray) -> FloatArray:
    """A vehicle's predicted lane path ends at the first stop line more than a metre ahead of it."""
    if not len(stops) or len(path) < 2:
        return path
    d = np.hypot(path[:, None, 0] - stops[None, :, 0], path[:, None, 1] - stops[None, :, 1]).min(axis=1)
    station = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    hit = np.flatnonzero((d < STOP_LINE_RADIUS_M) & (station > 1.0))
    return path[: int(hit[0]) + 1] if len(hit) else path


@dataclass(frozen=True, slots=True)
class LanePath:
    """A predicted lane path (at least two vertices) with its segments precomputed once."""

    path: FloatArray
    stations: FloatArray
    a: FloatArray
    seg: FloatArray
    seg_len2: FloatArray

    @classmethod
    def of(cls, path: FloatArray) -> LanePath:
        path = np.asarray(path, dtype=np.float64)
        a = path[:-1]
        seg = path[1:] - a
        return cls(path, cumulative_length(path), a, seg, np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12))

    @property
    def length_m(self) -> float:
        return float(self.stations[-1])

    def project(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        """(distance, station, heading) of the closest point: the arithmetic of
        :func:`annieway_gym.world.geometry.project_on_polyline`, the same floats."""
        p = np.array([x_m, y_m])
        seg, seg_len2 = self.seg, self.seg_len2
        t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - self.a, seg) / seg_len2, 0.0), 1.0)
        closest = self.a + seg * t[:, None]
        dist = np.hypot(*(p - closest).T)
        i = int(np.argmin(dist))
        station = float(self.stations[i] + t[i] * math.sqrt(seg_len2[i]))
        return float(dist[i]), station, math.atan2(seg[i, 1], seg[i, 0])

    def locate(self, x_m: float, y_m: float) -> float:
        """Arc length of the closest point (the first of equally near segments)."""
        return self.project(x_m, y_m)[1]


def project_many(lanes: Sequence[LanePath], points: Sequence[tuple[float, float]]) -> list[tuple[float, float, float]]:
    """``lanes[k].project(*points[k])`` for every k, all segments measured in one array pass.

    Row by row the arithmetic of :meth:`LanePath.project` (and its choice among equally near
    segments, the first), so the same floats.
    """
    if not lanes:
        return []
    if len(lanes) == 1:
        return [lanes[0].project(*points[0])]
    counts = [len(lane.seg) for lane in lanes]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    owner = np.repeat(np.arange(len(lanes)), counts)
    a = np.concatenate([lane.a for lane in lanes])
    seg = np.concatenate([lane.seg for lane in lanes])
    seg_len2 = np.concatenate([lane.seg_len2 for lane in lanes])
    p = np.asarray(points, dtype=np.float64)[owner]
    t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0), 1.0)
    closest = a + seg * t[:, None]
    dist = np.hypot(*(p - closest).T)
    lowest = np.minimum.reduceat(dist, starts)
    hits = np.flatnonzero(dist == lowest[owner])
    pick = hits[np.searchsorted(owner[hits], np.arange(len(lanes)))].tolist()  # the first nearest per lane
    out = []
    for k, j in enumerate(pick):
        i = j - int(starts[k])
        lane = lanes[k]
        station = float(lane.stations[i] + t[j] * math.sqrt(lane.seg_len2[i]))
        out.append((float(dist[j]), station, math.atan2(lane.seg[i, 1], lane.seg[i, 0])))
    return out


def predict_objects(objects: Sequence[TrackedObject], times_s: FloatArray,
                    lanes: Mapping[int, LanePath | FloatArray] | None = None,
                    stations_m: Mapping[int, float] | None = None) -> FloatArray:
    """Predicted (x, y, yaw) of every object at every time, shape (T, M, 3), in numpy.

    The motion model of :func:`fsm_baseline.planning.collision_check.predict_objects`: the
    distance travelled is ``v t`` (``max(0, v t + a t^2 / 2)`` when braking), along the lane from
    the object's projection on it, clamped to the lane's ends, heading towards the lane point
    half a metre further on; without a lane straight along the heading. Equal to it up to
    rounding (linear interpolation by arc length instead of the geometry library's).
    ``stations_m`` may give an object's station on its lane (:meth:`LanePath.locate`) when known.
    """
    t = np.asarray(times_s, dtype=np.float64)
    out = np.zeros((t.size, len(objects), 3))
    for m, o in enumerate(objects):
        dist = np.maximum(0.0, o.speed_mps * t + 0.5 * o.accel_mps2 * t * t) if o.accel_mps2 < 0 else o.speed_mps * t
        lane = None if lanes is None else lanes.get(o.object_id)
        if lane is not None and not isinstance(lane, LanePath):
            lane = LanePath.of(lane) if len(lane) >= 2 else None
        if lane is not None:
            st, line = lane.stations, lane.path
            length = float(st[-1])
            s0 = None if stations_m is None else stations_m.get(o.object_id)
            s0 = lane.locate(o.pose.x_m, o.pose.y_m) if s0 is None else s0
            stations = np.minimum(np.maximum(s0 + dist, 0.0), length)  # np.clip without its overhead
            ahead = np.minimum(stations + 0.5, length)
            x, y = np.interp(stations, st, line[:, 0]), np.interp(stations, st, line[:, 1])
            dx, dy = np.interp(ahead, st, line[:, 0]) - x, np.interp(ahead, st, line[:, 1]) - y
            yaw = np.where(np.hypot(dx, dy) > 1e-6, np.arctan2(dy, dx), o.pose.yaw_rad)
            out[:, m, 0], out[:, m, 1], out[:, m, 2] = x, y, yaw
        else:
            c, s = math.cos(o.pose.yaw_rad), math.sin(o.pose.yaw_rad)
            out[:, m, 0] = o.pose.x_m + c * dist
            out[:, m, 1] = o.pose.y_m + s * dist
            out[:, m, 2] = o.pose.yaw_rad
    return out


DISCS_PER_BOX = 3  # a footprint is covered by this many discs along its length for the bound


class Footprints:
    """Rectangles by centre (``x``, ``y``), heading and half extents, all arrays of one shape.

    ``radius`` is the circumradius; :meth:`discs` covers each rectangle with ``n`` discs: the
    rectangle cut into ``n`` equal pieces along its length, each piece inside the disc around
    its centre with the piece's half diagonal as radius, so every point of the rectangle lies
    in one of them. The headings may be given as a function, called once when first needed.
    """

    def __init__(self, x: FloatArray, y: FloatArray, yaw: FloatArray | Callable[[], FloatArray],
                 half_length_m: FloatArray | float, half_width_m: FloatArray | float) -> None:
        self.x, self.y, self._yaw = x, y, yaw
        self.half_length_m = np.broadcast_to(np.asarray(half_length_m, dtype=np.float64), np.shape(x))
        self.half_width_m = np.broadcast_to(np.asarray(half_width_m, dtype=np.float64), np.shape(x))
        self.radius = np.hypot(self.half_length_m, self.half_width_m)

    def discs(self, index: tuple[np.ndarray, ...], n: int = DISCS_PER_BOX) -> tuple[FloatArray, FloatArray]:
        """Centres (P, n, 2) and radii (P,) of the covering discs of the rectangles at ``index``."""
        hl, hw, yaw = self.half_length_m[index], self.half_width_m[index], self.yaw[index]
        along = hl[:, None] * ((2.0 * np.arange(n) + 1.0) / n - 1.0)  # piece centres along the length
        cx = self.x[index][:, None] + np.cos(yaw)[:, None] * along
        cy = self.y[index][:, None] + np.sin(yaw)[:, None] * along
        return np.stack([cx, cy], axis=-1), np.hypot(hl / n, hw)

    @property
    def yaw(self) -> FloatArray:
        if callable(self._yaw):
            self._yaw = self._yaw()
        return self._yaw


def overlapping_pairs(ego: Footprints, objects: Footprints, boxes_at: Callable[[np.ndarray, np.ndarray], tuple[
        FloatArray, FloatArray]], eps_m: float = BOUND_EPS_M) -> tuple[np.ndarray, np.ndarray]:
    """(time indices, object indices) of every overlap of the ego's footprints (T,) with the objects' (T, M).

    The pairs, in row-major order, where ``boxes_overlap(ego_corners[:, None], object_corners)``
    is true, without testing every pair: a pair whose circumcircles, or else whose covering discs,
    are all more than ``eps_m`` apart cannot overlap (every point of each rectangle lies in one of
    its discs; ``eps_m`` absorbs the rounding of the corners). The remaining pairs go through
    :func:`boxes_overlap` with the corners ``boxes_at(times, objects)`` gives for them (the
    check's own corners).
    """
    none = np.zeros(0, dtype=np.int64)
    if objects.x.shape[1] == 0:
        return none, none
    gap = np.hypot(objects.x - ego.x[:, None], objects.y - ego.y[:, None])
    k, m = np.nonzero(gap <= ego.radius[:, None] + objects.radius + eps_m)
    if not len(k):
        return none, none
    ego_c, ego_r = ego.discs((k,))
    obj_c, obj_r = objects.discs((k, m))
    d = ego_c[:, :, None, :] - obj_c[:, None, :, :]  # (P, n, n, 2)
    close = np.hypot(d[..., 0], d[..., 1]).min(axis=(1, 2)) <= ego_r + obj_r + eps_m
    k, m = k[close], m[close]
    if not len(k):
        return none, none
    hit = boxes_overlap(*boxes_at(k, m))
    return k[hit], m[hit]


def first_overlap(ego: Footprints, objects: Footprints, boxes_at: Callable[[np.ndarray, np.ndarray], tuple[
        FloatArray, FloatArray]], eps_m: float = BOUND_EPS_M) -> tuple[int, int] | None:
    """(time index, object index) of the first overlap (:func:`overlapping_pairs`), or None: the
    answer of ``np.argwhere(boxes_overlap(ego_corners[:, None], object_corners))[0]``."""
    k, m = overlapping_pairs(ego, objects, boxes_at, eps_m)
    return (int(k[0]), int(m[0])) if len(k) else None


def overlap_survives_shifts(ego: Footprints, objects: Footprints, k: np.ndarray, m: np.ndarray, shift_m: float,
                            eps_m: float = BOUND_EPS_M) -> bool:
    """Whether one of the pairs (``k``, ``m``) overlaps however far (up to ``shift_m``) the ego moves sideways.

    Sufficient condition: a point ``q`` at least ``2 eps_m`` inside the ego's rectangle such that
    the whole sideways segment ``q +- shift_m n`` (``n`` the ego's left normal) lies at least
    ``eps_m`` inside the object's. The ego moved by ``d n`` (``|d| <= shift_m``) then contains
    ``q + d n``, which the object contains too: the two rectangles share a point, with margins
    larger than the rounding of their corners, so the box test finds them overlapping for every
    such shift. ``q`` is the object's centre clamped into the ego's rectangle (in its frame).
    """
    if not len(k):
        return False
    ex, ey, eyaw = ego.x[k], ego.y[k], ego.yaw[k]
    ox, oy, oyaw = objects.x[k, m], objects.y[k, m], objects.yaw[k, m]
    e_hl, e_hw = ego.half_length_m[k] - 2.0 * eps_m, ego.half_width_m[k] - 2.0 * eps_m
    o_hl, o_hw = objects.half_length_m[k, m] - eps_m, objects.half_width_m[k, m] - eps_m
    c, s = np.cos(eyaw), np.sin(eyaw)
    dx, dy = ox - ex, oy - ey
    lon = np.minimum(np.maximum(dx * c + dy * s, -e_hl), e_hl)
    lat = np.minimum(np.maximum(-dx * s + dy * c, -e_hw), e_hw)
    qx, qy = ex + c * lon - s * lat, ey + s * lon + c * lat
    co, so = np.cos(oyaw), np.sin(oyaw)
    inside = (e_hl > 0) & (e_hw > 0)
    for side in (-shift_m, shift_m):
        px, py = qx - s * side - ox, qy + c * side - oy
        inside &= (np.abs(px * co + py * so) <= o_hl) & (np.abs(-px * so + py * co) <= o_hw)
    return bool(inside.any())


def _standing(traj: Trajectory, pose: Pose2D) -> Trajectory:
    """``traj``'s timing with the car standing at ``pose`` throughout (what stopping now would be)."""
    n = len(traj.t_s)
    return Trajectory(t_s=traj.t_s.copy(), x_m=np.full(n, pose.x_m), y_m=np.full(n, pose.y_m),
                      yaw_rad=np.full(n, pose.yaw_rad), v_mps=np.zeros(n), a_mps2=np.zeros(n),
                      curvature_1pm=np.zeros(n), gear=traj.gear, turn_signal=traj.turn_signal,
                      start_time_s=traj.start_time_s)


class CollisionCheckStage:
    """Callable stage for :class:`fsm_baseline.planner.AnnieWayPlanner` (``collision_check=``).

    The decision is :meth:`LowLevelCollisionCheck.check`'s (keep; else the first lateral shift
    without a conflict; else a stop short of the first conflict), taken with
    :func:`first_overlap` on footprints predicted once per cycle by :func:`predict_objects`.
    A checker with a drivable or lane area (not built here) goes through ``check`` itself.
    In ``STOP_ONLY_STATES`` only moving objects count and the alternative is a stop (see
    ``docs/planner.md``, the cycle's step 6).
    """

    def __init__(self, params: LowLevelCheckParams | None = None) -> None:
        self.params = params or LowLevelCheckParams()
        self._checker: LowLevelCollisionCheck | None = None
        self._stops: FloatArray | None = None
        self._lanes: dict[int, LanePath] = {}  # object id -> its last predicted lane path
        self._stops_graph: object | None = None
        self._times = np.arange(0.0, self.params.horizon_s + 1e-9, self.params.time_step_s)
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

        The objects' footprints are predicted once (:func:`predict_objects`) and every candidate
        (the trajectory, then each lateral shift) is searched for its overlaps by
        :func:`overlapping_pairs`, with the corners the check itself builds for the pairs it tests.
        When one of the trajectory's overlaps survives every shift (:func:`overlap_survives_shifts`),
        the shifts, which would all conflict, are not tried: the answer is the stop.
        """
        times = self._times
        pred = predict_objects(objects, times, lanes, stations)
        hl = np.array([0.5 * o.length_m for o in objects])
        hw = np.array([0.5 * o.width_m for o in objects])
        others = Footprints(pred[..., 0], pred[..., 1], pred[..., 2], hl[None, :], hw[None, :])
        v, margin = checker.vehicle, self.params.object_margin_m
        e_hl, e_hw, off = 0.5 * v.length_m + margin, 0.5 * v.width_m + margin, v.rear_axle_to_centre_m
        x = np.interp(times, traj.t_s, traj.x_m)
        y = np.interp(times, traj.t_s, traj.y_m)
        yaw: FloatArray | None = None

        def headings() -> FloatArray:
            nonlocal yaw
            if yaw is None:
                yaw = np.interp(times, traj.t_s, np.unwrap(traj.yaw_rad))
            return yaw

        def first(shift_m: float) -> tuple[Footprints, tuple[np.ndarray, np.ndarray]]:
            cx, cy = x, y
            if shift_m != 0.0 or off != 0.0:  # the centres as the check places them
                h = headings()
                cx, cy = x - np.sin(h) * shift_m, y + np.cos(h) * shift_m
                cx, cy = cx + np.cos(h) * off, cy + np.sin(h) * off
            # the discs need the headings only once a pair is close
            ego = Footprints(cx, cy, yaw if yaw is not None else headings, e_hl, e_hw)

            def boxes_at(k: np.ndarray, m: np.ndarray) -> tuple[FloatArray, FloatArray]:
                return (checker._ego_boxes(traj, times[k], shift_m),
                        _boxes(pred[k, m, 0], pred[k, m, 1], pred[k, m, 2], hl[m], hw[m]))

            return ego, overlapping_pairs(ego, others, boxes_at)

        ego, (k, m) = first(0.0)
        if not len(k):
            return "keep", traj, (None, None)
        conflict = (float(times[k[0]]), objects[int(m[0])].object_id)
        shifts = self.params.lateral_shifts_m if allow_shift else ()
        # an overlap no shift within the lane can undo: every shift conflicts, so the check stops
        if not shifts or not overlap_survives_shifts(ego, others, k, m, max(abs(d) for d in shifts)):
            for shift in shifts:
                if not len(first(shift)[1][0]):
                    return "shift", shifted(traj, shift), conflict
        return "stop", checker.stop_profile(traj, conflict[0]), conflict

    def _lane_of(self, ctx: PlannerContext, obj: TrackedObject, reach_m: float, stops: FloatArray,
                 projected: tuple[LanePath, tuple[float, float, float]] | None = None) -> tuple[LanePath, float] | None:
        """The object's predicted lane path and its station on it, reused from an earlier cycle
        while it still follows it.

        A lane search per object per cycle dominated the cycle; an object that is still within
        ``LANE_REUSE_M`` of the path it was predicted on, heading along it, with enough path left,
        keeps that path (the prediction projects the object onto it each time anyway). None for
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
            if dist <= LANE_REUSE_M and aligned and cached.stations[-1] - station >= reach_m:
                return cached, station
        path = _until_stop_line(predicted_path(ctx.graph, obj, reach_m + LANE_REUSE_AHEAD_M), stops)
        if len(path) < 2:
            self._lanes.pop(obj.object_id, None)
            return None
        lane = self._lanes[obj.object_id] = LanePath.of(path)
        if len(self._lanes) > 4 * MAX_TRACKED_LANES:
            self._lanes.clear()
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
        ego_xy = np.column_stack([traj.x_m, traj.y_m])
        ego_half_seg = 0.5 * float(np.hypot(*np.diff(ego_xy, axis=0).T).max()) if len(ego_xy) > 1 else 0.0
        ego_radius = (math.hypot(0.5 * v.length_m + p.object_margin_m, 0.5 * v.width_m + p.object_margin_m)
                      + max((abs(x) for x in p.lateral_shifts_m), default=0.0) + abs(v.rear_axle_to_centre_m)
                      + ego_half_seg + 1e-6)
        obj_xy = np.array([[o.pose.x_m, o.pose.y_m] for o in near])
        gap = np.hypot(ego_xy[None, :, 0] - obj_xy[:, None, 0], ego_xy[None, :, 1] - obj_xy[:, None, 1]).min(axis=1)
        radii = np.array([ego_radius + math.hypot(0.5 * o.length_m, 0.5 * o.width_m) for o in near])
        travel = np.array([abs(o.speed_mps) * p.horizon_s for o in near])
        far = (gap > radii + travel + 1.0).tolist()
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
