"""Shortcutting of a searched path with Reeds-Shepp curves.

The search moves on a lattice of 0.8 m arcs at five curvatures and pays for clearance, so its
path wiggles and keeps away from obstacles more than it must. This pass walks along the path
and replaces the longest stretch it can by the shortest collision-free Reeds-Shepp word between
its two ends, when that word is shorter and adds no direction change. It keeps the gear rules of
the goal (the first motion in ``start_direction``, the last in ``final_direction``), the turning
radius (every word is made of full-lock arcs and straights) and the collision checker's verdict.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Collection

import numpy as np

from annieway_gym.types import FloatArray
from fsm_baseline.planning.footprint import FootprintChecker
from fsm_baseline.planning.reeds_shepp import (
    ReedsSheppPath,
    first_run_ok,
    gear_changes,
    reeds_shepp_paths,
    reeds_shepp_table,
    sample_path,
    table_path,
    table_words,
)

ANCHOR_SPACING_M = 1.0
MIN_GAIN_M = 0.05
SHORTCUT_FIRST_BATCH = 32


def shortcut_path(poses: FloatArray, directions: FloatArray, checker: FootprintChecker, radius_m: float,
                  spacing_m: float, start_direction: int | None = None, final_direction: int | None = None,
                  max_evaluations: int = 30, min_gear_run_m: float = 0.8,
                  ruled_out_to_end: Collection[int] = (),
                  shortest_span: tuple[int, int] | None = None) -> tuple[FloatArray, FloatArray]:
    """A path no longer than ``poses`` (N, 3) with gears ``directions`` (N,); see the module doc.

    A gear rule is only met by a first (last) run of at least ``min_gear_run_m`` in that gear.
    ``max_evaluations`` bounds the stretches (start, end pairs) evaluated; the pairs from one start
    are evaluated together (see :func:`_replacement`). ``ruled_out_to_end`` are the pose indices
    i from which every word to the last pose shorter than the rest of the path, obeying the gear
    rules, is already known to be blocked (``SearchResult.ruled_out_to_end``): the stretch from
    such an i to the end counts as evaluated (same budget, same path) but is not computed; so does
    every stretch within ``shortest_span`` (``SearchResult.shortest_span``: poses along one
    obstacle-free shortest word, between any two of which no word is shorter).
    """
    n = poses.shape[0]
    if n < 3:
        return poses, directions
    x, y = poses[:, 0], poses[:, 1]
    step = np.hypot(x[1:] - x[:-1], y[1:] - y[:-1])  # np.diff without its Python wrapper
    along = np.concatenate([[0.0], np.cumsum(step)])
    # changes[b] - changes[a]: gear changes between poses a and b
    turn = directions[1:] != directions[:-1]
    changes = np.concatenate([[0], np.cumsum(turn)])
    every = max(1, round(ANCHOR_SPACING_M / spacing_m))
    cusp_idx = np.flatnonzero(turn[1:]) + 1
    anchors = np.unique(np.concatenate([np.arange(0, n, every), cusp_idx, [n - 1]]))
    out_poses: list[FloatArray] = [poses[:1]]
    out_dirs: list[FloatArray] = [directions[:1]]
    budget = max_evaluations
    ruled_out = frozenset(ruled_out_to_end)
    k = 0
    while k < anchors.size - 1:
        i = int(anchors[k])
        if budget <= 0:  # nothing more is evaluated: the rest of the path stays as it is
            out_poses.append(poses[i + 1:])
            out_dirs.append(directions[i + 1:])
            break
        # the pairs (i, j) worth a Reeds-Shepp evaluation, farthest first, as many as the budget allows
        ends: list[tuple[int, int]] = []
        for m in range(anchors.size - 1, k + 1, -1):
            if len(ends) >= budget:
                break
            j = int(anchors[m])
            if math.hypot(poses[j, 0] - poses[i, 0], poses[j, 1] - poses[i, 1]) < along[j] - along[i] - MIN_GAIN_M:
                ends.append((m, j))
        # the farthest pair alone first (scalar: on a searched path it is usually the answer),
        # then the others in one vectorised evaluation
        before = out_dirs[-1][-1] if i > 0 else 0.0
        rules = (checker, radius_m, spacing_m, start_direction, final_direction, min_gear_run_m)
        def known(j: int, i: int = i) -> bool:  # no shorter rule-keeping free word can replace i..j
            return ((j == n - 1 and i in ruled_out)
                    or (shortest_span is not None and shortest_span[0] <= i and j <= shortest_span[1]))

        skip = bool(ends) and known(ends[0][1])
        found = None if skip else _replacement(poses, directions, along, changes, i, ends[:1], before, *rules)
        if found is None and len(ends) > 1:
            # the others, less those already known, in one vectorised evaluation (as for all of them)
            rest = [r for r in range(1, len(ends)) if not known(ends[r][1])]
            found = _replacement(poses, directions, along, changes, i, [ends[r] for r in rest], before, *rules,
                                 vectorised=True)
            if found is not None:
                found = (rest[found[0]], found[1], found[2])
        if found is not None:
            r, new_poses, new_dirs = found
            budget -= r + 1
            out_poses.append(new_poses)
            out_dirs.append(new_dirs)
            k = ends[r][0]
            continue
        budget -= len(ends)
        nxt = int(anchors[k + 1])
        out_poses.append(poses[i + 1: nxt + 1])
        out_dirs.append(directions[i + 1: nxt + 1])
        k += 1
    new = np.concatenate(out_poses)
    dirs = np.concatenate(out_dirs)
    if dirs.size > 1:
        dirs[0] = dirs[1]
    return new, dirs


def _replacement(poses: FloatArray, directions: FloatArray, along: FloatArray, changes: FloatArray, i: int,
                 ends: list[tuple[int, int]], before: float, checker: FootprintChecker, radius_m: float,
                 spacing_m: float, start_direction: int | None, final_direction: int | None,
                 min_gear_run_m: float, vectorised: bool = False) -> tuple[int, FloatArray, FloatArray] | None:
    """The first of ``ends`` (anchor index, pose index j) whose stretch i..j a shorter free
    Reeds-Shepp word can replace without a new direction change or a broken gear rule, as
    (position in ``ends``, poses, gears) of the shortest such word; None when there is none.

    The words of every pair come from one vectorised evaluation; lengths, gear rules and
    direction changes are masked for all of them at once, so only words that pass are sampled
    and collision-checked.
    """
    if not ends:
        return None
    n = poses.shape[0]
    js = np.array([j for _m, j in ends])
    limit = along[js] - along[i] - MIN_GAIN_M
    # direction changes of the stretch now (with the gear arriving at i) and with each word
    after = np.where(js + 1 < n, directions[np.minimum(js + 1, n - 1)], 0.0)
    old = changes[np.minimum(js + 1, n - 1)] - changes[i + 1]
    old = old + float(before != 0.0 and before != directions[i + 1])
    if len(ends) == 1 and not vectorised:
        return _single_replacement(poses, i, int(js[0]), float(limit[0]), before, float(after[0]), float(old[0]),
                                   checker, radius_m, spacing_m, start_direction, final_direction, min_gear_run_m)
    table = reeds_shepp_table(poses[i], poses[js], radius_m)
    allowed = table.lengths < limit[:, None]
    if i == 0 and start_direction is not None:
        allowed &= first_run_ok(table, start_direction, min_gear_run_m)
    last = js == n - 1
    if final_direction is not None and np.any(last):
        allowed &= ~last[:, None] | first_run_ok(table, final_direction, min_gear_run_m, from_end=True)
    if not np.any(allowed):  # as a rule when leaving a spot: no shorter word backs out first
        return None
    allowed &= gear_changes(table, np.full(js.size, before), after) <= old[:, None]
    # every allowed word, by stretch (farthest first) then length; coarse poses are checked
    # before any word is sampled (FootprintChecker.first_free_word)
    rows, words = np.nonzero(allowed & (table.lengths < limit[:, None]) & (table.lengths > 1e-9 * radius_m))
    if rows.size == 0:
        return None
    order = np.lexsort((words, table.lengths[rows, words], rows))
    rows, words = rows[order], words[order]
    start = tuple(poses[i].tolist())
    sampled: dict[int, tuple[FloatArray, FloatArray]] = {}

    def dense(k: int) -> FloatArray:
        sampled[k] = sample_path(start, table_path(table, int(rows[k]), int(words[k])), spacing_m)
        return sampled[k][0][1:]

    # one batch of up to 32 words: past the farthest stretch most words are blocked (on the
    # benchmark's leave paths all are), and a second batch would cost a second call of the checker
    hit = checker.first_free_word(table_words(table, rows, words, poses[i], spacing_m), dense,
                                  first_batch=SHORTCUT_FIRST_BATCH)
    if hit is None:
        return None
    new_poses, new_dirs = sampled[hit[0]]
    return int(rows[hit[0]]), new_poses[1:], new_dirs[1:]


def _single_replacement(poses: FloatArray, i: int, j: int, limit_m: float, before: float, after: float,
                        old_changes: float, checker: FootprintChecker, radius_m: float, spacing_m: float,
                        start_direction: int | None, final_direction: int | None,
                        min_gear_run_m: float) -> tuple[int, FloatArray, FloatArray] | None:
    """:func:`_replacement` for one pair, with the scalar Reeds-Shepp functions (one vectorised
    evaluation costs as much as a dozen scalar ones); the words come shortest first, so the
    first one at the limit ends the search."""
    a, b = tuple(poses[i]), tuple(poses[j])
    first_rule = start_direction if i == 0 else None
    final_rule = final_direction if j == poses.shape[0] - 1 else None
    tried: list[ReedsSheppPath] = []
    for path in reeds_shepp_paths(a, b, radius_m):
        if path.length_m >= limit_m:
            break
        if not path.obeys(first_rule, final_rule, min_gear_run_m):
            continue
        gears = [g for g in (before, *(math.copysign(1.0, ln) for _k, ln in path.segments), after) if g != 0.0]
        if sum(1 for g, h in itertools.pairwise(gears) if g != h) > old_changes:
            continue
        tried.append(path)
    hit = checker.first_free_rs_path(a, tried, spacing_m)
    return None if hit is None else (0, hit[1][1:], hit[2][1:])
