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
import numpy.typing as npt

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


def _variant_shortest(x: float, y: float, phi: float, sphi: float, cphi: float, all_bases: bool) -> float:
    """The shortest of the base words for one variant of the goal (``sphi``, ``cphi``: sine and
    cosine of ``phi``), only those also tried time-reversed unless ``all_bases``: the formulas of
    the base solvers above, inlined, with their common terms computed once (same arithmetic, so
    the same lengths)."""
    # terms of the words through the circle left of the start (L S L, L R L, L R S L) and right
    # of it (L S R, L R L R, L R S R, L R S L R)
    xi_a, eta_a = x - sphi, y - 1.0 + cphi
    rho_a, theta_a = math.hypot(xi_a, eta_a), math.atan2(eta_a, xi_a)
    xi_b, eta_b = x + sphi, y - 1.0 - cphi
    rho_b = math.hypot(xi_b, eta_b)
    best = _reversible_bases(phi, rho_a, theta_a, xi_b, eta_b)
    if all_bases:
        best = min(best, _other_bases(phi, rho_a, theta_a, xi_b, eta_b, rho_b))
    return best


def _reversible_bases(phi: float, rho_a: float, theta_a: float, xi_b: float, eta_b: float) -> float:
    """L R L, L R S L, L R S R (the bases also tried on the time-reversed goal)."""
    best = math.inf
    if rho_a <= 4.0:  # L+ R- L
        u = -2.0 * math.asin(0.25 * rho_a)
        t = _mod2pi(theta_a + 0.5 * u + _PI)
        v = _mod2pi(phi - t + u)
        if t >= -_EPS and u <= _EPS:
            best = min(best, abs(t) + abs(u) + abs(v))
    if rho_a >= 2.0:  # L+ R- S- L-
        r = math.sqrt(rho_a * rho_a - 4.0)
        u = 2.0 - r
        t = _mod2pi(theta_a + math.atan2(r, -2.0))
        v = _mod2pi(phi - _HALF_PI - t)
        if t >= -_EPS and u <= _EPS and v <= _EPS:
            best = min(best, abs(t) + abs(-_HALF_PI) + abs(u) + abs(v))
    rho, t = _polar(-eta_b, xi_b)  # L+ R- S- R-
    if rho >= 2.0:
        u = 2.0 - rho
        v = _mod2pi(t + _HALF_PI - phi)
        if t >= -_EPS and u <= _EPS and v <= _EPS:
            best = min(best, abs(t) + abs(-_HALF_PI) + abs(u) + abs(v))
    return best


def _other_bases(phi: float, rho_a: float, theta_a: float, xi_b: float, eta_b: float, rho_b: float) -> float:
    """L S L, L S R, L R L R (both forms), L R S L R."""
    best = math.inf
    t = theta_a  # L+ S+ L+
    if t >= -_EPS:
        v = _mod2pi(phi - t)
        if v >= -_EPS:
            best = min(best, abs(t) + abs(rho_a) + abs(v))
    u1 = rho_b * rho_b  # L+ S+ R+
    if u1 >= 4.0:
        u = math.sqrt(u1 - 4.0)
        t = _mod2pi(math.atan2(eta_b, xi_b) + math.atan2(2.0, u))
        v = _mod2pi(t - phi)
        if t >= -_EPS and v >= -_EPS:
            best = min(best, abs(t) + abs(u) + abs(v))
    rho = 0.25 * (2.0 + rho_b)  # L+ R+ L- R-
    if rho <= 1.0:
        u = math.acos(rho)
        t, v = _tau_omega(u, -u, xi_b, eta_b, phi)
        if t >= -_EPS and v <= _EPS:
            best = min(best, abs(t) + abs(u) + abs(-u) + abs(v))
    rho = (20.0 - xi_b * xi_b - eta_b * eta_b) / 16.0  # L+ R- L- R+
    if 0.0 <= rho <= 1.0:
        u = -math.acos(rho)
        if u >= -_HALF_PI:
            t, v = _tau_omega(u, u, xi_b, eta_b, phi)
            if t >= -_EPS and v >= -_EPS:
                best = min(best, abs(t) + abs(u) + abs(u) + abs(v))
    if rho_b >= 2.0:  # L+ R- S- L- R+
        u = 4.0 - math.sqrt(rho_b * rho_b - 4.0)
        if u <= _EPS:
            t = _mod2pi(math.atan2((4.0 - u) * xi_b - 2.0 * eta_b, -2.0 * xi_b + (u - 4.0) * eta_b))
            v = _mod2pi(t - phi)
            if t >= -_EPS and v >= -_EPS:
                best = min(best, abs(t) + abs(-_HALF_PI) + abs(u) + abs(-_HALF_PI) + abs(v))
    return best


