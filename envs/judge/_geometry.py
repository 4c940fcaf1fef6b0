"""Vectorised footprint geometry: oriented boxes, their overlap, points projected on a polyline.

Everything is numpy over arrays of boxes so that a frame costs O(objects) array work.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
_LON_SIGN = np.array([1.0, -1.0, -1.0, 1.0])
_LAT_SIGN = np.array([1.0, 1.0, -1.0, -1.0])
_CHUNK = 6  # segments per run of :meth:`Polyline._nearest_segment`'s scan
_CHUNK_MARGIN_M = 1e-9  # far above the rounding of distances on map coordinates (~1e-12 m)
_NEAR_MARGIN_M = 1e-6  # :meth:`Polyline.surely_near`'s margin over rounding


def box_corners(x_m: npt.ArrayLike, y_m: npt.ArrayLike, yaw_rad: npt.ArrayLike, length_m: npt.ArrayLike,
                width_m: npt.ArrayLike) -> FloatArray:
    """Corners (..., 4, 2) of boxes centred at (x, y): front-left, rear-left, rear-right, front-right."""
    x, y, yaw, length, width = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in
                                                     (x_m, y_m, yaw_rad, length_m, width_m)))
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    lon = (length / 2.0)[..., None] * _LON_SIGN  # a product with +-1 is exact: the same as stacking +-hl
    lat = (width / 2.0)[..., None] * _LAT_SIGN
    out = np.empty((*x.shape, 4, 2))
    out[..., 0] = x[..., None] + lon * c - lat * s
    out[..., 1] = y[..., None] + lon * s + lat * c
    return out


def boxes_overlap(a: FloatArray, b: FloatArray) -> BoolArray:
    """Whether rectangles ``a`` and ``b`` (..., 4, 2) intersect (separating-axis test, broadcast)."""
    a, b = np.broadcast_arrays(a, b)
    axes = np.concatenate([a[..., 1:3, :] - a[..., 0:2, :], b[..., 1:3, :] - b[..., 0:2, :]], axis=-2)
    pa = np.einsum("...ck,...ak->...ac", a, axes)
    pb = np.einsum("...ck,...ak->...ac", b, axes)
    separated = (pa.max(axis=-1) < pb.min(axis=-1)) | (pb.max(axis=-1) < pa.min(axis=-1))
    return np.asarray(~separated.any(axis=-1))


def ego_frame(x_m: float, y_m: float, yaw_rad: float, px: FloatArray, py: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Points in the frame of a pose: (longitudinal ahead, lateral to the left)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    dx, dy = px - x_m, py - y_m
    return dx * c + dy * s, -dx * s + dy * c


def _scan(rows: list[tuple[float, float, float, float, float]], j0: int, j1: int, qx: float, qy: float,
          pick: tuple[float, int, float, float, float, float]) -> tuple[float, int, float, float, float, float]:
    """``pick`` (squared distance, index, raw t, clamped t, rx, ry) after segments ``j0:j1``: a nearer segment,
    or an equally near one of lower index, replaces it (so the pick is the first nearest of a full scan
    whatever order the runs are scanned in). :meth:`Polyline.project`'s element-wise operations in order."""
    best, bi, btr, bt, brx, bry = pick
    j = j0
    for ax, ay, sx, sy, l2 in rows[j0:j1]:
        rx, ry = qx - ax, qy - ay
        tr = (rx * sx + ry * sy) / l2
        t = 0.0 if tr < 0.0 else tr  # np.maximum(tr, 0.0)
        t = 1.0 if t > 1.0 else t  # np.minimum(t, 1.0)
        ex, ey = qx - (ax + sx * t), qy - (ay + sy * t)
        d2 = ex * ex + ey * ey
        if d2 < best or (d2 == best and j < bi):
            best, bi, btr, bt, brx, bry = d2, j, tr, t, rx, ry
        j += 1
    return best, bi, btr, bt, brx, bry


