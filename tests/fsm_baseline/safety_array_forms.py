"""The array form of the collision check's decision, which ``fsm_baseline.safety_kernels.decide`` replaced.

Kept unchanged from ``fsm_baseline/safety.py`` as the reference the compiled decision is tested
against (``tests/fsm_baseline/test_safety_kernels.py``): :class:`TrajectoryOverlaps` finds the
overlaps of a trajectory's footprints (and of its lateral shifts) with the predicted objects' by
the check's own box test, after the circle and covering-disc bounds; :func:`decision` is the
stage's decision taken with it, as ``CollisionCheckStage._decide`` took it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import EllipsisType
from typing import NamedTuple

import numpy as np

from annieway_gym.types import Trajectory
from annieway_gym.world.geometry import FloatArray
from fsm_baseline.planning.collision_check import _boxes, boxes_overlap
from fsm_baseline.planning.params import VehicleParams
from fsm_baseline.safety import BOUND_EPS_M, ObjectPrediction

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


def decision(traj: Trajectory, times_s: FloatArray, pred: ObjectPrediction, half_length_m: FloatArray,
             half_width_m: FloatArray, vehicle: VehicleParams, margin_m: float, shifts_m: Sequence[float]
             ) -> tuple[int, int, int]:
    """``(time index, object index, shift index)`` of the stage's decision in the array form: -1s for
    keep; the first overlap and the first free shift of ``shifts_m`` (-1: a stop)."""
    scene = TrajectoryOverlaps(traj, times_s, pred, half_length_m, half_width_m, vehicle, margin_m)
    first = scene.first_overlap()
    if first is None:
        return -1, -1, -1
    if first is not ...:
        if not shifts_m or survives_shifts_scalar(*scene.pair_floats(*first), max(abs(d) for d in shifts_m)):
            return first[0], first[1], -1
    k, m = scene.pairs((0.0,))[0]
    if not len(k):
        return -1, -1, -1
    if shifts_m and not overlap_survives_shifts(scene.ego_boxes(k), scene.object_boxes(k, m),
                                                max(abs(d) for d in shifts_m)):
        for n, (k_shifted, _) in enumerate(scene.pairs(shifts_m)):
            if not len(k_shifted):
                return int(k[0]), int(m[0]), n
    return int(k[0]), int(m[0]), -1
