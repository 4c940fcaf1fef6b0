"""Geometry helpers: the local metric frame of a map, polylines, angles.

Lat/lon are projected to a local East-North-Up tangent plane around the map origin with pymap3d
(the exact WGS84 geodetic -> ENU transform), so distances in metres are right over the whole map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pymap3d

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LocalFrame:
    """A local tangent plane: x east, y north, metres, origin at (``lat0_deg``, ``lon0_deg``)."""

    lat0_deg: float
    lon0_deg: float

    def to_xy(self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Project WGS84 degrees to local metres (vectorised)."""
        e, n, _ = pymap3d.geodetic2enu(np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float),
                                       0.0, self.lat0_deg, self.lon0_deg, 0.0)
        return np.asarray(e, dtype=float), np.asarray(n, dtype=float)

    @classmethod
    def centred_on(cls, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike) -> LocalFrame:
        """The frame whose origin is the centre of the bounding box of the given points."""
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        return cls(float((lat.min() + lat.max()) / 2.0), float((lon.min() + lon.max()) / 2.0))

    def to_latlon(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        lat, lon, _ = pymap3d.enu2geodetic(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float), 0.0,
                                           self.lat0_deg, self.lon0_deg, 0.0)
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)


def wrap_angle(angle_rad: float) -> float:
    """Wrap to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def polyline_length(points: FloatArray) -> float:
    if len(points) < 2:
        return 0.0
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T)))


def cumulative_length(points: FloatArray) -> FloatArray:
    """Arc length at each vertex of an (N, 2) polyline, starting at 0."""
    if len(points) < 2:
        return np.zeros(len(points))
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])


def project_on_polyline(points: FloatArray, x_m: float, y_m: float) -> tuple[float, float, float, float]:
    """Closest point of an (N, 2) polyline to (x, y).

    Returns ``(distance_m, station_m, heading_rad, signed_offset_m)``: the offset is positive to
    the left of the direction of travel.
    """
    p = np.array([x_m, y_m])
    if len(points) == 1:
        d = float(np.hypot(*(p - points[0])))
        return d, 0.0, 0.0, d
    a = points[:-1]
    seg = points[1:] - a
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    t = np.clip(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0, 1.0)
    closest = a + seg * t[:, None]
    dist = np.hypot(*(p - closest).T)
    i = int(np.argmin(dist))
    station = float(cumulative_length(points)[i] + t[i] * math.sqrt(seg_len2[i]))
    heading = math.atan2(seg[i, 1], seg[i, 0])
    rel = p - closest[i]
    offset = math.copysign(float(dist[i]), seg[i, 0] * rel[1] - seg[i, 1] * rel[0])
    return float(dist[i]), station, heading, offset


def interpolate_polyline(points: FloatArray, station_m: float) -> tuple[float, float, float]:
    """Point and heading at arc length ``station_m`` (clamped to the polyline)."""
    s = cumulative_length(points)
    if len(points) == 1:
        return float(points[0, 0]), float(points[0, 1]), 0.0
    station = min(max(station_m, 0.0), float(s[-1]))
    i = int(np.clip(np.searchsorted(s, station, side="right") - 1, 0, len(points) - 2))
    seg = points[i + 1] - points[i]
    ds = max(float(s[i + 1] - s[i]), 1e-12)
    t = (station - float(s[i])) / ds
    x, y = points[i] + t * seg
    return float(x), float(y), math.atan2(seg[1], seg[0])


def resample_polyline(points: FloatArray, step_m: float) -> FloatArray:
    """Points every ``step_m`` along the polyline, both ends kept."""
    s = cumulative_length(points)
    if len(points) < 2 or s[-1] <= 0:
        return points.copy()
    n = max(math.ceil(s[-1] / step_m), 1)
    stations = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(stations, s, points[:, 0]), np.interp(stations, s, points[:, 1])])


def hermite_curve(p0: FloatArray, yaw0: float, p1: FloatArray, yaw1: float, step_m: float = 1.0) -> FloatArray:
    """A cubic Hermite curve from ``p0`` heading ``yaw0`` to ``p1`` heading ``yaw1``.

    Used for the implied lanes through intersections (DARPA: exits connect to entries; the
    geometry between them is ours to choose). Tangent length is the chord length, which gives
    near-circular quarter turns.
    """
    chord = float(np.hypot(*(p1 - p0)))
    if chord < 1e-6:
        return np.vstack([p0, p1])
    n = max(math.ceil(chord * 1.6 / step_m), 2)
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    m0 = chord * np.array([math.cos(yaw0), math.sin(yaw0)])
    m1 = chord * np.array([math.cos(yaw1), math.sin(yaw1)])
    h00 = 2 * t**3 - 3 * t**2 + 1
    h10 = t**3 - 2 * t**2 + t
    h01 = -2 * t**3 + 3 * t**2
    h11 = t**3 - t**2
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1

