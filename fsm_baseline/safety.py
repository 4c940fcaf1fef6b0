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
from types import EllipsisType
from typing import NamedTuple

import numpy as np

from annieway_gym.types import Pose2D, TrackedObject, Trajectory, WorldSnapshot
from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline import safety_kernels as kernels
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
CUT_PATH_RENEW_M = STOP_LINE_RADIUS_M  # a path cut at a stop line is searched anew this close to its end
BOUND_EPS_M = 1e-6  # float slack on the circle bound (box corners are computed with cos/sin)


def _until_stop_line(path: FloatArray, stops: FloatArray, stations_m: FloatArray | None = None) -> FloatArray:
    """A vehicle's predicted lane path ends at the first stop line more than a metre ahead of it.

    ``stations_m`` may give the path's :func:`cumulative_length` when known. Only the stop points
    within the radius (plus ``BOUND_EPS_M``) of the path's bounding box are measured: any other is
    farther than the radius from every vertex (a distance is at least either coordinate difference).
    """
    if not len(stops) or len(path) < 2:
        return path
    reach_m = STOP_LINE_RADIUS_M + BOUND_EPS_M
    lo_x, lo_y = (float(v) - reach_m for v in path.min(axis=0))
    hi_x, hi_y = (float(v) + reach_m for v in path.max(axis=0))
    near = [k for k, (sx, sy) in enumerate(stops.tolist()) if lo_x <= sx <= hi_x and lo_y <= sy <= hi_y]
    if not near:
        return path
    close = stops[near]
    d = np.hypot(path[:, None, 0] - close[None, :, 0], path[:, None, 1] - close[None, :, 1]).min(axis=1)
    station = cumulative_length(path) if stations_m is None else stations_m
    hit = np.flatnonzero((d < STOP_LINE_RADIUS_M) & (station > 1.0))
    return path[: int(hit[0]) + 1] if len(hit) else path


