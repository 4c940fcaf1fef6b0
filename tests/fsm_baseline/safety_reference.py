"""The collision check stage's pieces as they were before they were made faster: the forms the
tests compare the faster ones with (bit for bit, or pair for pair); and the random paths both
sets of safety tests draw their cases from."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from annieway_gym.types import TrackedObject, Trajectory
from annieway_gym.world.geometry import FloatArray
from fsm_baseline.planning.params import LowLevelCheckParams
from fsm_baseline.safety import STOP_LINE_RADIUS_M, LanePath

BOUND_EPS_M = 1e-6
DISCS_PER_BOX = 3


def random_path(rng: np.random.Generator, n: int) -> FloatArray:
    """A random polyline of ``n`` vertices with gentle turns, about a tenth of its vertices repeated."""
    heading = np.cumsum(rng.normal(0.0, 0.3, n - 1))
    steps = rng.uniform(0.0, 4.0, n - 1)
    steps[rng.random(n - 1) < 0.1] = 0.0  # repeated vertices
    d = np.column_stack([np.cos(heading) * steps, np.sin(heading) * steps])
    return np.vstack([[0.0, 0.0], np.cumsum(d, axis=0)]) + rng.uniform(-50, 50, 2)


def _until_stop_line(path: FloatArray, stops: FloatArray) -> FloatArray:
    """A vehicle's predicted lane path ends at the first stop line more than a metre ahead of it."""
    if not len(stops) or len(path) < 2:
        return path
    d = np.hypot(path[:, None, 0] - stops[None, :, 0], path[:, None, 1] - stops[None, :, 1]).min(axis=1)
    station = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    hit = np.flatnonzero((d < STOP_LINE_RADIUS_M) & (station > 1.0))
    return path[: int(hit[0]) + 1] if len(hit) else path



def boxes_overlap(a: FloatArray, b: FloatArray) -> FloatArray:
    """Separating-axis test of rectangles with corners ``a`` (..., 4, 2) and ``b`` (..., 4, 2)."""
    overlap = np.ones(np.broadcast_shapes(a.shape[:-2], b.shape[:-2]), dtype=bool)
    for box in (a, b):
        for k in (0, 1):
            edge = box[..., k + 1, :] - box[..., k, :]
            axis = np.stack([-edge[..., 1], edge[..., 0]], axis=-1)[..., None, :]
            pa = np.sum(a * axis, axis=-1)
            pb = np.sum(b * axis, axis=-1)
            overlap &= (pa.max(-1) >= pb.min(-1)) & (pb.max(-1) >= pa.min(-1))
    return overlap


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
            # the C library's atan2 (math.atan2), as the planner's kernels use it: numpy may take its own
            # vectorised arctan2 on some CPUs (AVX-512), which can differ in the last bits
            heading = np.array([math.atan2(b, a) for a, b in zip(dx.tolist(), dy.tolist(), strict=True)])
            yaw = np.where(np.hypot(dx, dy) > 1e-6, heading, o.pose.yaw_rad)
            out[:, m, 0], out[:, m, 1], out[:, m, 2] = x, y, yaw
        else:
            c, s = math.cos(o.pose.yaw_rad), math.sin(o.pose.yaw_rad)
            out[:, m, 0] = o.pose.x_m + c * dist
            out[:, m, 1] = o.pose.y_m + s * dist
            out[:, m, 2] = o.pose.yaw_rad
    return out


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


def stop_profile(params: LowLevelCheckParams, traj: Trajectory, conflict_time_s: float) -> Trajectory:
    """The same path, braking to stand ``stop_distance_m`` before where the car would be at the
    conflict (harder, up to the emergency deceleration, when the comfortable one is too late)."""
    p = params
    ds = np.hypot(np.diff(traj.x_m), np.diff(traj.y_m))
    s = np.concatenate([[0.0], np.cumsum(ds)])
    s_conflict = float(np.interp(conflict_time_s, traj.t_s, s))
    s_stop = max(0.0, s_conflict - p.stop_distance_m)
    v0 = float(traj.v_mps[0])
    decel = p.max_decel_mps2 if s_stop <= 0 or v0 * v0 / (2 * s_stop) <= p.max_decel_mps2 else \
        min(p.emergency_decel_mps2, v0 * v0 / (2 * max(s_stop, 1e-3)))
    v = np.minimum(traj.v_mps, np.sqrt(2 * decel * np.maximum(0.0, s_stop - s)))
    v = np.maximum(v, 0.0)
    keep = np.flatnonzero(v > 1e-3)
    last = int(keep[-1]) + 1 if keep.size else 0
    last = min(last, len(traj) - 1)
    idx = np.arange(last + 1)
    vv = v[idx].copy()
    vv[-1] = 0.0
    t = np.zeros(idx.size)
    for i in range(1, idx.size):
        avg = 0.5 * (vv[i - 1] + vv[i])
        t[i] = t[i - 1] + (ds[i - 1] / avg if avg > 1e-3 else max(ds[i - 1] / 0.05, 1e-3))
    a = np.zeros(idx.size)
    if idx.size > 1:
        a[:-1] = np.diff(vv) / np.maximum(np.diff(t), 1e-6)
    return Trajectory(t, traj.x_m[idx].copy(), traj.y_m[idx].copy(), traj.yaw_rad[idx].copy(), vv, a,
                      traj.curvature_1pm[idx].copy(), gear=traj.gear, turn_signal=traj.turn_signal,
                      start_time_s=traj.start_time_s)


def boxes(cx: FloatArray, cy: FloatArray, yaw: FloatArray, half_l: FloatArray | float,
          half_w: FloatArray | float) -> FloatArray:
    """Corners (..., 4, 2) of oriented rectangles."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.empty((*np.shape(cx), 4, 2))
    for k, (a, b) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
        lx = a * np.asarray(half_l)
        ly = b * np.asarray(half_w)
        out[..., k, 0] = cx + c * lx - s * ly
        out[..., k, 1] = cy + s * lx + c * ly
    return out
