"""From a searched path (poses + gear per pose) to the ``Trajectory`` segments the controller tracks.

A path with cusps becomes one trajectory per gear; each segment starts and ends at standstill
(the car stops at every cusp to change gear). Segments are smoothed first — a few
fourth-difference passes with the ends and cusps held — and the smoothing is undone step by step wherever it would
make the footprint collide, so the smoothed path is collision-free under the same checker.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from annieway_gym.types import FloatArray, Gear, Trajectory
from fsm_baseline.planning.footprint import FootprintChecker
from fsm_baseline.planning.params import SpeedParams

MIN_SEGMENT_LENGTH_M = 0.01
GEAR_CHANGE_DWELL_S = 1.0
SMOOTHING_RAMP_SAMPLES = 10.0
# a smoothed pose this close to a pose found free (per coordinate; the footprint moves by at most
# about 5 micrometres) is not checked again: the checker's inflation keeps a 5 cm safety margin
UNMOVED_POSITION_M = 1e-6
UNMOVED_HEADING_RAD = 1e-6


@dataclass(frozen=True)
class PathSegment:
    """Poses (N, 3) of rear-axle x, y, yaw driven in one gear (``direction`` +1 forward, -1 reverse)."""

    poses: FloatArray
    direction: int

    @property
    def gear(self) -> Gear:
        return Gear.DRIVE if self.direction > 0 else Gear.REVERSE

    @property
    def length_m(self) -> float:
        x, y = self.poses[:, 0], self.poses[:, 1]
        return float(np.sum(np.hypot(x[1:] - x[:-1], y[1:] - y[:-1])))


def split_at_cusps(poses: FloatArray, directions: FloatArray) -> list[PathSegment]:
    """Cut a path where the gear changes; the cusp pose ends one segment and starts the next.

    Segments shorter than :data:`MIN_SEGMENT_LENGTH_M` are dropped (a numerical artefact).
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    directions = np.asarray(directions, dtype=np.float64).ravel()
    if poses.shape[0] < 2:
        return []
    out: list[PathSegment] = []
    begin = 0
    # segment ends: every pose after which the gear changes, and the last pose
    n = poses.shape[0]
    ends = np.flatnonzero(directions[2:] != directions[1:-1]) + 1
    for i in [*ends.tolist(), n - 1]:
        seg = PathSegment(poses[begin: i + 1].copy(), 1 if directions[i] >= 0 else -1)
        if seg.length_m >= MIN_SEGMENT_LENGTH_M:
            if out and out[-1].direction == seg.direction:  # a dropped sliver between two equal gears
                out[-1] = PathSegment(np.vstack([out[-1].poses, seg.poses[1:]]), seg.direction)
            else:
                out.append(seg)
        begin = i
    return out


def _headings(xy: FloatArray, direction: int, yaw_start: float, yaw_end: float) -> FloatArray:
    d = np.diff(xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0]) + (0.0 if direction > 0 else math.pi)
    mid = np.empty(xy.shape[0])
    mid[0] = yaw_start
    mid[-1] = yaw_end
    if xy.shape[0] > 2:
        a, b = yaw[:-1], yaw[1:]
        mid[1:-1] = a + 0.5 * np.angle(np.exp(1j * (b - a)))
    return np.unwrap(mid)


def smoothing_levels(iterations: int) -> list[int]:
    """The pass counts tried by :func:`smooth_segment`, smallest first: ``iterations`` halved
    down to one pass (60 -> 1, 3, 7, 15, 30, 60)."""
    levels: list[int] = []
    while iterations > 0:
        levels.append(iterations)
        iterations //= 2
    return levels[::-1]


def smooth_segment(seg: PathSegment, checker: FootprintChecker | None, iterations: int,
                   weight: float, max_curvature_1pm: float = math.inf) -> PathSegment:
    """Fourth-difference smoothing: it evens out curvature jumps between primitives but leaves
    constant-curvature arcs (and so the turning limit) alone, unlike Laplacian smoothing, which
    tightens arcs. The ends are held (ramped weight); undone where it would collide.

    The passes run once, keeping the positions after 1, 3, 7, 15, 30 and ``iterations`` passes
    (see :func:`smoothing_levels`); the largest level whose result keeps the curvature within 2 %
    of the limit (or no worse than the unsmoothed segment's) and is collision-free is returned,
    the segment itself when none is. This is what smoothing from scratch at each level, largest
    first, gives, for about half the passes.
    """
    return smooth_path([seg], checker, iterations, weight, max_curvature_1pm)[0]