@dataclass(frozen=True, slots=True)
class LanePath:
    """A predicted lane path (at least two vertices) with its segments precomputed once.

    ``table`` holds in its rows the vertices' stations, x, y and the slopes of x and y by station
    towards the next vertex: what ``np.interp`` computes on every call, once per path; ``keys``
    the stations as complex numbers (see :class:`LaneTables`).
    The lists hold the same floats for scalar use (indexing numpy arrays element by element costs
    more than the arithmetic).
    """

    path: FloatArray
    stations: FloatArray
    a: FloatArray
    seg: FloatArray
    seg_len2: FloatArray
    table: FloatArray
    keys: np.ndarray
    stations_list: list[float]
    seg_len2_list: list[float]
    seg_list: list[list[float]]
    signed_zero: bool  # a coordinate is -0.0: interpolate with np.interp itself (LaneTables)
    seg_table: FloatArray  # rows of ``safety_kernels.SEG_*``: segment starts, vectors, squared lengths, stations

    @classmethod
    def of(cls, path: FloatArray, stations_m: FloatArray | None = None) -> LanePath:
        """``stations_m``: the path's :func:`cumulative_length`, when known."""
        path = np.asarray(path, dtype=np.float64)
        stations = cumulative_length(path) if stations_m is None else stations_m
        a = path[:-1]
        seg = path[1:] - a
        seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
        table = np.empty((5, len(path)))
        table[0], table[1:3] = stations, path.T
        step = np.diff(stations)
        # np.interp's slope, (y[j + 1] - y[j]) / (s[j + 1] - s[j]); a repeated vertex spans no
        # station, so its slope is never looked up. At the last vertex the slope -1 times a
        # distance of +0.0 adds -0.0, which leaves every value as it is (+0.0 would turn -0.0 into +0.0)
        table[3:, :-1] = seg.T / np.where(step > 0.0, step, 1.0)
        table[3:, -1] = -1.0
        keys = np.zeros(len(path), dtype=np.complex128)
        keys.imag = stations
        signed_zero = bool(np.signbit(path[path == 0.0]).any())
        seg_table = np.empty((6, len(seg)))
        seg_table[kernels.SEG_AX:kernels.SEG_AY + 1] = a.T
        seg_table[kernels.SEG_SX:kernels.SEG_SY + 1] = seg.T
        seg_table[kernels.SEG_LEN2], seg_table[kernels.SEG_STATION] = seg_len2, stations[:-1]
        return cls(path, stations, a, seg, seg_len2, table, keys, stations.tolist(), seg_len2.tolist(),
                   seg.tolist(), signed_zero, seg_table)

    @property
    def length_m(self) -> float:
        return float(self.stations[-1])

    def project(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        """(distance, station, heading) of the closest point: the arithmetic of
        :func:`annieway_gym.world.geometry.project_on_polyline`, the same floats
        (:func:`fsm_baseline.safety_kernels.project_lanes`)."""
        return kernels.project_lane(self.seg_table, 0, len(self.seg_len2_list), x_m, y_m)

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
    counts = np.array([len(lane.seg_len2_list) for lane in lanes], dtype=np.int64)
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
    """Several lane paths' tables end to end, to interpolate on all of them in one pass.

    :meth:`at` is ``np.interp(station, lane.stations, lane.path[:, i])`` for every lane and
    coordinate at once, the same floats: the row is found by ``np.searchsorted`` on complex keys
    (lane index + 1j station, ordered lexicographically), the last row of the lane at or before
    the station, which is ``np.interp``'s interval; then its ``slope * (s - station) + value``
    (at the station of a vertex, and at the end, ``value`` plus a zero of the sign that keeps it).
    One interpolation per lane and coordinate cost the check most of its time in numpy's
    per-call overhead on arrays of a few elements (measured in bench_planner).
    """

    def __init__(self, lanes: Sequence[LanePath]) -> None:
        self.lanes = tuple(lanes)
        self.exact = not any(lane.signed_zero for lane in lanes)  # see :meth:`at`
        counts = np.array([len(lane.keys) for lane in lanes], dtype=np.int64)
        self.hi = np.cumsum(counts)  # each lane's rows of ``table``: ``lo[n]:hi[n]``
        self.lo = self.hi - counts
        if len(lanes) == 1:
            self.table, self.keys = lanes[0].table, lanes[0].keys
        else:
            self.table = np.concatenate([lane.table for lane in lanes], axis=1)
            self.keys = np.concatenate([lane.keys for lane in lanes])
            self.keys.real = np.repeat(np.arange(len(lanes), dtype=np.float64), [len(lane.keys) for lane in lanes])

    def same_lanes(self, lanes: Sequence[LanePath]) -> bool:
        return len(lanes) == len(self.lanes) and all(a is b for a, b in zip(lanes, self.lanes, strict=True))

    def at(self, lane: np.ndarray, station_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(x, y) at ``station_m`` (T, L) on the lanes ``lane`` (L,); every station lies within its lane's."""
        if not self.exact:
            x, y = np.empty(np.shape(station_m)), np.empty(np.shape(station_m))
            for c, k in enumerate(lane.tolist()):
                path, st = self.lanes[k].path, self.lanes[k].stations
                x[:, c] = np.interp(station_m[:, c], st, path[:, 0])
                y[:, c] = np.interp(station_m[:, c], st, path[:, 1])
            return x, y
        query = np.empty(np.shape(station_m), dtype=np.complex128)
        query.real, query.imag = lane, station_m
        j = np.searchsorted(self.keys, query, side="right") - 1
        st, x, y, slope_x, slope_y = self.table
        along = station_m - st[j]
        return slope_x[j] * along + x[j], slope_y[j] * along + y[j]


class ObjectPrediction:
    """The predicted centres (``x``, ``y``, both (T, M)) of objects at every time, headings on demand.

    The motion model of :func:`fsm_baseline.planning.collision_check.predict_objects`: the
    distance travelled is ``v t`` (``max(0, v t + a t^2 / 2)`` when braking), along the lane from
    the object's projection on it, clamped to the lane's ends, heading towards the lane point
    half a metre further on; without a lane straight along the heading. Equal to it up to
    rounding (linear interpolation by arc length instead of the geometry library's). All objects
    in one array pass, with per element the arithmetic of a per-object ``np.interp`` loop.
    ``stations_m`` may give an object's station on its lane (:meth:`LanePath.locate`) when known.
    """

    def __init__(self, objects: Sequence[TrackedObject], times_s: FloatArray,
                 lanes: Mapping[int, LanePath | FloatArray] | None = None,
                 stations_m: Mapping[int, float] | None = None, tables: LaneTables | None = None) -> None:
        """``tables``: the :class:`LaneTables` of an earlier prediction, used again if its lanes are these."""
        t = np.asarray(times_s, dtype=np.float64)
        cols, paths, starts = [], [], []
        for m, o in enumerate(objects):
            lane = None if lanes is None else lanes.get(o.object_id)
            if lane is not None and not isinstance(lane, LanePath):
                lane = LanePath.of(lane) if len(lane) >= 2 else None
            if lane is None:
                continue
            s0 = None if stations_m is None else stations_m.get(o.object_id)
            cols.append(m)
            paths.append(lane)
            starts.append(lane.locate(o.pose.x_m, o.pose.y_m) if s0 is None else s0)
        self.tables = tables
        if cols and (tables is None or not tables.same_lanes(paths)):
            self.tables = LaneTables(paths)
        state = np.array([(o.speed_mps, o.pose.x_m, o.pose.y_m, o.pose.yaw_rad, math.cos(o.pose.yaw_rad),
                           math.sin(o.pose.yaw_rad), o.accel_mps2) for o in objects], dtype=np.float64).reshape(-1, 7)
        self.yaw0 = state[:, 3]
        self._yaw: FloatArray | None
        if not cols or self._tables().exact:
            lane_of = np.full(len(objects), -1, dtype=np.int64)
            lane_of[cols] = np.arange(len(cols))
            start = np.zeros(len(objects))
            start[cols] = starts
            tab = self.tables
            table, lo, hi = (tab.table, tab.lo, tab.hi) if cols and tab is not None else (_NO_TABLE, _NO_ROWS, _NO_ROWS)
            self.x, self.y, self._yaw = kernels.predict(t, state.T.copy(), lane_of, start, table, lo, hi)
            return
        # a lane coordinate of -0.0 (see :class:`LaneTables`): the array form, with np.interp per lane
        t = t[:, None]
        speed = state[:, 0]
        dist = speed * t
        if (state[:, 6] < 0).any():
            a = state[:, 6]
            dist = np.where(a < 0, np.maximum(0.0, speed * t + 0.5 * a * t * t), dist)
        self.x = state[:, 1] + state[:, 4] * dist
        self.y = state[:, 2] + state[:, 5] * dist
        self._cols = cols
        self._yaw = None
        self._lane = np.arange(len(cols))
        self._length = np.array([lane.stations_list[-1] for lane in paths])
        self._station = np.minimum(np.maximum(np.array(starts) + dist[:, cols], 0.0), self._length)
        self.x[:, cols], self.y[:, cols] = self._tables().at(self._lane, self._station)

    def _tables(self) -> LaneTables:
        assert self.tables is not None
        return self.tables

    @property
    def yaw(self) -> FloatArray:
        """Headings (T, M) (computed with the centres, or in the array form when first needed)."""
        if self._yaw is None:
            yaw = np.broadcast_to(self.yaw0, self.x.shape).copy()
            cols = self._cols
            xa, ya = self._tables().at(self._lane, np.minimum(self._station + 0.5, self._length))
            dx, dy = xa - self.x[:, cols], ya - self.y[:, cols]
            yaw[:, cols] = np.where(np.hypot(dx, dy) > 1e-6, np.arctan2(dy, dx), self.yaw0[cols])
            self._yaw = yaw
        return self._yaw


_NO_TABLE = np.zeros((5, 0))
_NO_ROWS = np.zeros(0, dtype=np.int64)


def predict_objects(objects: Sequence[TrackedObject], times_s: FloatArray,
                    lanes: Mapping[int, LanePath | FloatArray] | None = None,
                    stations_m: Mapping[int, float] | None = None) -> FloatArray:
    """Predicted (x, y, yaw) of every object at every time, shape (T, M, 3) (:class:`ObjectPrediction`)."""
    pred = ObjectPrediction(objects, times_s, lanes, stations_m)
    return np.stack([pred.x, pred.y, pred.yaw], axis=-1)


DISCS_PER_BOX = 3  # a footprint is covered by this many discs along its length for the bound
DISC_ALONG = (2.0 * np.arange(DISCS_PER_BOX) + 1.0) / DISCS_PER_BOX - 1.0  # disc centres, in half lengths


class Boxes(NamedTuple):
    """Rectangles by centre, heading and half extents (arrays of one shape, or a scalar extent)."""

    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    half_length_m: FloatArray | float
    half_width_m: FloatArray | float


def covering_discs(boxes: Boxes) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres x, y (P, n) and radii of ``DISCS_PER_BOX`` discs covering each rectangle (P,).

    The rectangle cut into ``n`` equal pieces along its length, each piece inside the disc round
    its centre with the piece's half diagonal as radius: every point of the rectangle lies in one.
    """
    hl = np.asarray(boxes.half_length_m, dtype=np.float64)
    along = hl[..., None] * DISC_ALONG  # piece centres along the length
    cx = boxes.x[:, None] + np.cos(boxes.yaw)[:, None] * along
    cy = boxes.y[:, None] + np.sin(boxes.yaw)[:, None] * along
    return cx, cy, np.hypot(hl / DISCS_PER_BOX, boxes.half_width_m)


def discs_apart(a: Boxes, b: Boxes, eps_m: float = BOUND_EPS_M) -> np.ndarray:
    """Per pair (P,): whether every covering disc of ``a`` is more than ``eps_m`` from every one of
    ``b``, so the rectangles cannot overlap (``eps_m`` absorbs the rounding of the corners)."""
    ax, ay, ar = covering_discs(a)
    bx, by, br = covering_discs(b)
    gap = np.hypot(ax[:, :, None] - bx[:, None, :], ay[:, :, None] - by[:, None, :]).min(axis=(1, 2))
    return np.asarray(gap > ar + br + eps_m)


def overlap_survives_shifts(ego: Boxes, objects: Boxes, shift_m: float, eps_m: float = BOUND_EPS_M) -> bool:
    """Whether one of the pairs (``ego[p]``, ``objects[p]``) overlaps however far (up to ``shift_m``)
    the ego moves sideways.

    Sufficient condition: a point ``q`` at least ``2 eps_m`` inside the ego's rectangle such that
    the whole sideways segment ``q +- shift_m n`` (``n`` the ego's left normal) lies at least
    ``eps_m`` inside the object's. The ego moved by ``d n`` (``|d| <= shift_m``) then contains
    ``q + d n``, which the object contains too: the two rectangles share a point, with margins
    larger than the rounding of their corners, so the box test finds them overlapping for every
    such shift. ``q`` is the object's centre clamped into the ego's rectangle (in its frame).
    """
    if not len(ego.x):
        return False
    ex, ey, eyaw = ego.x, ego.y, ego.yaw
    ox, oy, oyaw = objects.x, objects.y, objects.yaw
    e_hl = np.asarray(ego.half_length_m, dtype=np.float64) - 2.0 * eps_m
    e_hw = np.asarray(ego.half_width_m, dtype=np.float64) - 2.0 * eps_m
    o_hl = np.asarray(objects.half_length_m, dtype=np.float64) - eps_m
    o_hw = np.asarray(objects.half_width_m, dtype=np.float64) - eps_m
    c, s = np.cos(eyaw), np.sin(eyaw)
    dx, dy = ox - ex, oy - ey
    lon = np.minimum(np.maximum(dx * c + dy * s, -e_hl), e_hl)
    lat = np.minimum(np.maximum(-dx * s + dy * c, -e_hw), e_hw)
    qx, qy = ex + c * lon - s * lat, ey + s * lon + c * lat
    co, so = np.cos(oyaw), np.sin(oyaw)
    inside = (e_hl > 0) & (e_hw > 0)
    for side in (-shift_m, shift_m):
        px, py = qx - s * side - ox, qy + c * side - oy
        inside = inside & (np.abs(px * co + py * so) <= o_hl) & (np.abs(-px * so + py * co) <= o_hw)
    return bool(np.any(inside))


SCALAR_PAIRS = 6  # TrajectoryOverlaps.first_overlap box-tests at most this many pairs in Python floats
SCALAR_TOL_M = 1e-6  # its margin: coordinates of a few km carry rounding errors near 1e-12 m


Rect = tuple[float, float, float, float, float]  # x, y, yaw, half length, half width


def boxes_apart_scalar(a: Rect, b: Rect, tol_m: float = SCALAR_TOL_M) -> bool | None:
    """Whether rectangles ``(x, y, yaw, half_length, half_width)`` are apart, by the separating-axis
    test of :func:`boxes_overlap` (touching counts as overlapping); None when an axis's margin is
    within ``tol_m`` of zero, where rounding could decide.

    Along each rectangle's two axes (unit vectors here, the edges' normals there: the same axes,
    scaled), the gap is the centres' distance less both half extents. Apart: one gap exceeds
    ``tol_m``; overlapping: every gap is below ``-tol_m``.
    """
    ax, ay, ah, a_hl, a_hw = a
    bx, by, bh, b_hl, b_hw = b
    ca, sa, cb, sb = math.cos(ah), math.sin(ah), math.cos(bh), math.sin(bh)
    dx, dy = bx - ax, by - ay
    ambiguous = False
    for ux, uy in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
        reach_a = a_hl * abs(ux * ca + uy * sa) + a_hw * abs(-ux * sa + uy * ca)
        reach_b = b_hl * abs(ux * cb + uy * sb) + b_hw * abs(-ux * sb + uy * cb)
        gap = abs(ux * dx + uy * dy) - reach_a - reach_b
        if gap > tol_m:
            return True
        ambiguous = ambiguous or gap >= -tol_m
    return None if ambiguous else False


def survives_shifts_scalar(ego: Rect, obj: Rect, shift_m: float, eps_m: float = BOUND_EPS_M,
                           tol_m: float = SCALAR_TOL_M) -> bool:
    """:func:`overlap_survives_shifts` for one pair in Python floats, every margin ``tol_m`` wider.

    ``q`` is then at least ``2 eps_m + tol_m`` inside the ego's rectangle and the sideways segment
    at least ``eps_m + tol_m`` inside the object's as computed here, so at least ``2 eps_m`` and
    ``eps_m`` inside in exact arithmetic (this arithmetic's rounding is far below ``tol_m``): the
    sufficient condition of :func:`overlap_survives_shifts` holds, and so does its conclusion.
    """
    ex, ey, eyaw, e_hl, e_hw = ego
    ox, oy, oyaw, o_hl, o_hw = obj
    e_hl, e_hw = e_hl - 2.0 * eps_m - tol_m, e_hw - 2.0 * eps_m - tol_m
    o_hl, o_hw = o_hl - eps_m - tol_m, o_hw - eps_m - tol_m
    if e_hl <= 0.0 or e_hw <= 0.0:
        return False
    c, s = math.cos(eyaw), math.sin(eyaw)
    dx, dy = ox - ex, oy - ey
    lon = min(max(dx * c + dy * s, -e_hl), e_hl)
    lat = min(max(-dx * s + dy * c, -e_hw), e_hw)
    qx, qy = ex + c * lon - s * lat, ey + s * lon + c * lat
    co, so = math.cos(oyaw), math.sin(oyaw)
    for side in (-shift_m, shift_m):
        px, py = qx - s * side - ox, qy + c * side - oy
        if abs(px * co + py * so) > o_hl or abs(-px * so + py * co) > o_hw:
            return False
    return True


def unwrapped(yaw_rad: FloatArray) -> FloatArray:
    """``np.unwrap(yaw_rad)``, the same floats: without a step of pi or more (the common case) its
    corrections are all zero, so it is ``yaw_rad`` with ``+ 0.0`` added after the first element,
    in a few numpy calls instead of its dozen."""
    yaw_rad = np.asarray(yaw_rad, dtype=np.float64)
    if len(yaw_rad) > 1 and float(np.max(np.abs(np.diff(yaw_rad)))) < math.pi:
        out = yaw_rad + 0.0
        out[0] = yaw_rad[0]
        return out
    return np.asarray(np.unwrap(yaw_rad))


class TrajectoryOverlaps:
    """The overlaps of a trajectory's footprints (and of its lateral shifts) with predicted objects'.

    The pairs (time, object) where the check's box test (:func:`boxes_overlap` on the corners
    ``LowLevelCollisionCheck._ego_boxes`` and ``_boxes`` build) finds the footprints overlapping,
    without testing every pair: a pair whose circumcircles, or else whose covering discs
    (:func:`discs_apart`), are all more than ``BOUND_EPS_M`` apart cannot overlap. All shifts
    asked for at once are measured in one array pass.
    """

    def __init__(self, traj: Trajectory, times_s: FloatArray, pred: ObjectPrediction, half_length_m: FloatArray,
                 half_width_m: FloatArray, vehicle: VehicleParams, margin_m: float) -> None:
        self.traj, self.times, self.pred = traj, times_s, pred
        self.hl, self.hw = half_length_m, half_width_m
        self.e_hl, self.e_hw = 0.5 * vehicle.length_m + margin_m, 0.5 * vehicle.width_m + margin_m
        self.off = vehicle.rear_axle_to_centre_m
        self.x = np.interp(times_s, traj.t_s, traj.x_m)
        self.y = np.interp(times_s, traj.t_s, traj.y_m)
        self.reach = np.hypot(self.e_hl, self.e_hw) + np.hypot(half_length_m, half_width_m) + BOUND_EPS_M
        self._yaw: FloatArray | None = None
        self._circle0: tuple[FloatArray, FloatArray, np.ndarray, np.ndarray] | None = None

    @property
    def yaw(self) -> FloatArray:
        """The ego's headings at the check's times (computed once, when first needed)."""
        if self._yaw is None:
            self._yaw = np.interp(self.times, self.traj.t_s, unwrapped(self.traj.yaw_rad))
        return self._yaw

    def centres(self, k: np.ndarray, shift_m: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        """The ego's centres at time indices ``k``, shifted ``shift_m`` (broadcast) to the left, with the
        arithmetic of ``LowLevelCollisionCheck._ego_boxes``."""
        h = self.yaw[k]
        c, s = np.cos(h), np.sin(h)
        x, y = self.x[k] - s * shift_m, self.y[k] + c * shift_m
        return x + c * self.off, y + s * self.off

    def ego_boxes(self, k: np.ndarray, shift_m: FloatArray | float = 0.0) -> Boxes:
        """The ego's rectangles at time indices ``k`` (the circle and disc bounds' centres: the
        trajectory's own when neither shifted nor offset)."""
        if self.off == 0.0 and np.ndim(shift_m) == 0 and shift_m == 0.0:
            return Boxes(self.x[k], self.y[k], self.yaw[k], self.e_hl, self.e_hw)
        cx, cy = self.centres(k, shift_m)
        return Boxes(cx, cy, self.yaw[k], self.e_hl, self.e_hw)

    def object_boxes(self, k: np.ndarray, m: np.ndarray) -> Boxes:
        pred = self.pred
        return Boxes(pred.x[k, m], pred.y[k, m], pred.yaw[k, m], self.hl[m], self.hw[m])

    def first_overlap(self, max_tests: int = SCALAR_PAIRS) -> tuple[int, int] | EllipsisType | None:
        """The unshifted trajectory's first overlap (time index, object index) in row-major order,
        None if it has none, ``...`` when not decided here (then :meth:`pairs` decides).

        The circle bound's candidates are box-tested in order in Python floats
        (:func:`boxes_apart_scalar`), the first ``max_tests`` of them; with more candidates and
        no overlap among those, it is not decided here. A result is taken only when every separating-axis margin
        clears ``SCALAR_TOL_M``, far beyond the last-bit difference between this arithmetic and
        :func:`boxes_overlap`'s, so it is the box test's. The covering discs need not be asked:
        they only drop pairs the box test finds apart. In a conflict the first overlap is mostly
        among the first few candidates: a few tests instead of the array passes.
        """
        k, m = self._circle_pairs()
        total = len(k)
        if not total:
            return None
        for i, j in zip(k[:max_tests].tolist(), m[:max_tests].tolist(), strict=True):
            apart = boxes_apart_scalar(*self.pair_floats(i, j))
            if apart is None:
                return ...
            if not apart:
                return i, j
        return None if total <= max_tests else ...

    def pair_floats(self, k: int, m: int) -> tuple[Rect, Rect]:
        """The ego's rectangle at time index ``k`` (unshifted) and object ``m``'s, in Python floats
        (the ego's centre as :meth:`centres` places it, up to rounding)."""
        pred, h = self.pred, float(self.yaw[k])
        ego = (float(self.x[k]) + math.cos(h) * self.off, float(self.y[k]) + math.sin(h) * self.off, h,
               self.e_hl, self.e_hw)
        return ego, (float(pred.x[k, m]), float(pred.y[k, m]), float(pred.yaw[k, m]), float(self.hl[m]),
                     float(self.hw[m]))

    def _circle_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(time indices, object indices) of the unshifted trajectory's pairs within the circle
        bound, row-major (computed once, with the centres it measured from)."""
        if self._circle0 is None:
            pred = self.pred
            if self.off == 0.0:
                cx, cy = self.x, self.y
            else:
                cx, cy = self.centres(slice(None), 0.0)  # type: ignore[arg-type]
            k, m = np.nonzero(np.hypot(pred.x - cx[:, None], pred.y - cy[:, None]) <= self.reach)
            self._circle0 = (cx, cy, k, m)
        return self._circle0[2:]

    def pairs(self, shifts_m: Sequence[float]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per shift, (time indices, object indices) of the overlaps in row-major order."""
        pred, none = self.pred, np.zeros(0, dtype=np.int64)
        out: list[tuple[np.ndarray, np.ndarray]] = [(none, none)] * len(shifts_m)
        if pred.x.shape[1] == 0 or not len(shifts_m):
            return out
        shift = np.asarray(shifts_m, dtype=np.float64)
        if len(shift) == 1:
            if shift[0] == 0.0:
                k, m = self._circle_pairs()
                cx, cy = self._circle0[:2]  # type: ignore[index]
            else:
                cx, cy = self.centres(slice(None), float(shift[0]))  # type: ignore[arg-type]
                k, m = np.nonzero(np.hypot(pred.x - cx[:, None], pred.y - cy[:, None]) <= self.reach)
            ego = Boxes(cx[k], cy[k], self.yaw[k], self.e_hl, self.e_hw) if len(k) else None
            j = none
        else:
            cx, cy = self.centres(slice(None), shift[:, None])  # type: ignore[arg-type]
            gap = np.hypot(pred.x[None] - cx[:, :, None], pred.y[None] - cy[:, :, None])
            j, k, m = np.nonzero(gap <= self.reach)
            ego = Boxes(cx[j, k], cy[j, k], self.yaw[k], self.e_hl, self.e_hw) if len(k) else None
        if ego is None:
            return out
        near = ~discs_apart(ego, self.object_boxes(k, m))
        if not near.any():
            return out
        k, m = k[near], m[near]
        if len(shift) == 1:
            ex, ey = self.centres(k, float(shift[0]))
        else:
            j = j[near]
            ex, ey = self.centres(k, shift[j])
        hit = boxes_overlap(_boxes(ex, ey, self.yaw[k], self.e_hl, self.e_hw),
                            _boxes(pred.x[k, m], pred.y[k, m], pred.yaw[k, m], self.hl[m], self.hw[m]))
        if len(shifts_m) == 1:
            return [(k[hit], m[hit])]
        j, k, m = j[hit], k[hit], m[hit]
        return [(k[j == i], m[j == i]) for i in range(len(shifts_m))]


def _standing(traj: Trajectory, pose: Pose2D) -> Trajectory:
    """``traj``'s timing with the car standing at ``pose`` throughout (what stopping now would be)."""
    n = len(traj.t_s)
    return Trajectory(t_s=traj.t_s.copy(), x_m=np.full(n, pose.x_m), y_m=np.full(n, pose.y_m),
                      yaw_rad=np.full(n, pose.yaw_rad), v_mps=np.zeros(n), a_mps2=np.zeros(n),
                      curvature_1pm=np.zeros(n), gear=traj.gear, turn_signal=traj.turn_signal,
                      start_time_s=traj.start_time_s)


class _Prediction(NamedTuple):
    """The objects' predicted footprints over the check's horizon: centres and headings (T, M), half
    extents (M,), and each footprint's circumradius (M,)."""

    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    half_length_m: FloatArray
    half_width_m: FloatArray
    radius_m: FloatArray


_NO_SHIFTS = np.zeros(0)


def _f64(a: FloatArray) -> FloatArray:
    return np.asarray(a, dtype=np.float64)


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
                                     _Prediction] | None = None
        self._stops_graph: object | None = None
        self._times = np.arange(0.0, self.params.horizon_s + 1e-9, self.params.time_step_s)
        self._shifts = np.array(self.params.lateral_shifts_m, dtype=np.float64).reshape(-1)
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
        reach = np.hypot(e_hl, e_hw) + pred.radius_m + BOUND_EPS_M  # TrajectoryOverlaps' circle bound
        shifts = self.params.lateral_shifts_m if allow_shift else ()
        k, m, free = kernels.decide(x, y, yaw, params.rear_axle_to_centre_m, e_hl, e_hw, pred.x, pred.y, pred.yaw,
                                    pred.half_length_m, pred.half_width_m, reach,
                                    self._shifts if allow_shift else _NO_SHIFTS, BOUND_EPS_M)
        if k < 0:
            return "keep", traj, (None, None)
        conflict = (float(times[k]), objects[m].object_id)
        if free >= 0:
            return "shift", shifted(traj, shifts[free]), conflict
        return "stop", checker.stop_profile(traj, conflict[0]), conflict

    def _prediction(self, objects: list[TrackedObject], lanes: Mapping[int, LanePath], stations: Mapping[int, float]
                    ) -> _Prediction:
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
        hl = np.array([0.5 * o.length_m for o in objects])
        hw = np.array([0.5 * o.width_m for o in objects])
        out = _Prediction(pred.x, pred.y, pred.yaw, hl, hw, np.hypot(hl, hw))
        self._last_prediction = (key, out)
        return out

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
            left_m = cached.stations[-1] - station
            enough = left_m >= reach_m or (obj.object_id in self._cut_at_stop and left_m > CUT_PATH_RENEW_M)
            if dist <= LANE_REUSE_M and aligned and enough:
                return cached, station
        path = predicted_path(ctx.graph, obj, reach_m + LANE_REUSE_AHEAD_M)
        stations_m = cumulative_length(path)
        path = _until_stop_line(path, stops, stations_m)
        self._cut_at_stop.discard(obj.object_id)
        if len(path) < 2:
            self._lanes.pop(obj.object_id, None)
            return None
        if len(path) < len(stations_m):
            self._cut_at_stop.add(obj.object_id)
        lane = self._lanes[obj.object_id] = LanePath.of(path, stations_m[:len(path)])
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
        ego_base = (math.hypot(0.5 * v.length_m + p.object_margin_m, 0.5 * v.width_m + p.object_margin_m)
                    + max((abs(x) for x in p.lateral_shifts_m), default=0.0) + abs(v.rear_axle_to_centre_m))
        reach = np.array([(o.pose.x_m, o.pose.y_m, math.hypot(0.5 * o.length_m, 0.5 * o.width_m),
                           abs(o.speed_mps) * p.horizon_s) for o in near]).T  # x, y, radius, travel
        far = kernels.beyond_reach(np.asarray(traj.x_m, dtype=np.float64), np.asarray(traj.y_m, dtype=np.float64),
                                   ego_base, reach.copy()).tolist()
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
