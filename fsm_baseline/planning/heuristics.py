"""The two heuristics of the zone planner (Ziegler, Werling, Schröder 2008; Dolgov et al. 2008).

* non-holonomic without obstacles: the Reeds-Shepp distance (circle/tangent/circle paths with
  reversing), exact for an empty world, so it never overestimates a path that respects the
  turning radius;
* holonomic with obstacles: the 2-D shortest distance of the reference point around obstacles,
  by Dijkstra on a coarse 8-connected grid from the goal. It is scaled and offset so it stays a
  lower bound (see :class:`HolonomicHeuristic`).

The search takes the maximum of the two (or only the first for the K-turn, paper §IV-B3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from annieway_gym.types import FloatArray
from fsm_baseline.planning.costmap import ObstacleGrid
from fsm_baseline.planning.reeds_shepp import reeds_shepp_length

# An 8-connected grid path is at most this much longer than the straight line it follows (at 22.5°).
OCTILE_OVERESTIMATE = math.sqrt(4.0 - 2.0 * math.sqrt(2.0))


class NonholonomicHeuristic:
    """Reeds-Shepp distance to a fixed goal, in metres."""

    def __init__(self, goal_xyyaw: Sequence[float], turning_radius_m: float) -> None:
        self.goal = (float(goal_xyyaw[0]), float(goal_xyyaw[1]), float(goal_xyyaw[2]))
        self.turning_radius_m = turning_radius_m

    def __call__(self, x_m: float, y_m: float, yaw_rad: float) -> float:
        return reeds_shepp_length((x_m, y_m, yaw_rad), self.goal, self.turning_radius_m)


class HolonomicHeuristic:
    """Shortest 2-D distance of the reference point to the goal around obstacles.

    A coarse cell is blocked only when no point in it can hold the reference point (the rear
    axle, at least half a car width from every obstacle). Dijkstra distances between cell centres
    overestimate the Euclidean length by at most the octile factor, so they are divided by it and
    reduced by one coarse cell diagonal to stay admissible.
    """

    def __init__(self, grid: ObstacleGrid, goal_xy_m: tuple[float, float], resolution_m: float,
                 reference_clearance_m: float) -> None:
        self.resolution_m = resolution_m
        minx, miny = grid.origin_xy_m
        nx_f, ny_f = grid.shape
        extent_x = nx_f * grid.resolution_m
        extent_y = ny_f * grid.resolution_m
        self.origin_xy_m = (minx, miny)
        nx = max(1, math.ceil(extent_x / resolution_m))
        ny = max(1, math.ceil(extent_y / resolution_m))
        xs = minx + (np.arange(nx) + 0.5) * resolution_m
        ys = miny + (np.arange(ny) + 0.5) * resolution_m
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        # upper bound of the true clearance anywhere in the coarse cell
        clearance_upper = (grid.distance_at(gx, gy) + 2 * grid.cell_half_diagonal_m
                           + resolution_m * math.sqrt(0.5))
        free = clearance_upper >= reference_clearance_m
        gi = int(np.clip(math.floor((goal_xy_m[0] - minx) / resolution_m), 0, nx - 1))
        gj = int(np.clip(math.floor((goal_xy_m[1] - miny) / resolution_m), 0, ny - 1))
        free[gi, gj] = True
        self.distance_m = _grid_dijkstra(free, (gi, gj), resolution_m)
        self.distance_m = np.maximum(0.0, self.distance_m / OCTILE_OVERESTIMATE - math.sqrt(2.0) * resolution_m)
        self.shape = (nx, ny)

    def __call__(self, x_m: float, y_m: float) -> float:
        i = math.floor((x_m - self.origin_xy_m[0]) / self.resolution_m)
        j = math.floor((y_m - self.origin_xy_m[1]) / self.resolution_m)
        if not (0 <= i < self.shape[0] and 0 <= j < self.shape[1]):
            return math.inf
        return float(self.distance_m[i, j])

    def at(self, x_m: FloatArray, y_m: FloatArray) -> FloatArray:
        """Vectorised lookup (``inf`` outside the grid)."""
        i = np.floor((np.asarray(x_m) - self.origin_xy_m[0]) / self.resolution_m).astype(np.intp)
        j = np.floor((np.asarray(y_m) - self.origin_xy_m[1]) / self.resolution_m).astype(np.intp)
        inside = (i >= 0) & (i < self.shape[0]) & (j >= 0) & (j < self.shape[1])
        out = np.full(i.shape, np.inf)
        out[inside] = self.distance_m[i[inside], j[inside]]
        return out


def _grid_dijkstra(free: np.ndarray, source: tuple[int, int], res: float) -> FloatArray:
    nx, ny = free.shape
    index = np.full(free.shape, -1, dtype=np.int64)
    idx = np.flatnonzero(free.ravel())
    index.ravel()[idx] = np.arange(idx.size)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = free[max(0, -di): nx - max(0, di), max(0, -dj): ny - max(0, dj)]
        b = free[max(0, di): nx - max(0, -di) or None, max(0, dj): ny - max(0, -dj) or None]
        both = a & b
        ia = index[max(0, -di): nx - max(0, di), max(0, -dj): ny - max(0, dj)][both]
        ib = index[max(0, di): nx - max(0, -di) or None, max(0, dj): ny - max(0, -dj) or None][both]
        rows.append(ia)
        cols.append(ib)
        vals.append(np.full(ia.size, res * math.hypot(di, dj)))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    graph = coo_matrix((v, (r, c)), shape=(idx.size, idx.size)).tocsr()
    src = int(index[source])
    dist = dijkstra(graph, directed=False, indices=src)
    out = np.full(free.shape, np.inf)
    out.ravel()[idx] = dist
    return out


class HeuristicCache:
    """Holonomic heuristics by (grid, goal cell): a replan towards the same goal on the same map
    (every cycle the path is blocked) reuses the Dijkstra instead of repeating it.

    Grids are immutable; the cache holds a reference to each grid, so identity is a safe key.
    """

    def __init__(self, max_entries: int = 8) -> None:
        self.max_entries = max_entries
        self._entries: dict[tuple[int, int, int, float, float], tuple[ObstacleGrid, HolonomicHeuristic]] = {}

    def get(self, grid: ObstacleGrid, goal_xy_m: tuple[float, float], resolution_m: float,
            reference_clearance_m: float) -> HolonomicHeuristic:
        minx, miny = grid.origin_xy_m
        key = (id(grid), math.floor((goal_xy_m[0] - minx) / resolution_m),
               math.floor((goal_xy_m[1] - miny) / resolution_m), resolution_m, reference_clearance_m)
        hit = self._entries.get(key)
        if hit is not None and hit[0] is grid:
            return hit[1]
        heuristic = HolonomicHeuristic(grid, goal_xy_m, resolution_m, reference_clearance_m)
        if len(self._entries) >= self.max_entries:
            self._entries.pop(next(iter(self._entries)))
        self._entries[key] = (grid, heuristic)
        return heuristic