def smooth_path(segments: Sequence[PathSegment], checker: FootprintChecker | None, iterations: int = 60,
                weight: float = 0.05, max_curvature_1pm: float = math.inf,
                segments_free: bool = False) -> list[PathSegment]:
    """Smooth every gear segment (see :func:`smooth_segment`); curvature kept within 2 % of the limit.

    The passes run on all segments at once, laid end to end in one array: a segment's first and
    last two poses have weight zero and every other pose's 5-point stencil stays inside its own
    segment, so each segment gets exactly what smoothing it alone gives.

    ``segments_free``: every pose of ``segments`` is already known to be free under ``checker``
    (a searched path on the same checker). Then a smoothed level is checked only at the poses that
    moved by more than :data:`UNMOVED_POSITION_M` or turned by more than :data:`UNMOVED_HEADING_RAD`
    (on a long Reeds-Shepp segment, the few around each arc / straight junction); the others are
    within a micrometre of a pose the checker found free, well inside its safety margin.
    """
    out = list(segments)
    todo = [k for k, seg in enumerate(segments) if seg.poses.shape[0] >= 6] if iterations > 0 else []
    if not todo:
        return out
    ramps = []
    for k in todo:
        n = segments[k].poses.shape[0]
        # the weight ramps up from zero over the first and last metre, so the end poses and their
        # headings (cusps, the goal) stay as searched and no curvature kink appears next to them
        rank = np.minimum(np.arange(n), np.arange(n)[::-1]).astype(np.float64)
        ramp = np.clip((rank - 1.0) / SMOOTHING_RAMP_SAMPLES, 0.0, 1.0) * min(weight, 1.0 / 16.0)
        ramp[:2] = ramp[-2:] = 0.0
        ramps.append(ramp)
    # x + iy as one complex array; the fourth difference as four differences
    z = np.concatenate([segments[k].poses[:, 0] + 1j * segments[k].poses[:, 1] for k in todo])
    ramp_c = np.concatenate(ramps)[2:-2]
    inner = z[2:-2]
    snapshots: list[npt.NDArray[np.complex128]] = []
    done = 0
    sub = np.subtract
    for level in smoothing_levels(iterations):
        for _ in range(level - done):
            # np.diff(z, 4), written out (its Python wrapper is a fifth of a pass)
            d = sub(z[1:], z[:-1])
            d = sub(d[1:], d[:-1])
            d = sub(d[1:], d[:-1])
            d = sub(d[1:], d[:-1])
            d *= ramp_c
            inner -= d
        done = level
        snapshots.append(z.copy())
    levels = np.stack(snapshots[::-1])  # largest level first
    begin = 0
    picks: list[_LevelPick] = []
    for k in todo:
        n = segments[k].poses.shape[0]
        picks.append(_LevelPick(segments[k], levels[:, begin: begin + n], max_curvature_1pm, segments_free))
        begin += n
    # every segment's first candidate level in one check, then (rarely) the next levels one by one
    first = [pick.next_poses() for pick in picks]
    verdicts = _checks(checker, [pick.to_check(poses) for pick, poses in zip(picks, first, strict=True)])
    for k, pick, poses, ok in zip(todo, picks, first, verdicts, strict=True):
        while poses is not None and not ok:
            poses = pick.next_poses()
            ok = poses is not None and _checks(checker, [pick.to_check(poses)])[0]
        out[k] = pick.seg if poses is None else PathSegment(poses, pick.seg.direction)
    return out


