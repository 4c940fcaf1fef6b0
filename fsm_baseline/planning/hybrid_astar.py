"""The search of the zone planner: A* over (x, y, heading, driving direction) for a car.

This is the configuration-space A* of the paper's ref. [8] (Ziegler, Werling, Schröder 2008)
in the form now called hybrid A*: nodes keep their continuous pose, the closed set is a grid
over (x, y, heading bin, direction), successors are arcs of the kinematic bicycle model at a
few curvatures up to the turning limit, forwards and in reverse. The cost is metres driven,
weighted for reversing, plus a penalty per direction change and an obstacle-sensitive term from
the distance field. The heuristic is the maximum of the Reeds-Shepp distance (no obstacles) and
the 2-D grid distance (with obstacles); the Reeds-Shepp part is computed lazily, only for nodes
that reach the top of the queue. Every few expansions the search tries an analytic expansion: the
Reeds-Shepp curve to the goal, taken when it is collision-free.

Bad input never raises from inside the search; it comes back as ``found=False`` with a reason.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely

from annieway_gym.types import FloatArray, Pose2D
from fsm_baseline.planning.costmap import BoolArray
from fsm_baseline.planning.footprint import FootprintChecker
from fsm_baseline.planning.heuristics import HeuristicCache, HolonomicHeuristic, NonholonomicHeuristic
from fsm_baseline.planning.params import HeuristicMode, SearchParams, VehicleParams
from fsm_baseline.planning.reeds_shepp import (
    ReedsSheppPath,
    WordTable,
    arc_poses,
    first_run_ok,
    path_words,
    reeds_shepp_length,
    reeds_shepp_path,
    reeds_shepp_paths,
    reeds_shepp_table,
    sample_path,
    table_path,
    table_words,
)

Clock = Callable[[], float]
Tail = tuple[FloatArray, FloatArray, float]

# Lead-out / lead-in moves tried before the search: lengths in steps of STRAIGHT_STEP_M up to
# the car length plus STRAIGHT_REACH_EXTRA_M (metres).
STRAIGHT_STEP_M = 1.0
STRAIGHT_REACH_EXTRA_M = 1.2
# the candidate words are checked in batches of this many, then four times as many, ...
CANDIDATE_FIRST_BATCH = 8


@dataclass(frozen=True, slots=True)
class SearchGoal:
    """A goal pose for the rear axle, optionally with the gear the car must arrive in.

    ``final_direction=+1`` is the DARPA rule for parking (forward in); ``start_direction=-1``
    makes the first motion a reverse one (leaving a parking spot).
    """

    pose: Pose2D
    final_direction: int | None = None
    start_direction: int | None = None
    label: str = "pose"
    along_tolerance_m: float = 0.0

    def target_for(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        """The goal pose nearest to (x, y) on the goal's line segment (``along_tolerance_m`` either
        way along its heading); the pose itself when the tolerance is zero (a K-turn may end
        anywhere along the oncoming lane)."""
        gp = self.pose
        if self.along_tolerance_m <= 0.0:
            return (gp.x_m, gp.y_m, gp.yaw_rad)
        c, s = math.cos(gp.yaw_rad), math.sin(gp.yaw_rad)
        lon = min(max(c * (x_m - gp.x_m) + s * (y_m - gp.y_m), -self.along_tolerance_m), self.along_tolerance_m)
        return (gp.x_m + lon * c, gp.y_m + lon * s, gp.yaw_rad)


@dataclass(frozen=True)
class SearchResult:
    """The outcome of one search; ``poses`` (N, 3) and ``directions`` (N,) are empty when not found.

    ``directions[i]`` is the gear (+1 forward, -1 reverse) used to arrive at pose i; the first
    entry repeats the gear of the first motion.
    """

    found: bool
    reason: str
    poses: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    directions: FloatArray = field(default_factory=lambda: np.zeros(0))
    cost: float = math.inf
    expansions: int = 0
    planning_time_s: float = 0.0
    analytic: bool = False
    # indices i of ``poses`` from which every Reeds-Shepp word to the last pose that is shorter
    # than the rest of the path (and obeys the goal's gear rules) was found blocked: the candidate
    # stage checked all of them, shortest total first, before its answer (see the shortcut)
    ruled_out_to_end: tuple[int, ...] = ()
    # (first, last) indices of ``poses`` sampled along one obstacle-free shortest Reeds-Shepp word:
    # a part of a shortest path is a shortest path, so no word between two of these poses is
    # shorter than the path between them (see the shortcut)
    shortest_span: tuple[int, int] | None = None

    @property
    def length_m(self) -> float:
        if self.poses.shape[0] < 2:
            return 0.0
        return float(np.sum(np.hypot(np.diff(self.poses[:, 0]), np.diff(self.poses[:, 1]))))

    @property
    def direction_changes(self) -> int:
        if self.directions.size < 2:
            return 0
        return int(np.count_nonzero(np.diff(self.directions) != 0))


@dataclass(frozen=True)
class _Primitives:
    local: FloatArray  # (P, S, 3): poses along each primitive in the frame of its start
    direction: FloatArray  # (P,) +1 / -1
    curvature: FloatArray  # (P,)
    base_cost: FloatArray  # (P,) length x gear factor + steering penalty


def _build_primitives(vehicle: VehicleParams, params: SearchParams) -> _Primitives:
    kmax = vehicle.max_curvature_1pm
    curvatures = np.linspace(-kmax, kmax, max(3, params.steering_samples | 1))
    n_samples = max(1, math.ceil(params.step_m / params.sample_spacing_m - 1e-9))
    rows, dirs, kappas, costs = [], [], [], []
    for direction in (1.0, -1.0):
        s = np.linspace(0.0, direction * params.step_m, n_samples + 1)[1:]
        for kappa in curvatures:
            rows.append(arc_poses(0.0, 0.0, 0.0, float(kappa), s))
            dirs.append(direction)
            kappas.append(kappa)
            gear = 1.0 if direction > 0 else params.reverse_cost_factor
            steer = params.steering_cost_factor * abs(kappa) / kmax
            costs.append(params.step_m * (gear + steer))
    return _Primitives(np.asarray(rows), np.asarray(dirs), np.asarray(kappas), np.asarray(costs))


class HybridAStar:
    """The search on one obstacle grid; build once per problem map, call :meth:`search` per goal."""

    # leaving a spot: the lead-outs' verdicts join the candidates' first call of the checker (same
    # answers; False: their own call first, as before, which the tests compare with)
    defer_lead_verdicts: bool = True

    def __init__(self, checker: FootprintChecker, vehicle: VehicleParams, params: SearchParams,
                 clock: Clock = time.perf_counter, heuristic_cache: HeuristicCache | None = None) -> None:
        self.checker = checker
        self.vehicle = vehicle
        self.params = params
        self.clock = clock
        self.heuristic_cache = heuristic_cache
        self._primitives: _Primitives | None = None
        # the start / goal poses whose collision check joins the next call of the checker (search)
        self._pending: FloatArray | None = None

    @property
    def primitives(self) -> _Primitives:
        """The motion primitives, built on first use (most plans end before the search)."""
        if self._primitives is None:
            self._primitives = _build_primitives(self.vehicle, self.params)
        return self._primitives

    # ------------------------------------------------------------------------------------------
    def search(self, start: Pose2D, goal: SearchGoal, start_direction: int | None = None,
               timeout_s: float | None = None) -> SearchResult:
        """Plan from ``start`` to ``goal``; never raises on a bad problem (see ``reason``)."""
        t0 = self.clock()
        budget = self.params.timeout_s if timeout_s is None else timeout_s
        # with a gear rule (parking, leaving a spot) the collision check of the start and goal poses
        # joins the candidate stage's first call of the checker (same verdicts, in the same order,
        # one call fewer)
        joined = goal.along_tolerance_m <= 0.0 and (goal.start_direction is not None
                                                    or goal.final_direction is not None)
        problem = self._problem(start, goal, check_poses=not joined)
        if problem is not None:
            return SearchResult(False, problem, planning_time_s=self.clock() - t0)
        self._pending = _pose_rows(goal.pose, start) if joined else None
        try:
            result = self._search(start, goal, start_direction, t0, budget)
            if self._pending is not None:  # not checked on the way (a leave problem always is): now
                self._check_pending(np.zeros((0, 3)))
        except _PosesInCollision as exc:
            return SearchResult(False, str(exc), planning_time_s=self.clock() - t0)
        except (ValueError, FloatingPointError, IndexError) as exc:  # defensive: report, never raise
            result = SearchResult(False, f"search error: {exc}")
        return SearchResult(result.found, result.reason, result.poses, result.directions, result.cost,
                            result.expansions, self.clock() - t0, result.analytic, result.ruled_out_to_end,
                            result.shortest_span)

    def check_problem(self, start: Pose2D, goal: SearchGoal) -> str | None:
        """The reason the problem cannot be searched (bad pose, in collision, outside), or None."""
        return self._problem(start, goal)

    def _problem(self, start: Pose2D, goal: SearchGoal, check_poses: bool = True) -> str | None:
        """:meth:`check_problem`; without ``check_poses`` the collision check of the two poses is
        left to the caller (see :meth:`_check_pending`)."""
        if not start.is_finite():
            return "start pose is not finite"
        if not goal.pose.is_finite():
            return "goal pose is not finite"
        drivable = self.checker.grid.drivable
        gp = goal.pose
        # shapely.contains_xy: what drivable.contains(Point(x, y)) answers, without building the points
        if not shapely.contains_xy(drivable, gp.x_m, gp.y_m):
            return "goal outside zone"
        if not shapely.contains_xy(drivable, start.x_m, start.y_m):
            return "start outside zone"
        if not check_poses:
            return None
        goal_free, start_free = self.checker.free(_pose_rows(gp, start))
        return _pose_verdict(bool(goal_free), bool(start_free))

    def _check_pending(self, poses: FloatArray) -> BoolArray:
        """``self.checker.free(poses)``, with the pending start / goal check of :meth:`search` in the
        same call: raises :class:`_PosesInCollision` with :meth:`check_problem`'s reason."""
        pending, self._pending = self._pending, None
        if pending is None:
            return self.checker.free(poses)
        free = self.checker.free(np.concatenate([pending, poses]))
        reason = _pose_verdict(bool(free[0]), bool(free[1]))
        if reason is not None:
            raise _PosesInCollision(reason)
        return free[2:]

    def _search(self, start: Pose2D, goal: SearchGoal, start_direction: int | None, t0: float,
                budget: float) -> SearchResult:
        p = self.params
        gx, gy, gyaw = goal.pose.x_m, goal.pose.y_m, goal.pose.yaw_rad
        rs_h = NonholonomicHeuristic((gx, gy, gyaw), self.vehicle.turning_radius_m)
        if goal.along_tolerance_m > 0.0:
            radius = self.vehicle.turning_radius_m
            rs_h = _LineGoalHeuristic(goal, radius)  # type: ignore[assignment]
        first_dir = goal.start_direction if goal.start_direction is not None else None
        store = _Store(start, float(start_direction or 0))
        # the direct Reeds-Shepp curve (and the lead-out / lead-in combinations) first, however
        # far the goal: in open zones it is the answer, and it saves the holonomic heuristic's
        # Dijkstra and the search (the analytic expansions inside the search stay limited to
        # ``analytic_expansion_max_length_m``)
        self._ruled_out: tuple[int, ...] = ()
        self._shortest_span: tuple[int, int] | None = None
        tail = self._root_candidates(start, goal, store.dirs[0], first_dir)
        if tail is not None:
            found = self._result(0, store, tail[2], 0, tail)
            return dataclasses.replace(found, ruled_out_to_end=self._ruled_out, shortest_span=self._shortest_span)
        hol = self._holonomic(gx, gy)
        if hol is not None:
            if not math.isfinite(hol(start.x_m, start.y_m)):
                return SearchResult(False, "no path (goal not reachable around the obstacles)")

        xs, ys, yaws, dirs, gs, evaluated = store.xs, store.ys, store.yaws, store.dirs, store.gs, store.evaluated
        closed: set[tuple[int, int, int, int]] = set()
        best_g: dict[tuple[int, int, int, int], float] = {}
        h0 = p.heuristic_weight * hol(start.x_m, start.y_m) if hol is not None else 0.0
        heap: list[tuple[float, int]] = [(h0, 0)]
        expansions = 0
        bin_width = 2 * math.pi / p.heading_bins
        near_goal_m = 2.0 * p.analytic_expansion_max_length_m / 3.0

        while heap:
            if expansions >= p.max_expansions or self.clock() - t0 > budget:
                return SearchResult(False, "no path (search budget exhausted)", expansions=expansions)
            f, node = heapq.heappop(heap)
            x, y, yaw, d = xs[node], ys[node], yaws[node], dirs[node]
            key = self._key(x, y, yaw, d, bin_width)
            if key in closed or gs[node] > best_g.get(key, math.inf) + 1e-9:
                continue
            if not evaluated[node]:
                evaluated[node] = True
                h_rs = rs_h(x, y, yaw)
                h = p.heuristic_weight * max(h_rs, hol(x, y) if hol is not None else 0.0)
                if gs[node] + h > f + 1e-9:
                    heapq.heappush(heap, (gs[node] + h, node))
                    continue
            closed.add(key)
            expansions += 1
            if self._at_goal(x, y, yaw, d, goal):
                return self._result(node, store, gs[node], expansions, None)
            h_here = (f - gs[node]) / p.heuristic_weight
            if expansions % p.analytic_expansion_interval == 0 or h_here < near_goal_m * 0.25:
                if h_here <= p.analytic_expansion_max_length_m:
                    tail = self._analytic(x, y, yaw, d, goal, node == 0 and first_dir is not None, first_dir)
                    if tail is not None:
                        return self._result(node, store, gs[node] + tail[2], expansions, tail)
            self._expand(node, first_dir if node == 0 else None, hol, bin_width, closed, best_g, heap, store)
        return SearchResult(False, "no path (search space exhausted)", expansions=expansions)

    def _holonomic(self, gx: float, gy: float) -> HolonomicHeuristic | None:
        """The 2-D heuristic with obstacles towards (gx, gy), from the cache when one is given."""
        p = self.params
        if p.heuristic_mode is not HeuristicMode.NONHOLONOMIC_AND_HOLONOMIC:
            return None
        clearance = 0.5 * self.vehicle.width_m
        if self.heuristic_cache is not None:
            return self.heuristic_cache.get(self.checker.grid, (gx, gy), p.holonomic_resolution_m, clearance)
        return HolonomicHeuristic(self.checker.grid, (gx, gy), p.holonomic_resolution_m, clearance)

    def _expand(self, node: int, first_dir: int | None, hol: HolonomicHeuristic | None, bin_width: float,
                closed: set[tuple[int, int, int, int]], best_g: dict[tuple[int, int, int, int], float],
                heap: list[tuple[float, int]], store: _Store) -> None:
        """Push the collision-free successors of ``node`` (all primitives checked in one batch)."""
        p = self.params
        prims = self.primitives
        n_prims, n_samp = prims.local.shape[0], prims.local.shape[1]
        x, y, yaw, d = store.xs[node], store.ys[node], store.yaws[node], store.dirs[node]
        c, s = math.cos(yaw), math.sin(yaw)
        loc = prims.local
        wx = x + c * loc[:, :, 0] - s * loc[:, :, 1]
        wy = y + s * loc[:, :, 0] + c * loc[:, :, 1]
        wyaw = yaw + loc[:, :, 2]
        poses = np.stack([wx, wy, wyaw], axis=-1)
        allowed = np.ones(n_prims, dtype=bool) if first_dir is None else prims.direction == float(first_dir)
        free = self.checker.free(poses[allowed].reshape(-1, 3)).reshape(-1, n_samp).all(axis=1)
        idx = np.flatnonzero(allowed)[free]
        if idx.size == 0:
            return
        ends = poses[idx, -1, :]
        clearance = self.checker.clearance_m(ends)
        obstacle = p.obstacle_cost_factor * p.step_m * _unit_clip(1.0 - clearance / p.obstacle_cost_distance_m)
        change = (d != 0.0) & (prims.direction[idx] != d)
        step_cost = prims.base_cost[idx] + obstacle + np.where(change, p.direction_change_cost_m, 0.0)
        h_hol = hol.at(ends[:, 0], ends[:, 1]) if hol is not None else np.zeros(idx.size)
        g_here = store.gs[node]
        for k, prim in enumerate(idx):
            ex, ey, eyaw = float(ends[k, 0]), float(ends[k, 1]), float(ends[k, 2])
            nd = float(prims.direction[prim])
            nkey = self._key(ex, ey, eyaw, nd, bin_width)
            if nkey in closed:
                continue
            ng = g_here + float(step_cost[k])
            hk = float(h_hol[k])
            if ng >= best_g.get(nkey, math.inf) or not math.isfinite(hk):
                continue
            best_g[nkey] = ng
            heapq.heappush(heap, (ng + p.heuristic_weight * hk, store.add(ex, ey, eyaw, nd, ng, node, poses[prim])))

    def _key(self, x: float, y: float, yaw: float, d: float, bin_width: float) -> tuple[int, int, int, int]:
        """The closed-set cell of a node: (x, y, heading bin, driving direction)."""
        res = self.params.xy_resolution_m
        return (math.floor(x / res), math.floor(y / res), round(yaw / bin_width) % self.params.heading_bins, int(d))

    def _at_goal(self, x: float, y: float, yaw: float, d: float, goal: SearchGoal) -> bool:
        p = self.params
        tx, ty, tyaw = goal.target_for(x, y)
        if math.hypot(x - tx, y - ty) > p.goal_position_tolerance_m:
            return False
        if abs(math.remainder(yaw - tyaw, 2 * math.pi)) > p.goal_heading_tolerance_rad:
            return False
        return goal.final_direction is None or d == goal.final_direction

    def _analytic(self, x: float, y: float, yaw: float, d: float, goal: SearchGoal, at_root: bool,
                  first_dir: int | None) -> Tail | None:
        """The shortest collision-free Reeds-Shepp word to the goal that obeys the gear rules.

        All words are tried, shortest first: when the shortest one is blocked or starts the wrong
        way (leaving a spot forwards into the kerb), a slightly longer one often is the answer.
        """
        start = (x, y, yaw)
        paths = [path for path in reeds_shepp_paths(start, goal.target_for(x, y), self.vehicle.turning_radius_m)
                 if path.obeys(first_dir if at_root else None, goal.final_direction, self.params.step_m)]
        # all words' coarse poses in one batch: inside the search most attempts find none free
        found = self._first_free(start, paths, first_batch=len(paths))
        if found is None:
            return None
        path, poses, directions = found
        return poses[1:], directions[1:], self._cost(poses, directions[1:], _signed_lengths(path), d)

    def _first_free(self, start: tuple[float, float, float], paths: list[ReedsSheppPath],
                    first_batch: int = 8) -> tuple[ReedsSheppPath, FloatArray, FloatArray] | None:
        """The first collision-free path of ``paths`` (all from ``start``) and its samples
        (poses from the start, gears), coarse poses checked before any is sampled."""
        hit = self.checker.first_free_rs_path(start, paths, self.params.sample_spacing_m, first_batch)
        return None if hit is None else (paths[hit[0]], hit[1], hit[2])

    def _root_candidates(self, start: Pose2D, goal: SearchGoal, d0: float, first_dir: int | None) -> Tail | None:
        """What is tried from the start before the search: every Reeds-Shepp word, and with a gear
        rule also the lead-out / lead-in combinations."""
        if goal.along_tolerance_m <= 0.0 and (first_dir is not None or goal.final_direction is not None):
            return self._straight_candidates(start, goal, d0, first_dir)
        return self._analytic(start.x_m, start.y_m, start.yaw_rad, d0, goal, first_dir is not None, first_dir)

    def _straight_candidates(self, start: Pose2D, goal: SearchGoal, d0: float, first_dir: int | None) -> Tail | None:
        """The direct Reeds-Shepp curve, or straight out in the required first gear and/or straight
        in in the required final gear, joined by the shortest free Reeds-Shepp word: how a driver
        backs out of a parking spot or pulls into one. Tried before the search because it is the
        answer in most parking lots and costs about a millisecond.

        The direct words come first (scalar functions); when the shortest free one is not the
        obstacle-free shortest curve, the words of every lead-out / lead-in combination come from
        one vectorised evaluation, and those shorter in total than the direct answer are checked
        in order of their total length (coarse poses first, in batches): the first free one is
        the shortest free combination."""
        final_dir = goal.final_direction
        p = self.params
        radius = self.vehicle.turning_radius_m
        reach = self.vehicle.length_m + STRAIGHT_REACH_EXTRA_M
        step = STRAIGHT_STEP_M if first_dir is None or final_dir is None else 2.0 * STRAIGHT_STEP_M
        gx, gy, gyaw = goal.target_for(start.x_m, start.y_m)
        start_xyyaw = np.array([start.x_m, start.y_m, start.yaw_rad])
        goal_xyyaw = np.array([gx, gy, gyaw])
        a0, b0 = tuple(start_xyyaw.tolist()), tuple(goal_xyyaw.tolist())
        direct_words = _shortest_word(a0, b0, radius)
        direct_obeys = bool(direct_words) and direct_words[0].obeys(first_dir, final_dir, p.step_m)
        # the direct curve's coarse poses, the lead-out arcs when leaving a spot (needed unless the
        # direct curve is the answer) and the pending start / goal check in one call of the
        # checker: the verdicts of checking each in turn, in fewer calls
        lines = self._lead_lines(start.x_m, start.y_m, start.yaw_rad, first_dir, reach) if first_dir else []
        heads: list[tuple[float, FloatArray]] = []
        # leaving a spot where the shortest word breaks the rule (so it is not the answer and the
        # words of the combinations are needed): the combinations of the uncut lead-outs, whose
        # verdicts come with the first call of the checker for the candidates (_first_free_candidate)
        deferred = self.defer_lead_verdicts and bool(lines) and not direct_obeys and final_dir is None
        if deferred:
            heads = self._lead_steps(lines, np.ones((len(lines), lines[0].shape[0]), dtype=bool), step)
        elif lines or direct_obeys:
            coarse = (self.checker.coarse_poses(path_words(a0, direct_words[:1], p.sample_spacing_m), 0)
                      if direct_obeys else np.zeros((0, 3)))
            n_lines = sum(line.shape[0] for line in lines)
            free = self._check_pending(np.concatenate([*lines, coarse]))
            if direct_obeys and bool(np.all(free[n_lines:])):
                # the obstacle-free shortest curve obeys the rules: if it is free nothing can beat it
                poses, dirs = sample_path(a0, direct_words[0], p.sample_spacing_m)
                if self.checker.all_free(poses[1:]):
                    return self._candidate_tail(start_xyyaw, goal_xyyaw, (direct_words[0], poses, dirs), None, None,
                                                first_dir, final_dir, d0)
            if lines:
                heads = self._lead_steps(lines, free[:n_lines].reshape(len(lines), -1), step)
        tails = self._lead(gx, gy, gyaw, -final_dir, reach, step) if final_dir else []
        heads = [(0.0, start_xyyaw[None, :]), *heads]
        tails = [(0.0, goal_xyyaw[None, :]), *tails]
        # every word of every combination, (0, 0) being the direct curve, in one vectorised evaluation
        ii, jj = np.divmod(np.arange(len(heads) * len(tails)), len(tails))  # np.meshgrid(..., indexing="ij")
        d1 = np.array([h[0] for h in heads])[ii]
        d2 = np.array([t[0] for t in tails])[jj]
        a = np.array([h[1][-1] for h in heads])[ii]
        b = np.array([t[1][-1] for t in tails])[jj]
        table = reeds_shepp_table(a, b, radius)
        total = (d1 + d2)[:, None] + table.lengths
        allowed = np.isfinite(total) & (table.lengths > 1e-9 * radius)
        # a gear rule binds the word only where no lead carries it: the rows without a lead-out
        # (lead-in), whose rule is checked on those rows' words alone
        if first_dir is not None:
            bare = ii == 0
            allowed[bare] &= first_run_ok(_rows_of(table, bare), first_dir, p.step_m)
        if final_dir is not None:
            bare = jj == 0
            allowed[bare] &= first_run_ok(_rows_of(table, bare), final_dir, p.step_m, from_end=True)
        rows, words = np.nonzero(allowed)
        # by total length; ties: the direct curve first, then the combinations in the order of
        # their lower bounds, then by word
        bound = d1 + d2 + table.shortest_m
        bound[0] = -math.inf
        rank = np.empty(ii.size, dtype=np.intp)
        rank[np.lexsort((jj, ii, bound))] = np.arange(ii.size)
        order = np.lexsort((words, table.lengths[rows, words], rank[rows], total[rows, words]))
        rows, words = rows[order], words[order]
        hit = self._first_free_candidate(table, rows, words, a, ii, lines if deferred else None, step)
        if hit is None:
            return None
        c = int(rows[hit[0]])
        # every combination shorter in total than the answer was checked and found blocked, among
        # them the direct words (lead-in 0, final gear rule applied) from the start and from every
        # pose of the answer's lead-out that is a candidate head itself (a multiple of the step):
        # path indices 0, per_step, 2 per_step, ... up to the end of the lead-out
        n_head = heads[ii[c]][1].shape[0] if ii[c] != 0 else 0
        per_step = max(1, round(step / p.sample_spacing_m))
        self._ruled_out = (0, *range(per_step, n_head + 1, per_step))
        w = int(words[hit[0]])
        if table.lengths[c, w] <= table.shortest_m[c] + 1e-9 * radius:
            # the word is the shortest of its pair: it runs from path index n_head (the end of the
            # lead-out, or the start) over its samples after the start
            self._shortest_span = (n_head, n_head + hit[1][1].shape[0] - 1)
        return self._candidate_tail(start_xyyaw, goal_xyyaw, hit[1], heads[ii[c]], tails[jj[c]],
                                    first_dir, final_dir, d0)

    def _first_free_candidate(self, table: WordTable, rows: npt.NDArray[np.intp], words: npt.NDArray[np.intp],
                              starts: FloatArray, head_of_row: npt.NDArray[np.intp], lines: list[FloatArray] | None,
                              step_m: float) -> tuple[int, tuple[ReedsSheppPath, FloatArray, FloatArray]] | None:
        """The first free of the candidate words ``words[k]`` of pairs ``rows[k]`` (from ``starts``),
        with its samples (:func:`sample_path`), or None.

        ``lines``: the uncut lead-outs, whose verdicts are deferred: their samples and the pending
        start / goal check join the first call of the checker for the candidates (one call fewer).
        A combination whose lead-out that call cuts does not exist without deferring; the order of
        the others is that of the pairs' own values (ties by lower bound and pair index), the same
        with or without it, and such a combination is never free (its dense poses are a pose in
        the grid's border ring), so the first free candidate is the one without deferring."""
        spacing = self.params.sample_spacing_m
        paths: dict[int, tuple[ReedsSheppPath, FloatArray, FloatArray]] = {}
        valid: list[BoolArray] = []

        def check(poses: FloatArray) -> BoolArray:
            if valid or lines is None:
                return self.checker.free(poses)
            n_lines = sum(line.shape[0] for line in lines)
            free = self._check_pending(np.concatenate([*lines, poses]))
            valid.append(self._lead_valid(lines, free[:n_lines].reshape(len(lines), -1), step_m)[head_of_row])
            return free[n_lines:]

        def dense(k: int) -> FloatArray:
            if lines is not None:
                if not valid:
                    check(np.zeros((0, 3)))
                if not valid[0][rows[k]]:
                    return _BLOCKED_POSE
            path = table_path(table, int(rows[k]), int(words[k]))
            poses, dirs = sample_path(tuple(starts[rows[k]].tolist()), path, spacing)
            paths[k] = (path, poses, dirs)
            return poses[1:]

        # the words' samples are made batch by batch (8, 32, 128, ... words, the batches
        # first_free_word would check), so the words after the answer's batch are never sampled
        lo, size = 0, CANDIDATE_FIRST_BATCH
        while lo < rows.size:
            hi = min(rows.size, lo + size)
            batch = table_words(table, rows[lo:hi], words[lo:hi], starts[rows[lo:hi]], spacing)
            found = self.checker.first_free_word(batch, functools.partial(_offset, dense, lo), first_batch=hi - lo,
                                                 check=check)
            if found is not None:
                return lo + found[0], paths[lo + found[0]]
            lo, size = hi, 4 * size
        if lines is not None and not valid:  # no call of the checker was made: the start / goal verdict
            check(np.zeros((0, 3)))
        return None

    def _candidate_tail(self, start: FloatArray, goal: FloatArray,
                        word: tuple[ReedsSheppPath, FloatArray, FloatArray] | None,
                        head: tuple[float, FloatArray] | None, tail: tuple[float, FloatArray] | None,
                        first_dir: int | None, final_dir: int | None, d0: float) -> Tail | None:
        """Lead-out ``head`` (None or length 0: none), the word's samples, lead-in ``tail``, as the
        search's tail from ``start`` with its cost."""
        if word is None:
            return None
        path, word_poses, word_dirs = word
        lengths = _signed_lengths(path)
        parts, dir_parts = [word_poses[1:]], [word_dirs[1:]]
        if head is not None and head[0] > 0:
            parts.insert(0, head[1])
            dir_parts.insert(0, np.full(head[1].shape[0], float(first_dir or 1)))
            lengths.insert(0, head[0] * float(first_dir or 1))
        if tail is not None and tail[0] > 0:
            # the lead-in was sampled backwards from the goal: reverse it, end at the goal
            back = np.vstack([tail[1][-2::-1], goal[None, :]])
            parts.append(back)
            dir_parts.append(np.full(back.shape[0], float(final_dir or 1)))
            lengths.append(tail[0] * float(final_dir or 1))
        poses, dirs = np.concatenate(parts), np.concatenate(dir_parts)
        return poses, dirs, self._cost(np.vstack([start, poses]), dirs, lengths, d0)

    def _lead(self, x: float, y: float, yaw: float, direction: int, reach_m: float,
              step_m: float) -> list[tuple[float, FloatArray]]:
        """Lead-in / lead-out moves from (x, y, yaw) in ``direction``: straight and at full lock
        either way, cut where they collide; one (length, samples) per multiple of ``step_m``.
        The arcs let the car swing its nose away from a parked neighbour while backing out."""
        lines = self._lead_lines(x, y, yaw, direction, reach_m)
        free_all = self._check_pending(np.concatenate(lines)).reshape(len(lines), -1)  # one batch for the three
        return self._lead_steps(lines, free_all, step_m)

    def _lead_lines(self, x: float, y: float, yaw: float, direction: int, reach_m: float) -> list[FloatArray]:
        """The samples of the three lead moves of :meth:`_lead` (straight, full lock either way)."""
        spacing = self.params.sample_spacing_m
        s = direction * np.arange(spacing, reach_m + 1e-9, spacing)
        kmax = self.vehicle.max_curvature_1pm
        return [arc_poses(x, y, yaw, kappa, s) for kappa in (0.0, kmax, -kmax)]

    def _lead_valid(self, lines: list[FloatArray], free_all: BoolArray, step_m: float) -> BoolArray:
        """For the direct curve (True) and each move :meth:`_lead_steps` gives for the uncut
        ``lines``, in its order: whether it is among the moves it gives for the verdicts ``free_all``
        (a line is cut at its first blocked sample)."""
        per_step = max(1, round(step_m / self.params.sample_spacing_m))
        out = [np.ones(1, dtype=bool)]
        for line, free in zip(lines, free_all, strict=True):
            n = int(np.argmin(free)) if not np.all(free) else line.shape[0]
            out.append(np.arange(per_step, line.shape[0] + 1, per_step) <= n)
        return np.concatenate(out)

    def _lead_steps(self, lines: list[FloatArray], free_all: BoolArray,
                    step_m: float) -> list[tuple[float, FloatArray]]:
        """:meth:`_lead`'s moves from the lines' samples and their verdicts (lines, samples)."""
        spacing = self.params.sample_spacing_m
        per_step = max(1, round(step_m / spacing))
        out: list[tuple[float, FloatArray]] = []
        for line, free in zip(lines, free_all, strict=True):
            n = int(np.argmin(free)) if not np.all(free) else line.shape[0]
            out.extend((k * spacing, line[:k]) for k in range(per_step, n + 1, per_step))
        return out

    def _cost(self, poses: FloatArray, directions: FloatArray, signed_lengths_m: list[float], d0: float) -> float:
        """Search cost of a curve: exact piece lengths (gear-weighted), cusps, obstacle term along
        ``poses`` (which include the curve's start)."""
        p = self.params
        cost = 0.0
        prev = d0
        for length in signed_lengths_m:
            sign = 1.0 if length > 0 else -1.0
            cost += abs(length) * (1.0 if sign > 0 else p.reverse_cost_factor)
            if prev != 0.0 and sign != prev:
                cost += p.direction_change_cost_m
            prev = sign
        clearance = self.checker.clearance_m(poses)
        seg = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
        cost += float(np.sum(p.obstacle_cost_factor * seg * _unit_clip(
            1.0 - clearance[1:] / p.obstacle_cost_distance_m)))
        return cost

    @staticmethod
    def _result(node: int, store: _Store, cost: float, expansions: int,
                tail: tuple[FloatArray, FloatArray, float] | None) -> SearchResult:
        chain = []
        n = node
        while n >= 0:
            chain.append(n)
            n = store.parents[n]
        chain.reverse()
        pose_parts: list[FloatArray] = [np.array([[store.xs[0], store.ys[0], store.yaws[0]]])]
        dir_parts: list[FloatArray] = [np.array([0.0])]
        for n in chain[1:]:
            smp = store.samples[n]
            assert smp is not None
            pose_parts.append(smp)
            dir_parts.append(np.full(smp.shape[0], store.dirs[n]))
        if tail is not None:
            pose_parts.append(tail[0])
            dir_parts.append(tail[1])
        poses = np.concatenate(pose_parts)
        directions = np.concatenate(dir_parts)
        if directions.size > 1:
            directions[0] = directions[1]
        elif directions.size == 1:
            directions[0] = 1.0
        return SearchResult(True, "found", poses, directions, cost, expansions, analytic=tail is not None)


