"""Reeds-Shepp curves: the shortest path of a car that drives forwards and backwards.

The search calls the Reeds-Shepp distance for every node it pops, so it has to be cheap: this
module evaluates the 48 candidate words of Reeds & Shepp (1990) with the ``math`` module only
(about 10x faster per call than ``rsplan``, which also samples every candidate; the tests check
the lengths against ``rsplan`` and against OMPL's ``ReedsSheppStateSpace``). Paths are given as
segments ``(kind, signed length in units of the turning radius)``, kind ``"L"``, ``"R"`` or
``"S"``; a negative length is driven in reverse.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import FloatArray

_PI = math.pi
_HALF_PI = 0.5 * math.pi
_TWO_PI = 2.0 * math.pi
_EPS = 1e-6

Segment = tuple[str, float]
_Word = tuple[str, ...]
_Solver = Callable[[float, float, float], "tuple[float, ...] | None"]


def _mod2pi(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    wrapped = math.fmod(angle, _TWO_PI)
    if wrapped <= -_PI:
        wrapped += _TWO_PI
    elif wrapped > _PI:
        wrapped -= _TWO_PI
    return wrapped


def _polar(x: float, y: float) -> tuple[float, float]:
    return math.hypot(x, y), math.atan2(y, x)


def _tau_omega(u: float, v: float, xi: float, eta: float, phi: float) -> tuple[float, float]:
    delta = _mod2pi(u - v)
    a = math.sin(u) - math.sin(delta)
    b = math.cos(u) - math.cos(delta) - 1.0
    t1 = math.atan2(eta * a - xi * b, xi * a + eta * b)
    t2 = 2.0 * (math.cos(delta) - math.cos(v) - math.cos(u)) + 3.0
    tau = _mod2pi(t1 + _PI) if t2 < 0 else _mod2pi(t1)
    omega = _mod2pi(tau - u + v - phi)
    return tau, omega


# --- the base formulas of Reeds & Shepp (their numbering 8.1 .. 8.11) -----------------------
# Each returns the segment lengths of its base word for a goal (x, y, phi) in the start frame
# (unit turning radius), or None when the word cannot reach the goal.

def _lp_sp_lp(x: float, y: float, phi: float) -> tuple[float, ...] | None:
    u, t = _polar(x - math.sin(phi), y - 1.0 + math.cos(phi))
    if t >= -_EPS:
        v = _mod2pi(phi - t)
        if v >= -_EPS:
            return (t, u, v)
    return None


def _lp_sp_rp(x: float, y: float, phi: float) -> tuple[float, ...] | None:
    u1, t1 = _polar(x + math.sin(phi), y - 1.0 - math.cos(phi))
    u1 *= u1
    if u1 >= 4.0:
        u = math.sqrt(u1 - 4.0)
        theta = math.atan2(2.0, u)
        t = _mod2pi(t1 + theta)
        v = _mod2pi(t - phi)
        if t >= -_EPS and v >= -_EPS:
            return (t, u, v)
    return None


def _lp_rm_l(x: float, y: float, phi: float) -> tuple[float, ...] | None:
    xi = x - math.sin(phi)
    eta = y - 1.0 + math.cos(phi)
    u1, theta = _polar(xi, eta)
    if u1 <= 4.0:
        u = -2.0 * math.asin(0.25 * u1)
        t = _mod2pi(theta + 0.5 * u + _PI)
        v = _mod2pi(phi - t + u)
        if t >= -_EPS and u <= _EPS:
            return (t, u, v)
    return None


def _lp_rup_lum_rm(x: float, y: float, phi: float) -> tuple[float, ...] | None:
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho = 0.25 * (2.0 + math.hypot(xi, eta))
    if rho <= 1.0:
        u = math.acos(rho)
        t, v = _tau_omega(u, -u, xi, eta, phi)
        if t >= -_EPS and v <= _EPS:
            return (t, u, -u, v)
    return None


def _lp_rum_lum_rp(x: float, y: float, phi: float) -> tuple[float, ...] | None:
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho = (20.0 - xi * xi - eta * eta) / 16.0
    if 0.0 <= rho <= 1.0:
        u = -math.acos(rho)
        if u >= -_HALF_PI:
            t, v = _tau_omega(u, u, xi, eta, phi)
            if t >= -_EPS and v >= -_EPS:
                return (t, u, u, v)
    return None


def _lp_rm_sm_lm(x: float, y: float, phi: float) -> tuple[float, ...] | None:
    xi = x - math.sin(phi)
    eta = y - 1.0 + math.cos(phi)
    rho, theta = _polar(xi, eta)
    if rho >= 2.0:
        r = math.sqrt(rho * rho - 4.0)
        u = 2.0 - r
        t = _mod2pi(theta + math.atan2(r, -2.0))
        v = _mod2pi(phi - _HALF_PI - t)
        if t >= -_EPS and u <= _EPS and v <= _EPS:
            return (t, -_HALF_PI, u, v)
    return None


def _lp_rm_sm_rm(x: float, y: float, phi: float) -> tuple[float, ...] | None:
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho, theta = _polar(-eta, xi)
    if rho >= 2.0:
        t = theta
        u = 2.0 - rho
        v = _mod2pi(t + _HALF_PI - phi)
        if t >= -_EPS and u <= _EPS and v <= _EPS:
            return (t, -_HALF_PI, u, v)
    return None


def _lp_rm_slm_rp(x: float, y: float, phi: float) -> tuple[float, ...] | None:
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho, _theta = _polar(xi, eta)
    if rho >= 2.0:
        u = 4.0 - math.sqrt(rho * rho - 4.0)
        if u <= _EPS:
            t = _mod2pi(math.atan2((4.0 - u) * xi - 2.0 * eta, -2.0 * xi + (u - 4.0) * eta))
            v = _mod2pi(t - phi)
            if t >= -_EPS and v >= -_EPS:
                return (t, -_HALF_PI, u, -_HALF_PI, v)
    return None


# (solver, base word, whether the word is also tried on the time-reversed goal)
_BASE: tuple[tuple[_Solver, _Word, bool], ...] = (
    (_lp_sp_lp, ("L", "S", "L"), False),
    (_lp_sp_rp, ("L", "S", "R"), False),
    (_lp_rm_l, ("L", "R", "L"), True),
    (_lp_rup_lum_rm, ("L", "R", "L", "R"), False),
    (_lp_rum_lum_rp, ("L", "R", "L", "R"), False),
    (_lp_rm_sm_lm, ("L", "R", "S", "L"), True),
    (_lp_rm_sm_rm, ("L", "R", "S", "R"), True),
    (_lp_rm_slm_rp, ("L", "R", "S", "L", "R"), False),
)

_SWAP = {"L": "R", "R": "L", "S": "S"}


def _candidates(x: float, y: float, phi: float) -> list[tuple[float, list[Segment]]]:
    """All feasible words for the goal (x, y, phi) (unit radius), as (length, segments)."""
    out: list[tuple[float, list[Segment]]] = []
    xb = x * math.cos(phi) + y * math.sin(phi)
    yb = x * math.sin(phi) - y * math.cos(phi)
    for solver, word, backwards in _BASE:
        variants = [(x, y, phi, 1.0, False, False), (-x, y, -phi, -1.0, False, False),
                    (x, -y, -phi, 1.0, True, False), (-x, -y, phi, -1.0, True, False)]
        if backwards:
            variants += [(xb, yb, phi, 1.0, False, True), (-xb, yb, -phi, -1.0, False, True),
                         (xb, -yb, -phi, 1.0, True, True), (-xb, -yb, phi, -1.0, True, True)]
        for gx, gy, gphi, sign, reflect, reverse in variants:
            lengths = solver(gx, gy, gphi)
            if lengths is None:
                continue
            kinds = [_SWAP[k] if reflect else k for k in word]
            segs = [(k, sign * ln) for k, ln in zip(kinds, lengths, strict=True)]
            if reverse:
                segs.reverse()
            out.append((sum(abs(ln) for _, ln in segs), segs))
    return out


def _to_unit_frame(start: Sequence[float], goal: Sequence[float], radius_m: float) -> tuple[float, float, float]:
    dx = goal[0] - start[0]
    dy = goal[1] - start[1]
    c = math.cos(start[2])
    s = math.sin(start[2])
    return ((c * dx + s * dy) / radius_m, (-s * dx + c * dy) / radius_m, _mod2pi(goal[2] - start[2]))


def _base_lengths(x: float, y: float, phi: float) -> float:
    """Shortest total length (unit radius) without building segment lists."""
    best = math.inf
    xb = x * math.cos(phi) + y * math.sin(phi)
    yb = x * math.sin(phi) - y * math.cos(phi)
    for solver, _word, backwards in _BASE:
        for gx, gy, gphi in ((x, y, phi), (-x, y, -phi), (x, -y, -phi), (-x, -y, phi)):
            lengths = solver(gx, gy, gphi)
            if lengths is not None:
                best = min(best, sum(abs(v) for v in lengths))
        if backwards:
            for gx, gy, gphi in ((xb, yb, phi), (-xb, yb, -phi), (xb, -yb, -phi), (-xb, -yb, phi)):
                lengths = solver(gx, gy, gphi)
                if lengths is not None:
                    best = min(best, sum(abs(v) for v in lengths))
    return best


def reeds_shepp_length(start: Sequence[float], goal: Sequence[float], radius_m: float) -> float:
    """Length in metres of the shortest Reeds-Shepp path from ``start`` to ``goal`` (x, y, yaw)."""
    x, y, phi = _to_unit_frame(start, goal, radius_m)
    return _base_lengths(x, y, phi) * radius_m


@dataclass(frozen=True, slots=True)
class ReedsSheppPath:
    """The shortest Reeds-Shepp path: segments in metres, signed by driving direction."""

    segments: tuple[Segment, ...]
    radius_m: float

    @property
    def length_m(self) -> float:
        return sum(abs(ln) for _, ln in self.segments)

    @property
    def direction_changes(self) -> int:
        signs = [1 if ln > 0 else -1 for _, ln in self.segments if abs(ln) > 1e-9]
        return sum(1 for a, b in itertools.pairwise(signs) if a != b)

    def obeys(self, first_dir: int | None, final_dir: int | None, min_run_m: float = 0.0) -> bool:
        """Whether the path starts in gear ``first_dir`` and ends in ``final_dir`` (None: either),
        each for at least ``min_run_m``: a 1 cm reverse sliver must not count as backing out."""
        for wanted, segs in ((first_dir, self.segments), (final_dir, self.segments[::-1])):
            if wanted is None:
                continue
            run = 0.0
            for _kind, ln in segs:
                if math.copysign(1, ln) != wanted:
                    break
                run += abs(ln)
            if run < min_run_m or run == 0.0:
                return False
        return True


def reeds_shepp_path(start: Sequence[float], goal: Sequence[float], radius_m: float) -> ReedsSheppPath:
    """The shortest Reeds-Shepp path (segment lengths in metres)."""
    x, y, phi = _to_unit_frame(start, goal, radius_m)
    best_len, best = min(_candidates(x, y, phi), key=lambda c: c[0])
    del best_len
    segs = tuple((k, ln * radius_m) for k, ln in best if abs(ln) > 1e-9)
    return ReedsSheppPath(segments=segs, radius_m=radius_m)


def reeds_shepp_paths(start: Sequence[float], goal: Sequence[float], radius_m: float) -> list[ReedsSheppPath]:
    """Every feasible Reeds-Shepp word from ``start`` to ``goal``, shortest first, duplicates dropped.

    The shortest word may be blocked, or break a gear rule (reverse out of a spot, forward into
    one), while the second or third is free and obeys it; trying them costs microseconds, a
    search costs milliseconds.
    """
    x, y, phi = _to_unit_frame(start, goal, radius_m)
    out: list[ReedsSheppPath] = []
    seen: set[tuple[tuple[str, int], ...]] = set()
    for _length, segs in sorted(_candidates(x, y, phi), key=lambda c: c[0]):
        kept = tuple((k, ln * radius_m) for k, ln in segs if abs(ln) > 1e-9)
        key = tuple((k, round(ln * 1e4)) for k, ln in kept)
        if kept and key not in seen:
            seen.add(key)
            out.append(ReedsSheppPath(segments=kept, radius_m=radius_m))
    return out


def sample_path(start: Sequence[float], path: ReedsSheppPath, spacing_m: float) -> tuple[FloatArray, FloatArray]:
    """Poses along ``path`` every ``spacing_m`` or less (segment ends included).

    Returns ``(poses (N, 3), direction (N,))`` where ``direction[i]`` is +1/-1, the gear used to
    arrive at pose i (``direction[0]`` is the gear of the first segment).
    """
    x, y, yaw = float(start[0]), float(start[1]), float(start[2])
    parts: list[FloatArray] = [np.array([[x, y, yaw]])]
    dir_parts: list[FloatArray] = []
    for kind, length in path.segments:
        kappa = 0.0 if kind == "S" else (1.0 / path.radius_m if kind == "L" else -1.0 / path.radius_m)
        n = max(1, math.ceil(abs(length) / spacing_m - 1e-9))
        seg = arc_poses(x, y, yaw, kappa, np.linspace(0.0, length, n + 1)[1:])
        parts.append(seg)
        dir_parts.append(np.full(n, 1.0 if length > 0 else -1.0))
        x, y, yaw = float(seg[-1, 0]), float(seg[-1, 1]), float(seg[-1, 2])
    poses = np.concatenate(parts)
    first = dir_parts[0][:1] if dir_parts else np.ones(1)
    direction = np.concatenate([first, *dir_parts])
    return poses, direction


def arc_poses(x: float, y: float, yaw: float, curvature_1pm: float, s_m: FloatArray) -> FloatArray:
    """Poses after driving signed arc lengths ``s_m`` with constant curvature from (x, y, yaw)."""
    s = np.asarray(s_m, dtype=np.float64)
    if abs(curvature_1pm) < 1e-12:
        return np.column_stack([x + s * math.cos(yaw), y + s * math.sin(yaw), np.full_like(s, yaw)])
    heading = yaw + curvature_1pm * s
    return np.column_stack([
        x + (np.sin(heading) - math.sin(yaw)) / curvature_1pm,
        y - (np.cos(heading) - math.cos(yaw)) / curvature_1pm,
        heading,
    ])
