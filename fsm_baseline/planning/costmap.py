"""The obstacle grid of a planning problem and its distance field.

A cell is occupied when its square may touch an obstacle or leave the drivable area: obstacles
are grown by half a cell diagonal and the drivable area shrunk by as much before cell centres
are tested. That makes the grid conservative, which the footprint checker relies on. The
Euclidean distance field (``scipy.ndimage.distance_transform_edt``) feeds both the quick
footprint test and the obstacle-sensitive cost of the search.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
from scipy import ndimage
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from annieway_gym.types import FloatArray, StaticObstacle

BoolArray = npt.NDArray[np.bool_]


class PlanningInputError(ValueError):
    """A planning problem that cannot be searched (empty perimeter, bad polygon, NaN pose)."""


def polygon_from_points(points: Sequence[tuple[float, float]] | FloatArray, what: str = "polygon") -> Polygon:
    """A valid shapely polygon from vertices; raises :class:`PlanningInputError` if there is none."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 3:
        raise PlanningInputError(f"{what} needs at least 3 vertices, got {len(pts)}")
    if not np.all(np.isfinite(pts)):
        raise PlanningInputError(f"{what} has a NaN or infinite vertex")
    poly = Polygon(pts)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
        polys = [g for g in getattr(poly, "geoms", [poly]) if isinstance(g, Polygon)]
        if not polys:
            raise PlanningInputError(f"{what} is degenerate")
        poly = max(polys, key=lambda g: g.area)
    if poly.area <= 1e-6:
        raise PlanningInputError(f"{what} has no area")
    return poly


@dataclass(frozen=True)
class ObstacleGrid:
    """Occupancy and distance field on a regular grid; index ``[ix, iy]``, cell centres at
    ``origin + (i + 0.5) * resolution``."""

    origin_xy_m: tuple[float, float]
    resolution_m: float
    occupied: BoolArray
    distance_m: FloatArray
    drivable: BaseGeometry
    obstacles: BaseGeometry

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))

    @property
    def cell_half_diagonal_m(self) -> float:
        return self.resolution_m * math.sqrt(0.5)

    def cell_index(self, x_m: FloatArray, y_m: FloatArray) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
        """Cell indices of points, clipped to the grid (the border ring is always occupied)."""
        ix = np.floor((np.asarray(x_m) - self.origin_xy_m[0]) / self.resolution_m).astype(np.intp)
        iy = np.floor((np.asarray(y_m) - self.origin_xy_m[1]) / self.resolution_m).astype(np.intp)
        # np.maximum / np.minimum: what np.clip does, without its Python-level overhead
        np.minimum(np.maximum(ix, 0, out=ix), self.occupied.shape[0] - 1, out=ix)
        np.minimum(np.maximum(iy, 0, out=iy), self.occupied.shape[1] - 1, out=iy)
        return ix, iy

    def distance_at(self, x_m: FloatArray, y_m: FloatArray) -> FloatArray:
        """Distance field at the cells of the points (a lower bound needs ``- 2 * half diagonal``)."""
        ix, iy = self.cell_index(x_m, y_m)
        return self.distance_m[ix, iy]

    def contains(self, x_m: float, y_m: float) -> bool:
        """Whether a point is inside the grid's extent."""
        ox, oy = self.origin_xy_m
        nx, ny = self.shape
        return ox <= x_m < ox + nx * self.resolution_m and oy <= y_m < oy + ny * self.resolution_m

    def with_obstacles(self, polygons: Iterable[BaseGeometry]) -> ObstacleGrid:
        """A copy with more obstacles rasterised in (the distance field is recomputed)."""
        polys = [p for p in polygons if not p.is_empty]
        if not polys:
            return self
        occupied = self.occupied.copy()
        _rasterise_into(occupied, self.origin_xy_m, self.resolution_m, polys, inside=True)
        union = shapely.union_all([self.obstacles, *polys])
        return ObstacleGrid(self.origin_xy_m, self.resolution_m, occupied, _distance_field(occupied, self.resolution_m),
                            self.drivable, union)


def _cell_centres(origin: tuple[float, float], res: float, ix0: int, ix1: int, iy0: int,
                  iy1: int) -> tuple[FloatArray, FloatArray]:
    xs = origin[0] + (np.arange(ix0, ix1) + 0.5) * res
    ys = origin[1] + (np.arange(iy0, iy1) + 0.5) * res
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return gx, gy


def _rasterise_into(occupied: BoolArray, origin: tuple[float, float], res: float,
                    polygons: Sequence[BaseGeometry], inside: bool) -> None:
    """Mark every cell whose square may touch one of ``polygons`` (grown by half a diagonal)."""
    grow = res * math.sqrt(0.5) + 1e-9
    nx, ny = occupied.shape
    for poly in polygons:
        grown = poly.buffer(grow)
        minx, miny, maxx, maxy = grown.bounds
        ix0 = max(0, math.floor((minx - origin[0]) / res))
        iy0 = max(0, math.floor((miny - origin[1]) / res))
        ix1 = min(nx, math.ceil((maxx - origin[0]) / res) + 1)
        iy1 = min(ny, math.ceil((maxy - origin[1]) / res) + 1)
        if ix0 >= ix1 or iy0 >= iy1:
            continue
        gx, gy = _cell_centres(origin, res, ix0, ix1, iy0, iy1)
        hit = shapely.contains_xy(grown, gx, gy)
        occupied[ix0:ix1, iy0:iy1] |= hit if inside else ~hit


def _distance_field(occupied: BoolArray, res: float) -> FloatArray:
    if not occupied.any():
        return np.full(occupied.shape, np.inf)
    return np.asarray(ndimage.distance_transform_edt(~occupied), dtype=np.float64) * res


def build_grid(drivable: BaseGeometry, obstacles: Iterable[BaseGeometry] = (), resolution_m: float = 0.1,
               padding_m: float = 1.0) -> ObstacleGrid:
    """Rasterise the drivable area (everything outside it is occupied) and the obstacles."""
    if drivable.is_empty or drivable.area <= 1e-6:
        raise PlanningInputError("the drivable area is empty")
    if not resolution_m > 0:
        raise PlanningInputError(f"grid resolution must be > 0, got {resolution_m}")
    minx, miny, maxx, maxy = drivable.bounds
    origin = (minx - padding_m, miny - padding_m)
    nx = math.ceil((maxx - minx + 2 * padding_m) / resolution_m)
    ny = math.ceil((maxy - miny + 2 * padding_m) / resolution_m)
    if nx * ny > 40_000_000:
        raise PlanningInputError(f"the drivable area is too large for a {resolution_m} m grid ({nx} x {ny} cells)")
    gx, gy = _cell_centres(origin, resolution_m, 0, nx, 0, ny)
    shrunk = drivable.buffer(-(resolution_m * math.sqrt(0.5) + 1e-9))
    occupied = ~shapely.contains_xy(shrunk, gx, gy) if not shrunk.is_empty else np.ones((nx, ny), dtype=bool)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    polys = [p for p in obstacles if not p.is_empty]
    _rasterise_into(occupied, origin, resolution_m, polys, inside=True)
    union = shapely.union_all(polys) if polys else Polygon()
    return ObstacleGrid(origin, resolution_m, occupied, _distance_field(occupied, resolution_m), drivable, union)


def obstacle_polygons(static_obstacles: Iterable[StaticObstacle]) -> list[Polygon]:
    """Shapely polygons of the contract's static obstacles (invalid ones repaired)."""
    return [polygon_from_points(o.polygon_m, f"obstacle {o.obstacle_id}") for o in static_obstacles]