class _LineGoalHeuristic:
    """Reeds-Shepp distance to the nearest pose of a goal line (the target moves with the node)."""

    def __init__(self, goal: SearchGoal, radius_m: float) -> None:
        self.goal = goal
        self.radius_m = radius_m

    def __call__(self, x_m: float, y_m: float, yaw_rad: float) -> float:
        return reeds_shepp_length((x_m, y_m, yaw_rad), self.goal.target_for(x_m, y_m), self.radius_m)


class _Store:
    """Node storage as parallel lists (index = node id); samples are the poses of the arriving arc."""

    def __init__(self, start: Pose2D, direction: float) -> None:
        self.xs = [start.x_m]
        self.ys = [start.y_m]
        self.yaws = [start.yaw_rad]
        self.dirs = [direction]
        self.gs = [0.0]
        self.parents = [-1]
        self.samples: list[FloatArray | None] = [None]
        self.evaluated = [False]

    def add(self, x: float, y: float, yaw: float, d: float, g: float, parent: int, samples: FloatArray) -> int:
        self.xs.append(x)
        self.ys.append(y)
        self.yaws.append(yaw)
        self.dirs.append(d)
        self.gs.append(g)
        self.parents.append(parent)
        self.samples.append(samples)
        self.evaluated.append(False)
        return len(self.xs) - 1