class _LevelPick:
    """The rows of ``levels`` (smoothed positions of ``seg``, largest level first) within the
    curvature limit, one by one with headings; the first collision-free one is the segment's
    smoothed result (``seg`` itself when there is none). ``seg_free``: ``seg`` is known to be
    free, so only the poses that moved are checked."""

    def __init__(self, seg: PathSegment, levels: npt.NDArray[np.complex128], max_curvature_1pm: float,
                 seg_free: bool) -> None:
        self.seg, self.levels, self.seg_free = seg, levels, seg_free
        kappa_limit = max(max_curvature_1pm * 1.02, float(np.max(_seg_curvature(seg))))
        self.mid, kappa_max = _headings_and_curvature(levels, seg.direction, float(seg.poses[0, 2]),
                                                      float(seg.poses[-1, 2]))
        self.rows = np.flatnonzero(kappa_max <= kappa_limit).tolist()

    def next_poses(self) -> FloatArray | None:
        if not self.rows:
            return None
        r = self.rows.pop(0)
        return np.column_stack([self.levels[r].real, self.levels[r].imag, np.unwrap(self.mid[r])])

    def to_check(self, poses: FloatArray | None) -> FloatArray:
        if poses is None:
            return np.zeros((0, 3))
        return poses[_moved(self.seg.poses, poses)] if self.seg_free else poses


def _checks(checker: FootprintChecker | None, poses: list[FloatArray]) -> list[bool]:
    """Whether each of ``poses`` is entirely free, all in one call of the checker."""
    if checker is None:
        return [True] * len(poses)
    sizes = np.array([p.shape[0] for p in poses])
    if not sizes.sum():
        return [True] * len(poses)
    blocked = np.concatenate([[0], np.cumsum(~checker.free(np.concatenate(poses)))])
    ends = np.cumsum(sizes)
    return (blocked[ends] == blocked[ends - sizes]).tolist()


def _moved(before: FloatArray, after: FloatArray) -> npt.NDArray[np.bool_]:
    """Which poses of ``after`` are more than :data:`UNMOVED_POSITION_M` / :data:`UNMOVED_HEADING_RAD`
    from the same pose of ``before``."""
    turn = after[:, 2] - before[:, 2]
    turn -= 2.0 * math.pi * np.rint(turn / (2.0 * math.pi))
    return np.asarray((np.abs(after[:, 0] - before[:, 0]) > UNMOVED_POSITION_M)
                      | (np.abs(after[:, 1] - before[:, 1]) > UNMOVED_POSITION_M)
                      | (np.abs(turn) > UNMOVED_HEADING_RAD))


def _headings_and_curvature(z: npt.NDArray[np.complex128], direction: int, yaw0: float,
                            yaw1: float) -> tuple[FloatArray, FloatArray]:
    """For positions ``z`` (L, N) (x + iy, one path per row): the headings :func:`_headings` gives
    each row (ends held at ``yaw0``, ``yaw1``) before unwrapping (``np.unwrap`` of a row gives
    them), and each row's largest curvature |dyaw| / ds. The heading steps are wrapped into
    [-pi, pi] as ``np.unwrap`` would, so no row is unwrapped here."""
    dz = z[:, 1:] - z[:, :-1]  # np.diff(z, axis=1) without its Python wrapper
    chord = np.arctan2(dz.imag, dz.real) + (0.0 if direction > 0 else math.pi)
    mid = np.empty(z.shape)
    mid[:, 0] = yaw0
    mid[:, -1] = yaw1
    if z.shape[1] > 2:
        a, b = chord[:, :-1], chord[:, 1:]
        mid[:, 1:-1] = a + 0.5 * np.angle(np.exp(1j * (b - a)))
    ds = np.hypot(dz.real, dz.imag)
    return mid, np.max(_wrapped_step(mid[:, 1:] - mid[:, :-1]) / np.maximum(ds, 1e-9), axis=1)


def _wrapped_step(step: FloatArray) -> FloatArray:
    """|step| of headings after ``np.unwrap``: steps of at least pi are taken modulo 2 pi."""
    a = np.abs(step)
    big = a >= math.pi
    if np.any(big):
        a[big] = np.abs(np.mod(step[big] + math.pi, 2.0 * math.pi) - math.pi)
    return a


def _seg_curvature(seg: PathSegment) -> FloatArray:
    x, y = seg.poses[:, 0], seg.poses[:, 1]
    ds = np.hypot(x[1:] - x[:-1], y[1:] - y[:-1])
    yaw = seg.poses[:, 2]
    return np.asarray(_wrapped_step(yaw[1:] - yaw[:-1]) / np.maximum(ds, 1e-9))


