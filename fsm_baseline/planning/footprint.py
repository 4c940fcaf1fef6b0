"""Vehicle footprint and the collision checker of the free-space planners.

The footprint is the car's rectangle around the rear-axle reference pose. A batch of poses is
checked in two stages, both vectorised:

1. quick accept: a few circles that cover the (inflated) rectangle are looked up in the
   distance field; a pose whose circles are all clear is free (most poses in open space);
2. exact check: the grid cells under the inflated rectangle, precomputed per heading bin as
   cell offsets, are gathered from the occupancy grid.

The inflation accounts for every discretisation error so that a pose declared free really is
free: the grid's half-cell (obstacle side and pose side), the heading bin, the distance the car
moves between two checked samples (``sweep_margin_m``) and a safety margin. A property test
checks returned paths against the exact polygons with shapely.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from shapely.geometry import Polygon

from annieway_gym.types import FloatArray, Pose2D
from fsm_baseline.planning.costmap import BoolArray, ObstacleGrid
from fsm_baseline.planning.params import CollisionParams, VehicleParams
from fsm_baseline.planning.reeds_shepp import ReedsSheppPath, WordSamples, path_words, sample_path


def footprint_corners(x_m: float, y_m: float, yaw_rad: float, vehicle: VehicleParams,
                      inflate_m: float = 0.0) -> FloatArray:
    """The 4 corners (counter-clockwise) of the footprint of a rear-axle pose."""
    rear = -vehicle.rear_overhang_m - inflate_m
    front = vehicle.rear_axle_to_front_m + inflate_m
    half = 0.5 * vehicle.width_m + inflate_m
    local = np.array([[rear, -half], [front, -half], [front, half], [rear, half]])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(local @ rot.T + np.array([x_m, y_m]), dtype=np.float64)


def footprint_polygon(pose: Pose2D | tuple[float, float, float], vehicle: VehicleParams,
                      inflate_m: float = 0.0) -> Polygon:
    """The footprint as a shapely polygon (for exact checks and plots)."""
    if isinstance(pose, Pose2D):
        x, y, yaw = pose.x_m, pose.y_m, pose.yaw_rad
    else:
        x, y, yaw = pose
    return Polygon(footprint_corners(x, y, yaw, vehicle, inflate_m))


# below this many coarse poses in a batch, checking a sparse subset first costs more (one more
# call) than it spares
SPARSE_STAGE_MIN_POSES = 400
# words whose remaining coarse poses are checked in one call after the sparse stage
REST_STAGE_WORDS = 8


# the footprint's cells are gathered in TILES_ALONG x TILES_ACROSS tiles (see _cells_clear)
TILES_ALONG = 4
TILES_ACROSS = 2


@dataclass(frozen=True)
class _Circles:
    offsets_m: FloatArray  # positions along the car axis, from the rear axle
    radius_m: float


def _covering_circles(vehicle: VehicleParams, inflate_m: float, count: int = 4) -> _Circles:
    length = vehicle.length_m + 2 * inflate_m
    width = vehicle.width_m + 2 * inflate_m
    step = length / count
    start = -vehicle.rear_overhang_m - inflate_m
    centres = start + step * (np.arange(count) + 0.5)
    return _Circles(np.asarray(centres, dtype=np.float64), math.hypot(0.5 * step, 0.5 * width))


class FootprintChecker:
    """Collision checks of rear-axle poses against one :class:`ObstacleGrid`."""

    def __init__(self, grid: ObstacleGrid, vehicle: VehicleParams, params: CollisionParams | None = None,
                 sweep_margin_m: float = 0.0) -> None:
        self.grid = grid
        self.vehicle = vehicle
        self.params = params or CollisionParams()
        res = grid.resolution_m
        bins = self.params.footprint_heading_bins
        self._bin_width_rad = 2 * math.pi / bins
        heading_margin = vehicle.corner_radius_m * 0.5 * self._bin_width_rad
        self.pose_margin_m = sweep_margin_m + self.params.safety_margin_m
        self.inflation_m = 2 * grid.cell_half_diagonal_m + heading_margin + self.pose_margin_m
        self._circles = _covering_circles(vehicle, self.pose_margin_m)
        # the quick reject needs the circle centres inside the car's own rectangle
        self._axis_reject = bool(np.all((self._circles.offsets_m >= -vehicle.rear_overhang_m)
                                        & (self._circles.offsets_m <= vehicle.rear_axle_to_front_m)))
        self._offsets = _footprint_offsets(vehicle, self.inflation_m, res, bins)
        self._pad = int(np.max(np.abs(self._offsets))) + 1
        self._tile_offsets, self._tile_centres, self._tile_radius_m = _footprint_tiles(
            vehicle, self.inflation_m, res, bins, TILES_ALONG, TILES_ACROSS)
        self._set_grid(grid)

    def _set_grid(self, grid: ObstacleGrid) -> None:
        """Pad the occupancy (padding counts as occupied) so one flat gather needs no clipping."""
        self.grid = grid
        pad = self._pad
        padded = np.pad(grid.occupied, pad, mode="constant", constant_values=True)
        self._occupied_flat = padded.ravel()
        self._stride = padded.shape[1]
        self._flat_tiles = (self._tile_offsets[..., 0] * self._stride + self._tile_offsets[..., 1]).astype(np.intp)

    def with_grid(self, grid: ObstacleGrid) -> FootprintChecker:
        """The same checker on another grid of the same resolution (offsets are reused)."""
        if abs(grid.resolution_m - self.grid.resolution_m) > 1e-12:
            raise ValueError("with_grid needs a grid of the same resolution")
        clone = object.__new__(FootprintChecker)
        clone.__dict__.update(self.__dict__)
        clone._set_grid(grid)
        return clone

    def free(self, poses: FloatArray) -> BoolArray:
        """Whether each pose ``(N, 3)`` (x, y, yaw of the rear axle) is collision-free."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if poses.shape[0] == 0:
            return np.ones(0, dtype=bool)
        ok = np.isfinite(poses).all(axis=1)
        result = np.zeros(poses.shape[0], dtype=bool)
        d = self._circle_distances(poses)
        quick = (d - 2 * self.grid.cell_half_diagonal_m > self._circles.radius_m).all(axis=1) & ok
        result[quick] = True
        # quick reject: a circle centre (a point on the car's axis, inside its rectangle) in an
        # occupied cell (distance 0); that cell is among the footprint's cells, so the exact
        # check would find it too
        blocked = (d <= 0.0).any(axis=1) if self._axis_reject else np.zeros(poses.shape[0], dtype=bool)
        rest = np.flatnonzero(~quick & ~blocked & ok)
        if rest.size:
            result[rest] = self._cells_clear(poses[rest])
        return result

    def all_free(self, poses: FloatArray) -> bool:
        return bool(np.all(self.free(poses)))

    def path_free(self, poses: FloatArray, coarse_stride: int = 8) -> bool:
        """Whether every pose of a densely sampled path is free: every ``coarse_stride``-th pose
        first, so that a blocked candidate curve is rejected at an eighth of the cost, then the rest."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if poses.shape[0] > 2 * coarse_stride:
            if not bool(np.all(self.free(poses[coarse_stride // 2::coarse_stride]))):
                return False
        return bool(np.all(self.free(poses)))

    def first_free_path(self, paths: list[FloatArray], coarse_stride: int = 8) -> int | None:
        """The index of the first of ``paths`` (each densely sampled, (N_k, 3)) that is entirely
        free, or None: the poses :meth:`path_free` checks first (every ``coarse_stride``-th) of
        all paths in one batch, then the rest of each path that passed, in order. The answer is
        the one :meth:`path_free` on each path in turn would give."""
        if not paths:
            return None
        coarse = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in paths]
        picks = [p[coarse_stride // 2::coarse_stride] if p.shape[0] > 2 * coarse_stride else p[:0] for p in coarse]
        sizes = np.array([q.shape[0] for q in picks])
        ok = self.free(np.concatenate(picks)) if sizes.sum() else np.ones(0, dtype=bool)
        bad = np.add.reduceat(~ok, np.concatenate([[0], np.cumsum(sizes)[:-1]])) if ok.size else np.zeros(len(paths))
        bad = np.where(sizes > 0, bad, 0)
        for k, p in enumerate(coarse):
            if bad[k] == 0 and self.all_free(p):
                return k
        return None

    def first_free_word(self, words: WordSamples, dense: Callable[[int], FloatArray], coarse_stride: int = 8,
                        first_batch: int = 8, sparse_every: int = 4,
                        check: Callable[[FloatArray], BoolArray] | None = None) -> tuple[int, FloatArray] | None:
        """The first of ``words`` (in their order) that is entirely free, with its dense poses
        ``dense(k)`` (the samples after its start, as the caller will use them), or None.

        The answer is the one :meth:`path_free` on ``dense(k)`` for each word in turn gives, but
        the coarse poses (every ``coarse_stride``-th) come straight from ``words`` for batches of
        growing size (``first_batch``, four times that, ...), every ``sparse_every``-th of them first,
        so a word rejected there is never sampled densely; only words whose coarse poses are all
        free are sampled and checked in full. (Every stage only rejects, on poses of the word's
        dense samples, so the answer is the same.) ``check`` (default :meth:`free`) checks the
        coarse poses (a caller may add poses of its own to a call).
        """
        check = self.free if check is None else check
        sizes = words.sizes
        n_words = sizes.size
        half = coarse_stride // 2
        lo, size = 0, max(1, first_batch)
        while lo < n_words:
            hi = min(n_words, lo + size)
            # sample q (1-based) of word k is dense pose q - 1; path_free checks dense[half::stride]
            n_coarse = np.where(sizes[lo:hi] > 2 * coarse_stride,
                                (sizes[lo:hi] - half - 1) // coarse_stride + 1, 0)
            total = int(n_coarse.sum())
            bad = np.zeros(hi - lo, dtype=bool)
            if total:
                rows = np.repeat(np.arange(lo, hi), n_coarse)
                first = np.concatenate([[0], np.cumsum(n_coarse)[:-1]])
                rank = np.arange(total) - np.repeat(first, n_coarse)
                q = half + 1 + coarse_stride * rank
                # the sparse stage pays for its call only when it can spare many coarse poses
                sparse = rank % sparse_every == sparse_every // 2
                if total <= SPARSE_STAGE_MIN_POSES:
                    self._reject_coarse(words, rows, q, np.ones(total, dtype=bool), bad, lo, check)
                else:
                    self._reject_coarse(words, rows, q, sparse, bad, lo, check)
                    # the rest of the coarse poses for the survivors in order, a few words at a
                    # time: the first word that passes everything is the answer, so the coarse
                    # poses of the words after it need not be computed
                    survivors = np.flatnonzero(~bad)
                    for c in range(0, survivors.size, REST_STAGE_WORDS):
                        chunk = survivors[c: c + REST_STAGE_WORDS]
                        in_chunk = np.zeros(hi - lo, dtype=bool)
                        in_chunk[chunk] = True
                        self._reject_coarse(words, rows, q, ~sparse & in_chunk[rows - lo], bad, lo, check)
                        hit = self._first_dense(chunk[~bad[chunk]], lo, dense)
                        if hit is not None:
                            return hit
                    lo, size = hi, 4 * size
                    continue
            hit = self._first_dense(np.flatnonzero(~bad), lo, dense)
            if hit is not None:
                return hit
            lo, size = hi, 4 * size
        return None

    @staticmethod
    def coarse_poses(words: WordSamples, k: int, coarse_stride: int = 8) -> FloatArray:
        """All the coarse poses :meth:`first_free_word` checks of word ``k`` (over all its stages),
        (n, 3): a word is rejected there iff one of them is blocked, so a caller may check them in
        a call of its own and then only the dense poses (none when the word is that short)."""
        size = int(words.sizes[k])
        half = coarse_stride // 2
        n_coarse = (size - half - 1) // coarse_stride + 1 if size > 2 * coarse_stride else 0
        q = half + 1 + coarse_stride * np.arange(n_coarse)
        return words.poses(np.full(n_coarse, k, dtype=np.intp), q) if n_coarse else np.zeros((0, 3))

    def _reject_coarse(self, words: WordSamples, rows: npt.NDArray[np.intp], q: npt.NDArray[np.intp],
                       stage: BoolArray, bad: BoolArray, lo: int, check: Callable[[FloatArray], BoolArray]) -> None:
        """Mark ``bad`` (words ``lo`` ...) the words with a blocked pose among their ``stage``
        coarse poses (those of words not already bad), in one call."""
        pick = stage & ~bad[rows - lo]
        if np.any(pick):
            blocked = ~check(words.poses(rows[pick], q[pick]))
            bad[np.unique(rows[pick][blocked]) - lo] = True

    def _first_dense(self, candidates: npt.NDArray[np.intp], lo: int,
                     dense: Callable[[int], FloatArray]) -> tuple[int, FloatArray] | None:
        """The first of words ``lo + candidates`` (in order) whose dense poses are all free."""
        for k in candidates.tolist():
            poses = dense(lo + k)
            if self.all_free(poses):
                return lo + k, poses
        return None

    def first_free_rs_path(self, start: Sequence[float], paths: Sequence[ReedsSheppPath], spacing_m: float,
                           first_batch: int = 8) -> tuple[int, FloatArray, FloatArray] | None:
        """The index of the first of ``paths`` (Reeds-Shepp paths from ``start``) that is entirely
        free, with its :func:`sample_path` samples (poses from the start, gears), or None; see
        :meth:`first_free_word`."""
        if not paths:
            return None
        sampled: dict[int, tuple[FloatArray, FloatArray]] = {}

        def dense(k: int) -> FloatArray:
            sampled[k] = sample_path(start, paths[k], spacing_m)
            return sampled[k][0][1:]

        hit = self.first_free_word(path_words(start, paths, spacing_m), dense, first_batch=first_batch)
        if hit is None:
            return None
        return hit[0], *sampled[hit[0]]

    def _circle_distances(self, poses: FloatArray) -> FloatArray:
        """The distance field at the cells of the covering circles' centres, (N, circles)."""
        c = np.cos(poses[:, 2])[:, None]
        s = np.sin(poses[:, 2])[:, None]
        off = self._circles.offsets_m[None, :]
        cx = poses[:, 0:1] + c * off
        cy = poses[:, 1:2] + s * off
        return self.grid.distance_at(cx, cy)

    def _cells_clear(self, poses: FloatArray) -> BoolArray:
        ix, iy = self.grid.cell_index(poses[:, 0], poses[:, 1])
        base = (ix + self._pad) * self._stride + (iy + self._pad)
        bins = np.rint(poses[:, 2] / self._bin_width_rad).astype(np.intp) % self._offsets.shape[0]
        # the footprint's cells come in tiles; a tile whose covering circle (around the tile's
        # centre, placed like the offsets at the reference cell's centre) is clear in the
        # distance field holds no occupied cell and is not gathered
        grid = self.grid
        res = grid.resolution_m
        cx = grid.origin_xy_m[0] + (ix + 0.5) * res
        cy = grid.origin_xy_m[1] + (iy + 0.5) * res
        centres = self._tile_centres[bins]
        d = grid.distance_at(cx[:, None] + centres[:, :, 0], cy[:, None] + centres[:, :, 1])
        pose_idx, tile_idx = np.nonzero(~(d - grid.cell_half_diagonal_m > self._tile_radius_m))
        blocked = np.zeros(poses.shape[0], dtype=bool)
        if pose_idx.size:
            cells = base[pose_idx, None] + self._flat_tiles[bins[pose_idx], tile_idx]
            blocked[pose_idx[self._occupied_flat[cells].any(axis=1)]] = True
        return ~blocked

    def clearance_m(self, poses: FloatArray) -> FloatArray:
        """Approximate distance from the car's sides to the nearest obstacle (for the cost)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        v = self.vehicle
        along = np.array([-v.rear_overhang_m + 0.5 * v.width_m, v.rear_axle_to_centre_m,
                          v.rear_axle_to_front_m - 0.5 * v.width_m])
        cx = poses[:, 0:1] + np.cos(poses[:, 2])[:, None] * along[None, :]
        cy = poses[:, 1:2] + np.sin(poses[:, 2])[:, None] * along[None, :]
        return np.asarray(np.min(self.grid.distance_at(cx, cy), axis=1) - 0.5 * v.width_m)


@functools.lru_cache(maxsize=8)
def _footprint_offsets(vehicle: VehicleParams, inflate_m: float, res: float, bins: int) -> npt.NDArray[np.intp]:
    """Cell offsets (relative to the reference cell) covered by the inflated footprint, per heading bin.

    Rows are padded with repeats of their first offset so that one array holds every bin. They
    depend on the car, the margins, the resolution and the bins only, so they are kept for the
    next checker (a K-turn builds its planner on every call); the array is read-only.
    """
    reach = vehicle.corner_radius_m + inflate_m + res
    n = math.ceil(reach / res)
    mx, my = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
    ox = mx.ravel()
    oy = my.ravel()
    px = ox * res
    py = oy * res
    rear = -vehicle.rear_overhang_m - inflate_m
    front = vehicle.rear_axle_to_front_m + inflate_m
    half = 0.5 * vehicle.width_m + inflate_m
    per_bin: list[npt.NDArray[np.intp]] = []
    for b in range(bins):
        yaw = b * 2 * math.pi / bins
        c, s = math.cos(yaw), math.sin(yaw)
        lon = c * px + s * py
        lat = -s * px + c * py
        inside = (lon >= rear) & (lon <= front) & (np.abs(lat) <= half)
        per_bin.append(np.column_stack([ox[inside], oy[inside]]).astype(np.intp))
    k = max(len(a) for a in per_bin)
    out = np.empty((bins, k, 2), dtype=np.intp)
    for b, a in enumerate(per_bin):
        out[b, : len(a)] = a
        out[b, len(a):] = a[0]
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=8)
def _footprint_tiles(vehicle: VehicleParams, inflate_m: float, res: float, bins: int, n_along: int,
                     n_across: int) -> tuple[npt.NDArray[np.intp], FloatArray, float]:
    """The cells of :func:`_footprint_offsets`, per heading bin, split into ``n_along`` x
    ``n_across`` tiles of the inflated rectangle: offsets (bins, tiles, K, 2) (each tile padded
    with repeats of one of its cells), the tile centres relative to the reference cell's centre
    (bins, tiles, 2), and the radius of a circle around a centre that covers its tile."""
    offsets = _footprint_offsets(vehicle, inflate_m, res, bins)
    rear = -vehicle.rear_overhang_m - inflate_m
    front = vehicle.rear_axle_to_front_m + inflate_m
    half = 0.5 * vehicle.width_m + inflate_m
    tile_len = (front - rear) / n_along
    tile_wid = 2.0 * half / n_across
    n_tiles = n_along * n_across
    lon_c = rear + (np.arange(n_along) + 0.5) * tile_len
    lat_c = -half + (np.arange(n_across) + 0.5) * tile_wid
    tl, tw = (g.ravel() for g in np.meshgrid(lon_c, lat_c, indexing="ij"))
    centres = np.empty((bins, n_tiles, 2))
    per_bin: list[tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]] = []
    for b in range(bins):
        row = offsets[b]
        # the padding of a row repeats its first cell; every cell of the footprint occurs once
        real = np.ones(row.shape[0], dtype=bool)
        real[1:] = np.any(row[1:] != row[0], axis=1)
        cells = row[real]
        yaw = b * 2 * math.pi / bins
        c, s = math.cos(yaw), math.sin(yaw)
        px, py = cells[:, 0] * res, cells[:, 1] * res
        lon = c * px + s * py
        lat = -s * px + c * py
        i = np.minimum(np.maximum(np.floor((lon - rear) / tile_len).astype(np.intp), 0), n_along - 1)
        j = np.minimum(np.maximum(np.floor((lat + half) / tile_wid).astype(np.intp), 0), n_across - 1)
        tile = i * n_across + j
        per_bin.append((cells[np.argsort(tile, kind="stable")], np.bincount(tile, minlength=n_tiles)))
        centres[b, :, 0] = c * tl - s * tw
        centres[b, :, 1] = s * tl + c * tw
    k = max(int(counts.max()) for _cells, counts in per_bin)
    out = np.empty((bins, n_tiles, k, 2), dtype=np.intp)
    for b, (cells, counts) in enumerate(per_bin):
        start = 0
        for t in range(n_tiles):
            m = int(counts[t])
            tile_cells = cells[start: start + m] if m else cells[:1]  # an empty tile: any footprint cell
            out[b, t, : len(tile_cells)] = tile_cells
            out[b, t, len(tile_cells):] = tile_cells[0]
            start += m
    out.flags.writeable = False
    centres.flags.writeable = False
    # the covering radius, with a margin for rounding: a tile is skipped only when provably clear
    return out, centres, math.hypot(0.5 * tile_len, 0.5 * tile_wid) + 1e-9
