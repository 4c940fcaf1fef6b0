"""Shortcutting of a searched path with Reeds-Shepp curves.

The search moves on a lattice of 0.8 m arcs at five curvatures and pays for clearance, so its
path wiggles and keeps away from obstacles more than it must. This pass walks along the path
and replaces the longest stretch it can by the shortest collision-free Reeds-Shepp word between
its two ends, when that word is shorter and adds no direction change. It keeps the gear rules of
the goal (the first motion in ``start_direction``, the last in ``final_direction``), the turning
radius (every word is made of full-lock arcs and straights) and the collision checker's verdict.
"""

from __future__ import annotations

import math

import numpy as np

from annieway_gym.types import FloatArray
from fsm_baseline.planning.footprint import FootprintChecker
from fsm_baseline.planning.reeds_shepp import reeds_shepp_length, reeds_shepp_paths, sample_path

ANCHOR_SPACING_M = 1.0
MIN_GAIN_M = 0.05


def _cusps(directions: FloatArray) -> int:
    return int(np.count_nonzero(np.diff(directions) != 0)) if directions.size > 1 else 0


def shortcut_path(poses: FloatArray, directions: FloatArray, checker: FootprintChecker, radius_m: float,
                  spacing_m: float, start_direction: int | None = None, final_direction: int | None = None,
                  max_evaluations: int = 30, min_gear_run_m: float = 0.8) -> tuple[FloatArray, FloatArray]:
    """A path no longer than ``poses`` (N, 3) with gears ``directions`` (N,); see the module doc.

    A gear rule is only met by a first (last) run of at least ``min_gear_run_m`` in that gear.
    ``max_evaluations`` bounds the Reeds-Shepp evaluations (about 50 µs each), so the pass costs
    a few milliseconds at most.
    """
    n = poses.shape[0]
    if n < 3:
        return poses, directions
    step = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
    along = np.concatenate([[0.0], np.cumsum(step)])
    every = max(1, round(ANCHOR_SPACING_M / spacing_m))
    cusp_idx = np.flatnonzero(np.diff(directions[1:]) != 0) + 1
    anchors = np.unique(np.concatenate([np.arange(0, n, every), cusp_idx, [n - 1]]))
    out_poses: list[FloatArray] = [poses[:1]]
    out_dirs: list[FloatArray] = [directions[:1]]
    budget = max_evaluations
    k = 0
    while k < anchors.size - 1:
        i = int(anchors[k])
        replaced = False
        for m in range(anchors.size - 1, k + 1, -1):
            if budget <= 0:
                break
            j = int(anchors[m])
            old_len = along[j] - along[i]
            a, b = poses[i], poses[j]
            if math.hypot(b[0] - a[0], b[1] - a[1]) >= old_len - MIN_GAIN_M:
                continue
            budget -= 1
            if reeds_shepp_length(a, b, radius_m) >= old_len - MIN_GAIN_M:
                continue
            # gear changes at i, inside and at j (directions[k] is the gear arriving at pose k;
            # the gear arriving at i is that of the output so far)
            before = out_dirs[-1][-1:] if i > 0 else np.zeros(0)
            after = directions[j + 1: j + 2]
            old_cusps = _cusps(np.concatenate([before, directions[i + 1: j + 2]]))
            for path in reeds_shepp_paths(tuple(a), tuple(b), radius_m):
                if path.length_m >= old_len - MIN_GAIN_M:
                    break
                if not path.obeys(start_direction if i == 0 else None, final_direction if j == n - 1 else None,
                                  min_gear_run_m):
                    continue
                new_poses, new_dirs = sample_path(tuple(a), path, spacing_m)
                if _cusps(np.concatenate([before, new_dirs[1:], after])) > old_cusps:
                    continue
                if not checker.path_free(new_poses[1:]):
                    continue
                out_poses.append(new_poses[1:])
                out_dirs.append(new_dirs[1:])
                k = m
                replaced = True
                break
            if replaced:
                break
        if not replaced:
            nxt = int(anchors[k + 1])
            out_poses.append(poses[i + 1: nxt + 1])
            out_dirs.append(directions[i + 1: nxt + 1])
            k += 1
    new = np.concatenate(out_poses)
    dirs = np.concatenate(out_dirs)
    if dirs.size > 1:
        dirs[0] = dirs[1]
    return new, dirs