class Polyline:
    """A polyline with its arc lengths, projecting many points at once."""

    __slots__ = ("_chunks", "_cum_l", "_heading_l", "_rows", "_seg_len_l", "_turn_cos", "a", "ax", "ay", "cum",
                 "length_m", "points", "seg", "seg_len", "seg_len2", "sx", "sy")

    def __init__(self, points: FloatArray) -> None:
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(pts) == 1:
            pts = np.vstack([pts, pts + np.array([1e-3, 0.0])])
        self.points = pts
        self.a = pts[:-1]
        self.seg = pts[1:] - pts[:-1]
        self.seg_len2 = np.maximum(np.einsum("ij,ij->i", self.seg, self.seg), 1e-12)
        self.seg_len = np.sqrt(self.seg_len2)
        self.cum = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.length_m = float(self.cum[-1])
        self.ax, self.ay = self.a[:, 0].copy(), self.a[:, 1].copy()
        self.sx, self.sy = self.seg[:, 0].copy(), self.seg[:, 1].copy()
        self._rows: list[tuple[float, float, float, float, float]] | None = None
        self._turn_cos: float | None = None
        self._cum_l: list[float] | None = None
        self._seg_len_l: list[float] | None = None
        self._heading_l: list[float] | None = None
        self._chunks: list[tuple[int, int, float, float, float]] | None = None  # see ``_nearest_segment``

    def min_turn_cos(self) -> float:
        """The smallest cosine of the turn between consecutive segments (1.0 for one segment), less a margin."""
        if self._turn_cos is None:
            ux, uy = self.sx / self.seg_len, self.sy / self.seg_len
            dots = ux[:-1] * ux[1:] + uy[:-1] * uy[1:]
            self._turn_cos = float(dots.min()) - 1e-9 if len(dots) else 1.0
        return self._turn_cos

    def _seg_rows(self) -> list[tuple[float, float, float, float, float]]:
        """Per segment (start x, start y, x step, y step, squared length) as Python floats."""
        rows = self._rows
        if rows is None:
            rows = self._rows = list(zip(self.ax.tolist(), self.ay.tolist(), self.sx.tolist(), self.sy.tolist(),
                                         self.seg_len2.tolist(), strict=True))
            self._cum_l = self.cum.tolist()
            self._seg_len_l = self.seg_len.tolist()
        return rows

    def point_at(self, station_m: float) -> tuple[float, float]:
        """The point at an arc length along the line, the first segment extended before its start (a bound's
        reference point, not a value any result is made of)."""
        rows = self._seg_rows()
        cum, seg_len = self._cum_l, self._seg_len_l
        assert cum is not None and seg_len is not None
        i = min(max(bisect.bisect_right(cum, station_m) - 1, 0), len(cum) - 2)
        f = (station_m - cum[i]) / seg_len[i]
        ax, ay, sx, sy, _ = rows[i]
        return ax + f * sx, ay + f * sy

    def _segment_chunks(self) -> list[tuple[int, int, float, float, float]]:
        """Runs of ``_CHUNK`` segments as (first, end, centre x, centre y, radius): every point of the run's segments
        is within the radius of the centre (it holds both ends of each, inflated far above rounding)."""
        chunks = self._chunks
        if chunks is None:
            rows = self._seg_rows()
            chunks = self._chunks = []
            for j0 in range(0, len(rows), _CHUNK):
                j1 = min(j0 + _CHUNK, len(rows))
                xs = [r[0] for r in rows[j0:j1]] + [rows[j1 - 1][0] + rows[j1 - 1][2]]
                ys = [r[1] for r in rows[j0:j1]] + [rows[j1 - 1][1] + rows[j1 - 1][3]]
                cx, cy = 0.5 * (min(xs) + max(xs)), 0.5 * (min(ys) + max(ys))
                r = max(math.hypot(px - cx, py - cy) for px, py in zip(xs, ys, strict=True))
                chunks.append((j0, j1, cx, cy, r * (1.0 + 1e-9) + _CHUNK_MARGIN_M))
        return chunks

    def _nearest_segment(self, qx: float, qy: float) -> tuple[int, float, float, float, float]:
        """The first nearest segment of the point as :meth:`project`'s ``argmin`` picks it: (index, raw t, clamped t,
        rx, ry), on Python floats with :meth:`project`'s element-wise operations in the same order.

        A long line is scanned by runs of segments (see :meth:`_segment_chunks`): the run whose circle is nearest
        first, then the others in order, passing over those whose circle is farther than the nearest segment so
        far (by more than any rounding: they hold only strictly farther segments); ties go to the lower index,
        so the pick is the full scan's.
        """
        rows = self._seg_rows()
        pick = (math.inf, 0, 0.0, 0.0, 0.0, 0.0)
        if len(rows) <= 2 * _CHUNK:
            return _scan(rows, 0, len(rows), qx, qy, pick)[1:]
        sqrt = math.sqrt
        chunks = self._segment_chunks()
        bounds = [sqrt((qx - cx) * (qx - cx) + (qy - cy) * (qy - cy)) - r for _, _, cx, cy, r in chunks]
        first = bounds.index(min(bounds))
        reach = math.inf
        for c in (first, *range(len(chunks))):
            if c == first and reach < math.inf:
                continue  # scanned first
            if bounds[c] > reach:
                continue
            pick = _scan(rows, chunks[c][0], chunks[c][1], qx, qy, pick)
            reach = sqrt(pick[0]) + _CHUNK_MARGIN_M
        return pick[1:]

    def _project_xy(self, qx: float, qy: float) -> tuple[float, float, int]:
        """(station, offset, segment index) of one point as :meth:`project` gives them (finite inputs)."""
        bi, btr, bt, brx, bry = self._nearest_segment(qx, qy)
        rows = self._rows
        cum, seg_len_l = self._cum_l, self._seg_len_l
        assert rows is not None and cum is not None and seg_len_l is not None
        ti = bt
        if bi == 0 and btr < 0.0:
            ti = btr
        if bi == len(rows) - 1 and btr > 1.0:
            ti = btr
        seg_len = seg_len_l[bi]
        _, _, sx, sy, _ = rows[bi]
        return cum[bi] + ti * seg_len, (sx * bry - sy * brx) / seg_len, bi

    def project_points(self, px: list[float], py: list[float]) -> tuple[list[float], list[float]]:
        """(stations, offsets) of :meth:`project` for a few points, on Python floats.

        The same element-wise operations in the same order (so the same IEEE results) and the first
        nearest segment as ``argmin`` picks it; meant for a handful of points (the ego's corners on its
        lane, every frame), where numpy's per-call cost is all the work.
        Finite inputs only (numpy's NaN propagation through ``argmin`` is not reproduced).
        """
        stations, offsets = [], []
        for qx, qy in zip(px, py, strict=True):
            station, offset, _ = self._project_xy(qx, qy)
            stations.append(station)
            offsets.append(offset)
        return stations, offsets

    def surely_near(self, px: list[float], py: list[float], bound_m: float, station_m: float) -> bool:
        """True only where :meth:`project` surely gives every point ``|offset| <= bound_m`` and a station in
        ``[0, length]`` (up to rounding), from the segments about ``station_m`` alone; False where it cannot tell.

        A segment's distance bounds the nearest one's from above; the offset on the nearest segment is at most
        its distance (the line through a segment is nearer than the segment), and its station is within the
        line unless the nearest point is an end of the line with the foot beyond it, which it is not where
        both ends are farther than that segment (by a margin far above rounding).
        """
        rows = self._seg_rows()
        cum = self._cum_l
        assert cum is not None
        i = min(max(bisect.bisect_right(cum, station_m) - 1, 0), len(rows) - 1)
        near = rows[max(i - 1, 0):i + 2]
        x0, y0 = rows[0][0], rows[0][1]
        x1, y1 = rows[-1][0] + rows[-1][2], rows[-1][1] + rows[-1][3]
        limit = bound_m - _NEAR_MARGIN_M
        for qx, qy in zip(px, py, strict=True):
            best = math.inf
            for ax, ay, sx, sy, l2 in near:
                rx, ry = qx - ax, qy - ay
                t = (rx * sx + ry * sy) / l2
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                ex, ey = rx - sx * t, ry - sy * t
                d2 = ex * ex + ey * ey
                best = d2 if d2 < best else best
            d = math.sqrt(best)
            if not d <= limit:
                return False
            reach2 = (d + _NEAR_MARGIN_M) * (d + _NEAR_MARGIN_M)
            if not ((qx - x0) * (qx - x0) + (qy - y0) * (qy - y0) > reach2 and
                    (qx - x1) * (qx - x1) + (qy - y1) * (qy - y1) > reach2):
                return False
        return True

    def project_point(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        """:meth:`project` of one point on Python floats: (station, offset, heading); finite inputs only.
        The heading is numpy's ``arctan2`` of the segment (tabulated once)."""
        station, offset, i = self._project_xy(x_m, y_m)
        headings = self._heading_l
        if headings is None:
            headings = self._heading_l = np.arctan2(self.sy, self.sx).tolist()
        return station, offset, headings[i]

    def project(self, px: FloatArray, py: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """For points (M,): station along (m), signed lateral offset (left positive, m), segment heading (rad).

        Points beyond the ends get a station extended along the end segments (negative before the
        start, above the length past the end), so "how far ahead" stays meaningful there.
        """
        qx = np.asarray(px, dtype=float)[:, None]  # (M, 1)
        qy = np.asarray(py, dtype=float)[:, None]
        rx, ry = qx - self.ax, qy - self.ay  # (M, N): the x and y planes of point minus segment start
        t_raw = (rx * self.sx + ry * self.sy) / self.seg_len2
        t = np.minimum(np.maximum(t_raw, 0.0), 1.0)
        ex, ey = qx - (self.ax + self.sx * t), qy - (self.ay + self.sy * t)  # point minus closest point
        i = np.argmin(ex * ex + ey * ey, axis=1)
        m = np.arange(len(qx))
        tr = t_raw[m, i]
        ti = t[m, i]
        last = len(self.seg) - 1
        ti = np.where((i == 0) & (tr < 0.0), tr, ti)
        ti = np.where((i == last) & (tr > 1.0), tr, ti)
        seg_len = self.seg_len[i]
        station = self.cum[i] + ti * seg_len
        sx, sy = self.sx[i], self.sy[i]
        cross = (sx * ry[m, i] - sy * rx[m, i]) / seg_len
        heading = np.arctan2(sy, sx)
        return station, cross, heading

    def project_one(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        s, o, h = self.project(np.array([x_m]), np.array([y_m]))
        return float(s[0]), float(o[0]), float(h[0])


def wrap(angle_rad: npt.ArrayLike) -> FloatArray:
    """Angles wrapped to [-pi, pi)."""
    return np.asarray((np.asarray(angle_rad, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi)


def ray_hits_polyline(x_m: FloatArray, y_m: FloatArray, yaw_rad: FloatArray, line: Polyline,
                      half_width_m: FloatArray) -> FloatArray:
    """Distance ahead along each ray (x, y, yaw) to the first polyline vertex within ``half_width_m`` of it.

    ``inf`` where the ray misses: used to ask how far an approaching vehicle is from the ego's path.
    """
    pts = line.points
    c, s = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    dx = pts[None, :, 0] - x_m[:, None]
    dy = pts[None, :, 1] - y_m[:, None]
    ahead = dx * c + dy * s
    side = -dx * s + dy * c
    hit = (ahead > 0.0) & (np.abs(side) <= half_width_m[:, None])
    dist = np.where(hit, ahead, np.inf)
    return np.asarray(dist.min(axis=1)) if dist.size else np.full(len(x_m), np.inf)


class PolylineBundle:
    """Several polylines stacked, so a few points are projected on all of them in one array pass.

    Per polyline the result is exactly :meth:`Polyline.project`'s (the same element-wise
    arithmetic; the nearest segment is the first minimum within that polyline's segments).
    """

    __slots__ = ("at_min_fill", "ax", "ay", "cum", "cum_l", "first", "first_l", "group_start", "heading_l", "index",
                 "last", "last_l", "length_m", "owner", "seg_len", "seg_len2", "seg_len_l", "sx", "sx_l", "sy", "sy_l")

    def __init__(self, lines: list[Polyline]) -> None:
        counts = [len(line.seg) for line in lines]
        self.ax = np.concatenate([line.ax for line in lines])
        self.ay = np.concatenate([line.ay for line in lines])
        self.sx = np.concatenate([line.sx for line in lines])
        self.sy = np.concatenate([line.sy for line in lines])
        self.seg_len2 = np.concatenate([line.seg_len2 for line in lines])
        self.seg_len = np.concatenate([line.seg_len for line in lines])
        self.cum = np.concatenate([line.cum[:-1] for line in lines])
        self.group_start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.first = self.group_start
        self.last = self.group_start + np.array(counts, dtype=np.int64) - 1
        self.index = np.arange(len(self.seg_len))
        self.length_m = np.array([line.length_m for line in lines])
        self.owner = np.repeat(np.arange(len(self.group_start)), np.diff(np.append(self.group_start, len(self.index))))
        self.at_min_fill = len(self.index)
        # per-segment values as Python lists for :meth:`project_point` (the headings are numpy's arctan2)
        self.cum_l: list[float] = self.cum.tolist()
        self.seg_len_l: list[float] = self.seg_len.tolist()
        self.sx_l: list[float] = self.sx.tolist()
        self.sy_l: list[float] = self.sy.tolist()
        self.heading_l: list[float] = np.arctan2(self.sy, self.sx).tolist()
        self.first_l: list[int] = self.first.tolist()
        self.last_l: list[int] = self.last.tolist()

    def project(self, px: FloatArray, py: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """For points (M,): station, signed lateral offset and segment heading on each polyline, (M, G) each."""
        qx = np.asarray(px, dtype=float)[:, None]  # (M, 1)
        qy = np.asarray(py, dtype=float)[:, None]
        rx, ry = qx - self.ax, qy - self.ay  # (M, S)
        t_raw = (rx * self.sx + ry * self.sy) / self.seg_len2
        t = np.minimum(np.maximum(t_raw, 0.0), 1.0)
        ex, ey = qx - (self.ax + self.sx * t), qy - (self.ay + self.sy * t)
        d2 = ex * ex + ey * ey  # (M, S)
        gmin = np.minimum.reduceat(d2, self.group_start, axis=1)  # (M, G)
        at_min = np.where(d2 == gmin[:, self.owner], self.index[None, :], self.at_min_fill)
        i = np.minimum.reduceat(at_min, self.group_start, axis=1)  # (M, G): first nearest segment
        m = np.arange(len(qx))[:, None]
        tr = t_raw[m, i]
        ti = t[m, i]
        ti = np.where((i == self.first[None]) & (tr < 0.0), tr, ti)
        ti = np.where((i == self.last[None]) & (tr > 1.0), tr, ti)
        seg_len = self.seg_len[i]
        station = self.cum[i] + ti * seg_len
        sx, sy = self.sx[i], self.sy[i]  # (M, G)
        cross = (sx * ry[m, i] - sy * rx[m, i]) / seg_len
        heading = np.arctan2(sy, sx)
        return station, cross, heading

    def project_point(self, x_m: float, y_m: float) -> tuple[list[float], list[float], list[float]]:
        """:meth:`project` of one point, as lists over the polylines: (station, offset, heading).

        The same values: the array part (nearest segment per polyline) is :meth:`project`'s, the
        per-polyline rest runs on Python floats (the judge projects one point several times a frame,
        and for one point numpy's per-call cost is most of the work).
        """
        rx, ry = x_m - self.ax, y_m - self.ay  # (S,)
        t_raw = (rx * self.sx + ry * self.sy) / self.seg_len2
        t = np.minimum(np.maximum(t_raw, 0.0), 1.0)
        ex, ey = x_m - (self.ax + self.sx * t), y_m - (self.ay + self.sy * t)
        d2 = ex * ex + ey * ey
        gmin = np.minimum.reduceat(d2, self.group_start)
        at_min = np.where(d2 == gmin[self.owner], self.index, self.at_min_fill)
        idx = np.minimum.reduceat(at_min, self.group_start)
        rx_l, ry_l, tr_l, t_l = rx[idx].tolist(), ry[idx].tolist(), t_raw[idx].tolist(), t[idx].tolist()
        stations, offsets, headings = [], [], []
        for g, i in enumerate(idx.tolist()):
            tr, ti = tr_l[g], t_l[g]
            if i == self.first_l[g] and tr < 0.0:
                ti = tr
            if i == self.last_l[g] and tr > 1.0:
                ti = tr
            seg_len = self.seg_len_l[i]
            stations.append(self.cum_l[i] + ti * seg_len)
            offsets.append((self.sx_l[i] * ry_l[g] - self.sy_l[i] * rx_l[g]) / seg_len)
            headings.append(self.heading_l[i])
        return stations, offsets, headings