def _speed_profile(ds: FloatArray, curvature: FloatArray, v_max: float, speed: SpeedParams,
                   initial_speed_mps: float) -> FloatArray:
    """Speed limit per pose under the lateral-acceleration, acceleration and deceleration limits.

    The forward pass v_i^2 = min(lim_i^2, v_{i-1}^2 + 2 a ds) has the closed form
    v_i^2 = min_{j <= i}(lim_j^2 + 2 a (s_i - s_j)), a running minimum (no Python loop); the
    backward pass likewise.
    """
    n = curvature.size
    limit = np.minimum(v_max, np.sqrt(speed.max_lateral_accel_mps2 / np.maximum(np.abs(curvature), 1e-6)))
    v2 = limit * limit
    v2[0] = min(initial_speed_mps, v_max) ** 2
    v2[-1] = 0.0
    if n < 2:
        return np.sqrt(v2)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    up = 2.0 * speed.max_accel_mps2 * s
    v2 = np.minimum(v2, np.minimum.accumulate(v2 - up) + up)
    down = 2.0 * speed.max_decel_mps2 * (s[-1] - s)
    v2 = np.minimum(v2, (np.minimum.accumulate((v2 - down)[::-1]) + down[::-1])[::-1])
    return np.asarray(np.sqrt(np.maximum(v2, 0.0)))


def segment_trajectory(seg: PathSegment, speed: SpeedParams, start_time_s: float = 0.0,
                       initial_speed_mps: float = 0.0) -> Trajectory:
    """One gear segment as a trajectory: trapezoidal speed, stopping at its end.

    ``curvature_1pm`` is the steering curvature of the bicycle model (yaw rate = curvature x signed
    speed), so a left-steered reverse arc has positive curvature, as in forward.
    """
    poses = seg.poses
    x, y = poses[:, 0], poses[:, 1]
    ds = np.hypot(x[1:] - x[:-1], y[1:] - y[:-1])
    yaw = np.unwrap(poses[:, 2])
    dyaw = yaw[1:] - yaw[:-1]
    kappa_steps = np.where(ds > 1e-9, dyaw / np.maximum(ds, 1e-9), 0.0) * seg.direction
    curvature = np.empty(poses.shape[0])
    curvature[:-1] = kappa_steps
    curvature[-1] = kappa_steps[-1] if kappa_steps.size else 0.0
    v_max = speed.max_forward_speed_mps if seg.direction > 0 else speed.max_reverse_speed_mps
    v = _speed_profile(ds, curvature, v_max, speed, initial_speed_mps)
    avg = 0.5 * (v[:-1] + v[1:])
    dt = np.where(avg > 1e-3, ds / np.maximum(avg, 1e-3), np.maximum(ds / 1e-1, 1e-3))
    dt = np.maximum(dt, 1e-4)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    a = np.empty_like(v)
    a[:-1] = (v[1:] - v[:-1]) / dt
    a[-1] = a[-2] if a.size > 1 else 0.0
    return Trajectory(t, poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy(), v, a, curvature,
                      gear=seg.gear, start_time_s=start_time_s)


def segments_to_trajectories(segments: Sequence[PathSegment], speed: SpeedParams, start_time_s: float = 0.0,
                             initial_speed_mps: float = 0.0,
                             gear_change_dwell_s: float = GEAR_CHANGE_DWELL_S) -> list[Trajectory]:
    """One trajectory per gear segment, chained in time with a dwell at every cusp."""
    out: list[Trajectory] = []
    t0 = start_time_s
    for k, seg in enumerate(segments):
        traj = segment_trajectory(seg, speed, t0, initial_speed_mps if k == 0 else 0.0)
        out.append(traj)
        t0 = traj.start_time_s + float(traj.t_s[-1]) + gear_change_dwell_s
    return out


def trajectories_direction_changes(trajectories: Sequence[Trajectory]) -> int:
    """Number of gear changes between consecutive trajectory segments."""
    return sum(1 for a, b in itertools.pairwise(trajectories) if a.gear != b.gear)