class _PosesInCollision(Exception):
    """The start or goal pose is blocked (found in the candidate stage's first call of the checker)."""


def _pose_rows(goal: Pose2D, start: Pose2D) -> FloatArray:
    return np.array([[goal.x_m, goal.y_m, goal.yaw_rad], [start.x_m, start.y_m, start.yaw_rad]])


def _pose_verdict(goal_free: bool, start_free: bool) -> str | None:
    if not goal_free:
        return "goal in collision"
    if not start_free:
        return "start in collision"
    return None


# the dense poses of a candidate that does not exist: far outside every grid, in its border ring
# (always occupied), so the checker finds it blocked
_BLOCKED_POSE = np.array([[-1e9, -1e9, 0.0]])


def _shortest_word(start: tuple[float, ...], goal: tuple[float, ...], radius_m: float) -> list[ReedsSheppPath]:
    """``reeds_shepp_paths(start, goal, radius_m)[:1]`` without sorting and keeping the others: the
    first shortest word (a stable sort's first), unless it has no segment left (start = goal)."""
    try:
        path = reeds_shepp_path(start, goal, radius_m)
    except ValueError:  # no word at all: min() of nothing
        return []
    return [path] if path.segments else reeds_shepp_paths(start, goal, radius_m)[:1]


def _offset(fn: Callable[[int], FloatArray], lo: int, k: int) -> FloatArray:
    return fn(lo + k)


def _rows_of(table: WordTable, rows: npt.NDArray[np.bool_]) -> WordTable:
    """The pairs ``rows`` of ``table`` as a table of their own."""
    return WordTable(table.segments[rows], table.lengths[rows], table.radius_m)


def _unit_clip(values: FloatArray) -> FloatArray:
    """``np.clip(values, 0, 1)`` as two ufunc calls (np.clip's Python-level overhead is most of
    its cost on the short arrays here)."""
    return np.asarray(np.minimum(np.maximum(values, 0.0), 1.0))


def _signed_lengths(path: ReedsSheppPath) -> list[float]:
    return [length for _kind, length in path.segments]