def _shortest_unit(x: float, y: float, phi: float) -> float:
    """:func:`_base_lengths` with the per-variant work shared (see :func:`_variant_shortest`)."""
    sp, cp = math.sin(phi), math.cos(phi)
    sm, cm = math.sin(-phi), math.cos(-phi)
    xb = x * cp + y * sp
    yb = x * sp - y * cp
    return min(_variant_shortest(x, y, phi, sp, cp, True), _variant_shortest(-x, y, -phi, sm, cm, True),
               _variant_shortest(x, -y, -phi, sm, cm, True), _variant_shortest(-x, -y, phi, sp, cp, True),
               _variant_shortest(xb, yb, phi, sp, cp, False), _variant_shortest(-xb, yb, -phi, sm, cm, False),
               _variant_shortest(xb, -yb, -phi, sm, cm, False), _variant_shortest(-xb, -yb, phi, sp, cp, False))


def reeds_shepp_length(start: Sequence[float], goal: Sequence[float], radius_m: float) -> float:
    """Length in metres of the shortest Reeds-Shepp path from ``start`` to ``goal`` (x, y, yaw)."""
    x, y, phi = _to_unit_frame(start, goal, radius_m)
    return _shortest_unit(x, y, phi) * radius_m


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
    arrive at pose i (``direction[0]`` is the gear of the first segment). The segment start poses
    are chained in scalar arithmetic and all samples computed in one vectorised pass.
    """
    x, y, yaw = float(start[0]), float(start[1]), float(start[2])
    segs = path.segments
    if not segs:
        return np.array([[x, y, yaw]]), np.ones(1)
    m = len(segs)
    rows: list[tuple[float, float, float, float, float]] = []
    ns: list[int] = []
    for kind, ln in segs:
        kap = 0.0 if kind == "S" else (1.0 / path.radius_m if kind == "L" else -1.0 / path.radius_m)
        rows.append((x, y, yaw, kap, ln))
        ns.append(max(1, math.ceil(abs(ln) / spacing_m - 1e-9)))
        if kap == 0.0:
            x, y = x + ln * math.cos(yaw), y + ln * math.sin(yaw)
        else:
            heading = yaw + kap * ln
            x, y = x + (math.sin(heading) - math.sin(yaw)) / kap, y - (math.cos(heading) - math.cos(yaw)) / kap
            yaw = heading
    x0, y0, yaw0, kappa, length = np.array(rows).T
    counts = np.array(ns, dtype=np.intp)
    seg = np.repeat(np.arange(m), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    step = np.arange(seg.size) - first[seg] + 1
    s = length[seg] * step / counts[seg]
    k_s, yaw_s = kappa[seg], yaw0[seg]
    straight = k_s == 0.0
    safe = np.where(straight, 1.0, k_s)
    heading = yaw_s + k_s * s
    poses = np.empty((seg.size + 1, 3))
    poses[0] = (float(start[0]), float(start[1]), float(start[2]))
    poses[1:, 0] = x0[seg] + np.where(straight, s * np.cos(yaw_s), (np.sin(heading) - np.sin(yaw_s)) / safe)
    poses[1:, 1] = y0[seg] + np.where(straight, s * np.sin(yaw_s), -(np.cos(heading) - np.cos(yaw_s)) / safe)
    poses[1:, 2] = heading
    gear = np.where(length > 0, 1.0, -1.0)
    direction = np.concatenate([gear[:1], gear[seg]])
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


# --- many start/goal pairs at once ------------------------------------------------------------
# The same 48 words as :func:`_candidates`, in the same order, evaluated with numpy for N pairs:
# the candidates before the search and the shortcut pass ask for the words between one pose and
# many others, where one vectorised evaluation replaces dozens of scalar ones.

_BoolArr = np.ndarray


def _vmod2pi(angle: FloatArray) -> FloatArray:
    """Wrap to (-pi, pi], as :func:`_mod2pi` (the two corrections in place, on the elements that
    need them: the same values as two ``np.where``)."""
    wrapped = np.fmod(angle, _TWO_PI)
    np.add(wrapped, _TWO_PI, out=wrapped, where=wrapped <= -_PI)
    np.subtract(wrapped, _TWO_PI, out=wrapped, where=wrapped > _PI)
    return wrapped


def _vtau_omega(u: FloatArray, v: FloatArray, xi: FloatArray, eta: FloatArray,
                phi: FloatArray) -> tuple[FloatArray, FloatArray]:
    delta = _vmod2pi(u - v)
    a = np.sin(u) - np.sin(delta)
    b = np.cos(u) - np.cos(delta) - 1.0
    t1 = np.arctan2(eta * a - xi * b, xi * a + eta * b)
    t2 = 2.0 * (np.cos(delta) - np.cos(v) - np.cos(u)) + 3.0
    tau = np.where(t2 < 0, _vmod2pi(t1 + _PI), _vmod2pi(t1))
    return tau, _vmod2pi(tau - u + v - phi)


@dataclass(frozen=True, slots=True)
class _Shared:
    """What several base formulas compute from the goal variants (x, y, phi): the points
    (x - sin phi, y - 1 + cos phi) ("minus") and (x + sin phi, y - 1 - cos phi) ("plus") with the
    minus point's polar coordinates and the plus point's norm; each formula takes the first
    ``len(x)`` elements (the same values, computed once for all)."""

    phi: FloatArray
    xm: FloatArray
    em: FloatArray
    xp: FloatArray
    ep: FloatArray
    rho_m: FloatArray
    theta_m: FloatArray
    rho_p: FloatArray

    @staticmethod
    def of(x: FloatArray, y: FloatArray, phi: FloatArray) -> _Shared:
        sphi, cphi = np.sin(phi), np.cos(phi)
        ym1 = y - 1.0
        xm, em = x - sphi, ym1 + cphi
        xp, ep = x + sphi, ym1 - cphi
        return _Shared(phi, xm, em, xp, ep, np.hypot(xm, em), np.arctan2(em, xm), np.hypot(xp, ep))


def _v_lp_sp_lp(m: int, c: _Shared) -> tuple[_BoolArr, tuple[FloatArray, ...]]:
    u, t = c.rho_m[:m], c.theta_m[:m]
    v = _vmod2pi(c.phi[:m] - t)
    return (t >= -_EPS) & (v >= -_EPS), (t, u, v)


def _v_lp_sp_rp(m: int, c: _Shared) -> tuple[_BoolArr, tuple[FloatArray, ...]]:
    u1 = c.rho_p[:m] ** 2
    t1 = np.arctan2(c.ep[:m], c.xp[:m])
    ok = u1 >= 4.0
    u = np.sqrt(np.where(ok, u1 - 4.0, 0.0))
    t = _vmod2pi(t1 + np.arctan2(2.0, u))
    v = _vmod2pi(t - c.phi[:m])
    return ok & (t >= -_EPS) & (v >= -_EPS), (t, u, v)


def _v_lp_rm_l(m: int, c: _Shared) -> tuple[_BoolArr, tuple[FloatArray, ...]]:
    u1, theta = c.rho_m[:m], c.theta_m[:m]
    ok = u1 <= 4.0
    u = -2.0 * np.arcsin(0.25 * np.minimum(u1, 4.0))
    t = _vmod2pi(theta + 0.5 * u + _PI)
    v = _vmod2pi(c.phi[:m] - t + u)
    return ok & (t >= -_EPS) & (u <= _EPS), (t, u, v)


def _v_lp_rup_lum_rm(m: int, c: _Shared) -> tuple[_BoolArr, tuple[FloatArray, ...]]:
    rho = 0.25 * (2.0 + c.rho_p[:m])
    ok = rho <= 1.0
    u = np.arccos(np.minimum(rho, 1.0))
    t, v = _vtau_omega(u, -u, c.xp[:m], c.ep[:m], c.phi[:m])
    return ok & (t >= -_EPS) & (v <= _EPS), (t, u, -u, v)


def _v_lp_rum_lum_rp(m: int, c: _Shared) -> tuple[_BoolArr, tuple[FloatArray, ...]]:
    xi, eta = c.xp[:m], c.ep[:m]
    rho = (20.0 - xi * xi - eta * eta) / 16.0
    ok = (rho >= 0.0) & (rho <= 1.0)
    u = -np.arccos(np.minimum(np.maximum(rho, 0.0), 1.0))  # np.clip(rho, 0, 1)
    ok &= u >= -_HALF_PI
    t, v = _vtau_omega(u, u, xi, eta, c.phi[:m])
    return ok & (t >= -_EPS) & (v >= -_EPS), (t, u, u, v)


def _v_lp_rm_sm_lm(m: int, c: _Shared) -> tuple[_BoolArr, tuple[FloatArray, ...]]:
    rho, theta = c.rho_m[:m], c.theta_m[:m]
    ok = rho >= 2.0
    r = np.sqrt(np.where(ok, rho * rho - 4.0, 0.0))
    u = 2.0 - r
    t = _vmod2pi(theta + np.arctan2(r, -2.0))
    v = _vmod2pi(c.phi[:m] - _HALF_PI - t)
    return ok & (t >= -_EPS) & (u <= _EPS) & (v <= _EPS), (t, np.full_like(t, -_HALF_PI), u, v)


def _v_lp_rm_sm_rm(m: int, c: _Shared) -> tuple[_BoolArr, tuple[FloatArray, ...]]:
    xi, eta = c.xp[:m], c.ep[:m]
    rho, t = np.hypot(-eta, xi), np.arctan2(xi, -eta)
    u = 2.0 - rho
    v = _vmod2pi(t + _HALF_PI - c.phi[:m])
    return (rho >= 2.0) & (t >= -_EPS) & (u <= _EPS) & (v <= _EPS), (t, np.full_like(t, -_HALF_PI), u, v)


def _v_lp_rm_slm_rp(m: int, c: _Shared) -> tuple[_BoolArr, tuple[FloatArray, ...]]:
    xi, eta = c.xp[:m], c.ep[:m]
    rho = c.rho_p[:m]
    ok = rho >= 2.0
    u = 4.0 - np.sqrt(np.where(ok, rho * rho - 4.0, 0.0))
    ok &= u <= _EPS
    t = _vmod2pi(np.arctan2((4.0 - u) * xi - 2.0 * eta, -2.0 * xi + (u - 4.0) * eta))
    v = _vmod2pi(t - c.phi[:m])
    half = np.full_like(t, -_HALF_PI)
    return ok & (t >= -_EPS) & (v >= -_EPS), (t, half, u, half, v)


_VBASE: tuple[Callable[[int, _Shared], tuple[_BoolArr, tuple[FloatArray, ...]]], ...] = (
    _v_lp_sp_lp, _v_lp_sp_rp, _v_lp_rm_l, _v_lp_rup_lum_rm, _v_lp_rum_lum_rp, _v_lp_rm_sm_lm, _v_lp_rm_sm_rm,
    _v_lp_rm_slm_rp)
MAX_SEGMENTS = 5
_VARIANT_SIGN = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


def _word_layout() -> list[tuple[int, int, float, bool, bool, tuple[str, ...]]]:
    """(base index, variant index, sign, reflect, reverse, kinds in driving order) per word, in
    the order of :func:`_candidates`."""
    out = []
    for b, (_solver, word, backwards) in enumerate(_BASE):
        variants = [(1.0, False, False), (-1.0, False, False), (1.0, True, False), (-1.0, True, False)]
        if backwards:
            variants += [(1.0, False, True), (-1.0, False, True), (1.0, True, True), (-1.0, True, True)]
        for v, (sign, reflect, reverse) in enumerate(variants):
            kinds = tuple(_SWAP[k] if reflect else k for k in word)
            out.append((b, v, sign, reflect, reverse, kinds[::-1] if reverse else kinds))
    return out


WORDS = _word_layout()
WORD_KINDS: tuple[tuple[str, ...], ...] = tuple(w[5] for w in WORDS)
_WORD_SIGN = np.array([w[2] for w in WORDS])  # the variant's sign of every segment length
# the time-reversed words (their base's segments in reverse driving order), by segment count
_REVERSED_WORDS = tuple((np.array([i for i, w in enumerate(WORDS) if w[4] and len(w[5]) == m], dtype=np.intp), m)
                        for m in sorted({len(w[5]) for w in WORDS if w[4]}))


@dataclass(frozen=True)
class WordTable:
    """Every Reeds-Shepp word for N start/goal pairs: ``segments[n, w, k]`` is the signed length in
    metres of segment k of word w (in driving order, 0 past the word's end and where the word does
    not exist), ``lengths[n, w]`` its total (``inf`` where the word cannot reach the goal);
    ``WORD_KINDS[w]`` names the segments."""

    segments: FloatArray
    lengths: FloatArray
    radius_m: float

    @property
    def shortest_m(self) -> FloatArray:
        return np.asarray(np.min(self.lengths, axis=1))

    def paths(self, n: int, max_length_m: float = math.inf, allowed: _BoolArr | None = None) -> list[ReedsSheppPath]:
        """The words of pair ``n`` shorter than ``max_length_m`` (and ``allowed[w]``), as
        :func:`reeds_shepp_paths` gives them (shortest first, zero-length segments and duplicates
        dropped)."""
        lengths = self.lengths[n] if allowed is None else np.where(allowed, self.lengths[n], np.inf)
        order = np.argsort(lengths, kind="stable")
        out: list[ReedsSheppPath] = []
        seen: set[tuple[tuple[str, int], ...]] = set()
        scale = 1e-9 * self.radius_m
        for w in order.tolist():
            if not lengths[w] < max_length_m:
                break
            segs = self.segments[n, w].tolist()
            kept = tuple((k, ln) for k, ln in zip(WORD_KINDS[w], segs, strict=False) if abs(ln) > scale)
            key = tuple((k, round(ln / self.radius_m * 1e4)) for k, ln in kept)
            if kept and key not in seen:
                seen.add(key)
                out.append(ReedsSheppPath(segments=kept, radius_m=self.radius_m))
        return out


def reeds_shepp_table(starts: FloatArray, goals: FloatArray, radius_m: float) -> WordTable:
    """All 48 words between ``starts[n]`` and ``goals[n]`` (both (N, 3) or broadcastable)."""
    s = np.atleast_2d(np.asarray(starts, dtype=np.float64))
    g = np.atleast_2d(np.asarray(goals, dtype=np.float64))
    s, g = np.broadcast_arrays(s, g)
    dx, dy = g[:, 0] - s[:, 0], g[:, 1] - s[:, 1]
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    x = (c * dx + sn * dy) / radius_m
    y = (-sn * dx + c * dy) / radius_m
    phi = _vmod2pi(g[:, 2] - s[:, 2])
    xb = x * np.cos(phi) + y * np.sin(phi)
    yb = x * np.sin(phi) - y * np.cos(phi)
    # the 8 variants of the goal (4 reflections, and the same of the time-reversed goal), stacked
    gx = np.concatenate([x, -x, x, -x, xb, -xb, xb, -xb])
    gy = np.concatenate([y, y, -y, -y, yb, yb, -yb, -yb])
    gp = np.concatenate([phi, -phi, -phi, phi, phi, -phi, -phi, phi])
    n = x.shape[0]
    # word-major while filling (one assignment per segment of a base), then signs, the
    # time-reversed words' segment order and the totals for all 48 words at once
    raw = np.zeros((len(WORDS), n, MAX_SEGMENTS))
    ok_all = np.empty((len(WORDS), n), dtype=bool)
    w0 = 0
    shared = _Shared.of(gx, gy, gp)
    for b, (_solver, _word, backwards) in enumerate(_BASE):
        k = 8 if backwards else 4
        ok, parts = _VBASE[b](k * n, shared)
        for j, part in enumerate(parts):
            raw[w0: w0 + k, :, j] = part.reshape(k, n)
        ok_all[w0: w0 + k] = ok.reshape(k, n)
        w0 += k
    for rows, m in _REVERSED_WORDS:
        raw[rows, :, :m] = raw[rows, :, m - 1::-1]
    signed = np.where(ok_all[:, :, None], raw * (_WORD_SIGN[:, None, None] * radius_m), 0.0)
    lengths = np.where(ok_all, np.sum(np.abs(signed), axis=2), np.inf)
    return WordTable(np.ascontiguousarray(signed.transpose(1, 0, 2)), np.ascontiguousarray(lengths.T), radius_m)


def reeds_shepp_lengths(starts: FloatArray, goals: FloatArray, radius_m: float) -> FloatArray:
    """:func:`reeds_shepp_length` for N pairs at once."""
    return reeds_shepp_table(starts, goals, radius_m).shortest_m


def _signs(table: WordTable) -> FloatArray:
    """+1 / -1 per segment of every word, 0 for the zero-length segments a path drops."""
    seg = table.segments
    return np.asarray(np.where(np.abs(seg) > 1e-9 * table.radius_m, np.sign(seg), 0.0))


def first_run_ok(table: WordTable, wanted: int, min_run_m: float, from_end: bool = False) -> _BoolArr:
    """:meth:`ReedsSheppPath.obeys` for one end and every word of ``table``: whether the first
    (``from_end``: last) run is driven in gear ``wanted`` for at least ``min_run_m``."""
    seg = table.segments
    size = np.abs(seg)
    # a segment keeps the run going when the path drops it (|length| <= 1e-9 radii) or it is driven
    # in gear ``wanted``; the run goes on while every segment before it does
    going = ~(size > 1e-9 * table.radius_m) | (np.sign(seg) == wanted)
    if from_end:
        going = going[:, :, ::-1]
        size = size[:, :, ::-1]
    np.logical_and.accumulate(going, axis=2, out=going)
    part = np.where(going, size, 0.0)
    run = np.zeros(table.lengths.shape)
    for k in range(MAX_SEGMENTS):  # added in driving order from the end in question, as before
        run += part[:, :, k]
    return np.asarray((run >= min_run_m) & (run > 0.0))


def gear_changes(table: WordTable, before: FloatArray, after: FloatArray) -> FloatArray:
    """Direction changes of every word of ``table``, counting a change from gear ``before[n]`` at
    its start and to gear ``after[n]`` at its end (0: none)."""
    signs = _signs(table)
    prev = np.broadcast_to(np.asarray(before, dtype=np.float64)[:, None], table.lengths.shape).copy()
    changes = np.zeros(table.lengths.shape)
    for k in range(MAX_SEGMENTS):
        s = signs[:, :, k]
        changes += (s != 0.0) & (prev != 0.0) & (s != prev)
        prev = np.where(s != 0.0, s, prev)
    nxt = np.asarray(after, dtype=np.float64)[:, None]
    changes += (nxt != 0.0) & (prev != 0.0) & (prev != nxt)
    return changes


# --- many words sampled on demand ---------------------------------------------------------------
# A collision check of a candidate word looks at every 8th sample first, and most candidates are
# rejected there; sampling the whole word first would compute eight times the poses needed.
# ``WordSamples`` holds the segment start poses of many words and computes any subset of the
# samples ``sample_path`` would give, in one vectorised pass.

_KIND_SIGN = {"L": 1.0, "R": -1.0, "S": 0.0}
WORD_TURN = np.array([[_KIND_SIGN[k] for k in kinds] + [0.0] * (MAX_SEGMENTS - len(kinds))
                      for kinds in WORD_KINDS])  # (48, MAX_SEGMENTS): +1 left, -1 right, 0 straight


@dataclass(frozen=True)
class WordSamples:
    """K words from K start poses, sampled as :func:`sample_path` samples them.

    ``sizes[k]`` is the number of samples of word k after its start; sample ``q`` (1 ..
    ``sizes[k]``) is :func:`sample_path`'s pose ``q`` (up to rounding: segment starts are chained
    with numpy instead of ``math``).
    """

    seg_start: FloatArray  # (K, M, 3) pose at the start of each segment
    curvature: FloatArray  # (K, M) signed curvature of each segment (0 straight)
    length: FloatArray  # (K, M) signed length in metres, 0 for a segment the path drops
    counts: npt.NDArray[np.intp]  # (K, M) samples per segment (0 for a dropped one)
    ends: npt.NDArray[np.intp]  # (K, M) cumulative counts
    trig: FloatArray  # (K, M, 2) sin and cos of each segment's start heading

    @property
    def sizes(self) -> npt.NDArray[np.intp]:
        return np.asarray(self.ends[:, -1])

    def poses(self, rows: npt.NDArray[np.intp], q: npt.NDArray[np.intp]) -> FloatArray:
        """Sample ``q[i]`` (1-based, after the start) of word ``rows[i]``, as an (len(rows), 3) array."""
        ends = self.ends[rows]
        seg = np.sum(ends < q[:, None], axis=1)
        count = self.counts[rows, seg]
        step = q - (ends[np.arange(rows.size), seg] - count)
        s = self.length[rows, seg] * step / count
        k = self.curvature[rows, seg]
        start = self.seg_start[rows, seg]
        trig = self.trig[rows, seg]
        x0, y0, yaw0 = start[:, 0], start[:, 1], start[:, 2]
        s0, c0 = trig[:, 0], trig[:, 1]  # np.sin(yaw0), np.cos(yaw0)
        straight = k == 0.0
        safe = np.where(straight, 1.0, k)
        heading = yaw0 + k * s
        out = np.empty((rows.size, 3))
        out[:, 0] = x0 + np.where(straight, s * c0, (np.sin(heading) - s0) / safe)
        out[:, 1] = y0 + np.where(straight, s * s0, -(np.cos(heading) - c0) / safe)
        out[:, 2] = heading
        return out


def sample_words(starts: FloatArray, segments: FloatArray, turns: FloatArray, radius_m: float,
                 spacing_m: float) -> WordSamples:
    """:class:`WordSamples` of K words: ``segments`` (K, M) signed lengths in metres, ``turns``
    (K, M) +1 left, -1 right, 0 straight, from ``starts`` (K, 3) (or one (3,) start for all).
    Segments of at most 1e-9 turning radii are dropped, as :meth:`WordTable.paths` drops them."""
    length = np.asarray(segments, dtype=np.float64)
    length = np.where(np.abs(length) > 1e-9 * radius_m, length, 0.0)
    k_count, m = length.shape
    curvature = np.asarray(turns, dtype=np.float64) / radius_m
    start = np.broadcast_to(np.asarray(starts, dtype=np.float64), (k_count, 3))
    x, y, yaw = start[:, 0].copy(), start[:, 1].copy(), start[:, 2].copy()
    seg_start = np.empty((k_count, m, 3))
    # sin / cos of each segment's start heading, kept for WordSamples.poses (a segment's end heading
    # is the next one's start: its sin / cos are computed once)
    trig = np.empty((k_count, m, 2))
    sy, cy = np.sin(yaw), np.cos(yaw)
    for j in range(m):
        seg_start[:, j, 0], seg_start[:, j, 1], seg_start[:, j, 2] = x, y, yaw
        trig[:, j, 0], trig[:, j, 1] = sy, cy
        ln, kap = length[:, j], curvature[:, j]
        straight = kap == 0.0
        safe = np.where(straight, 1.0, kap)
        heading = yaw + kap * ln
        sh, ch = np.sin(heading), np.cos(heading)
        x = x + np.where(straight, ln * cy, (sh - sy) / safe)
        y = y + np.where(straight, ln * sy, -(ch - cy) / safe)
        yaw, sy, cy = heading, sh, ch
    counts = np.where(length != 0.0, np.maximum(1, np.ceil(np.abs(length) / spacing_m - 1e-9)), 0).astype(np.intp)
    return WordSamples(seg_start, curvature, length, counts, np.cumsum(counts, axis=1), trig)


def table_words(table: WordTable, pairs: npt.NDArray[np.intp], words: npt.NDArray[np.intp], starts: FloatArray,
                spacing_m: float) -> WordSamples:
    """:class:`WordSamples` of words ``words[i]`` of pairs ``pairs[i]`` of ``table``, from ``starts``
    ((len(pairs), 3) or one start)."""
    return sample_words(starts, table.segments[pairs, words], WORD_TURN[words], table.radius_m, spacing_m)


def table_path(table: WordTable, n: int, w: int) -> ReedsSheppPath:
    """Word ``w`` of pair ``n`` as a :class:`ReedsSheppPath` (zero-length segments dropped, as
    :meth:`WordTable.paths` gives it)."""
    scale = 1e-9 * table.radius_m
    segs = table.segments[n, w].tolist()
    return ReedsSheppPath(tuple((k, ln) for k, ln in zip(WORD_KINDS[w], segs, strict=False) if abs(ln) > scale),
                          table.radius_m)


def path_words(start: Sequence[float], paths: Sequence[ReedsSheppPath], spacing_m: float) -> WordSamples:
    """:class:`WordSamples` of ``paths`` (each from ``start``)."""
    segments = np.zeros((len(paths), MAX_SEGMENTS))
    turns = np.zeros((len(paths), MAX_SEGMENTS))
    radius = paths[0].radius_m if paths else 1.0
    for k, path in enumerate(paths):
        for j, (kind, ln) in enumerate(path.segments):
            segments[k, j] = ln
            turns[k, j] = _KIND_SIGN[kind]
    return sample_words(np.asarray(start, dtype=np.float64), segments, turns, radius, spacing_m)
