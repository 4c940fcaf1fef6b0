"""The episode judge: per-frame bookkeeping, the episode report, and the same over a recorded log.

Conventions (see ``docs/judge.md`` for every definition):

* The snapshot's ego pose is the centre of its footprint (as in highway-env); the front bumper is
  half the ego length ahead of it along the heading.
* Durations accumulate backwards: frame k (k >= 1) holds for ``t_k - t_{k-1}`` with its own state.
* Everything is derived from the frames and the road graph, so a log replay gives the same report
  as the live episode.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon

from annieway_gym.routing import MissionPlanner, Route, RouteError
from annieway_gym.types import Gear, Mission, ObjectKind, Pose2D, WorldSnapshot
from annieway_gym.world.road_graph import NodeKind, RoadGraph
from envs.judge import darpa
from envs.judge._geometry import FloatArray, box_corners, boxes_overlap, ego_frame, wrap
from envs.judge._map import Corridor, LaneFix, MapIndex
from envs.judge.params import CollisionEvent, JudgeParams
from envs.judge.score import nuplan_score

_EMPTY = np.zeros(0)


def _json_float(v: float | None) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _clean(obj: object) -> object:
    """Make a report JSON-safe: numpy scalars to Python, inf/NaN to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return _json_float(float(obj))
    return obj


class EpisodeJudge:
    """Judges one episode frame by frame; :meth:`report` gives the metrics, DARPA criteria and score.

    ``route`` is the mission planner's route the progress is measured along; without one the judge
    plans it from the first frame's ego pose.
    """

    def __init__(self, graph: RoadGraph, mission: Mission, route: Route | None = None,
                 params: JudgeParams | None = None) -> None:
        self.graph = graph
        self.mission = mission
        self.route = route
        self.p = params or JudgeParams()
        self._m: MapIndex | None = None
        self._frames = 0
        self._t0 = 0.0
        self._t = 0.0
        self._pos: tuple[float, float] | None = None
        self._path_m = 0.0
        self._fix: LaneFix | None = None
        self._last_global_s = -math.inf
        self._standing = False
        # series for comfort
        self._ts: list[float] = []
        self._vs: list[float] = []
        self._acc: list[float] = []
        self._yr: list[float] = []
        # metrics
        self.off_road_time_s = 0.0
        self.off_road_frames = 0
        self.max_off_road_m = 0.0
        self.wrong_way_time_s = 0.0
        self.wrong_way_m = 0.0
        self._flow = 0.0  # cumulative progress along the lane flow (m)
        self._flow_hist: deque[tuple[float, float]] = deque()
        self.max_wrong_way_window_m = 0.0
        self.overspeed_time_s = 0.0
        self.overspeed_integral_m = 0.0
        self.max_overspeed_mps = 0.0
        self._limit: float | None = None
        self.min_ttc_s = math.inf
        self._ttc_steps = np.arange(1, round(self.p.ttc_horizon_s / self.p.ttc_step_s) + 1) * self.p.ttc_step_s
        self._ttc_first_s = float(self._ttc_steps[0]) if len(self._ttc_steps) else math.inf
        self._ttc_steps_l: list[float] = self._ttc_steps.tolist()
        self.collisions: list[dict[str, object]] = []
        self._contact: dict[tuple[str, int], int] = {}  # key -> index into collisions
        self._static_polys: dict[int, Polygon] = {}
        # route progress
        self._route_i = 0
        self._progress_m = 0.0
        self._route_cum: FloatArray = _EMPTY
        self._route_len_m = 0.0
        # checkpoints
        self._cp_next = 0
        self._cp_times: list[float] = []
        self._cp_out_of_order = 0
        self._cp_prev_along: list[float] | None = None

    # --- setup at the first frame -------------------------------------------------------------
    def _setup(self, snap: WorldSnapshot) -> MapIndex:
        if self.route is None and self.mission.checkpoints:
            try:
                self.route = MissionPlanner(self.graph).plan(self.mission, snap.ego.pose)
            except RouteError:
                self.route = None
        m = MapIndex(self.graph, self.mission, self.route, self.p)
        if self.route is not None and self.route.edges:
            lengths = np.array([self.graph.edges[e].length_m for e in self.route.edges])
            self._route_cum = np.concatenate([[0.0], np.cumsum(lengths)]) - self.route.start_station_m
            self._route_len_m = float(self._route_cum[-1])
        g = self.graph
        cps = [g.checkpoint_node.get(c, -1) for c in self.mission.checkpoints]
        self._cp_nodes = np.array(cps, dtype=np.int64)
        valid = [n if n >= 0 else 0 for n in cps]
        self._cp_xy = np.array([[g.nodes[n].x_m, g.nodes[n].y_m] for n in valid], dtype=float).reshape(-1, 2)
        self._cp_heading = np.array([g.nodes[n].heading_rad for n in valid], dtype=float)
        self._cp_hw = np.array([m._node_half_width(n) for n in valid], dtype=float)
        self._cp_reach = np.array([self.p.spot_checkpoint_reach_m if g.nodes[n].kind is NodeKind.SPOT else 0.0
                                   for n in valid], dtype=float)
        self._cp_cos, self._cp_sin = np.cos(self._cp_heading), np.sin(self._cp_heading)
        # per checkpoint (x, y, cos, sin, reach, valid) as Python values for :meth:`_checkpoints`
        self._cp_rows: list[tuple[float, float, float, float, float, bool]] = list(zip(
            self._cp_xy[:, 0].tolist(), self._cp_xy[:, 1].tolist(), self._cp_cos.tolist(), self._cp_sin.tolist(),
            self._cp_reach.tolist(), (self._cp_nodes >= 0).tolist(), strict=True))
        self._inter = darpa.IntersectionJudge(m, self.p)
        self._follow = darpa.FollowingJudge(self.p)
        self._passing = darpa.PassingJudge(self.p)
        self._merge = darpa.MergeJudge(m, self.p)
        self._parking = darpa.ParkingJudge(m, self.p)
        self._estop = darpa.EStopJudge(self.p)
        return m

    # --- lane fix ---------------------------------------------------------------------------------
    def _locate(self, m: MapIndex, x: float, y: float, yaw: float, t: float) -> LaneFix | None:
        window = m.route_window(self._route_i)
        prefer = set(window)
        cands: list[int] = list(window)
        if self._fix is not None:
            cands.extend(m.candidates(self._fix.edge))
        fix = m.fix_on(tuple(dict.fromkeys(cands)), x, y, yaw, prefer) if cands else None
        if fix is None and t - self._last_global_s >= self.p.lane_search_interval_s:
            self._last_global_s = t
            fix = m.global_fix(x, y, yaw, self.p.lane_search_m)
        return fix

    # --- route progress -------------------------------------------------------------------------
    def _update_progress(self, m: MapIndex, x: float, y: float) -> None:
        route = self.route
        if route is None or not route.edges:
            return
        best: tuple[float, int, float] | None = None
        lo, hi = max(self._route_i - 1, 0), min(self._route_i + 6, len(route.edges))
        if hi > lo:
            edges = tuple(route.edges[lo:hi])
            bundle, half_widths = m.bundle(edges)
            known = m.last_projection if m.last_point == (x, y) else None
            if known is not None and all(e in known for e in edges):
                # the lane fix projected this point on these edges already: the same values per edge
                ss, oo = [known[e][0] for e in edges], [known[e][1] for e in edges]
            else:
                ss, oo, _ = bundle.project_point(x, y)
            for i, s, o, length, hw in zip(range(lo, hi), ss, oo, bundle.length_m.tolist(), half_widths.tolist(),
                                           strict=True):
                if s < -1.0 or s > length + 1.0:
                    continue
                if abs(o) > hw + 2.0:
                    continue
                if best is None or abs(o) < best[0] - 1e-9:
                    best = (abs(o), i, min(max(s, 0.0), length))
        if best is None:
            return
        _, i, s = best
        progress = float(self._route_cum[i]) + s
        if progress > self._progress_m and progress - self._progress_m <= 60.0:
            self._progress_m = progress
            self._route_i = max(self._route_i, i)

    def _progress_to_checkpoint(self, k: int) -> None:
        route = self.route
        if route is None or not route.edges:
            return
        offset = len(self.mission.checkpoints) - len(route.checkpoints)
        j = k - offset
        if 0 <= j < len(route.checkpoint_edge_index):
            idx = route.checkpoint_edge_index[j]
            if idx >= 0:
                self._progress_m = max(self._progress_m, float(self._route_cum[idx + 1]))
                self._route_i = max(self._route_i, min(idx + 1, len(route.edges) - 1))

    # --- checkpoints ----------------------------------------------------------------------------
    def _checkpoints(self, fx: float, fy: float, rx: float, ry: float, yaw: float, t: float) -> None:
        """Front bumper crossing a checkpoint's perpendicular line within half a lane width, heading within 45°."""
        if not len(self._cp_nodes):
            return
        # the signed distances past each checkpoint's line on Python floats (the element-wise operations
        # of the array form, with numpy's cosines, tabulated once): most frames cross none
        rows = self._cp_rows
        along_l = [(fx - x) * c + (fy - y) * s + reach for x, y, c, s, reach, _ in rows]
        prev_l = self._cp_prev_along
        if prev_l is None:  # the first frame: a checkpoint under the ego's footprint counts as crossed
            prev_l = [(rx - x) * c + (ry - y) * s + reach for x, y, c, s, reach, _ in rows]
        self._cp_prev_along = along_l
        if not any(p < 0.0 and a >= 0.0 and row[5] for p, a, row in zip(prev_l, along_l, rows, strict=True)):
            return
        c, s = self._cp_cos, self._cp_sin
        along, prev = np.array(along_l), np.array(prev_l)
        crossed = (prev < 0.0) & (along >= 0.0) & (self._cp_nodes >= 0)
        lateral = -(fx - self._cp_xy[:, 0]) * s + (fy - self._cp_xy[:, 1]) * c
        ok = crossed & (np.abs(lateral) <= self._cp_hw) & \
            (np.abs(wrap(yaw - self._cp_heading)) <= self.p.checkpoint_heading_tol_rad)
        hit_nodes = set(self._cp_nodes[ok].tolist())
        if not hit_nodes:
            return
        n = len(self._cp_nodes)
        if self._cp_next < n and int(self._cp_nodes[self._cp_next]) in hit_nodes:
            self._cp_times.append(t)
            self._progress_to_checkpoint(self._cp_next)
            self._cp_next += 1
        elif any(int(self._cp_nodes[k]) in hit_nodes for k in range(self._cp_next + 1, n)):
            self._cp_out_of_order += 1

    # --- collisions -------------------------------------------------------------------------------
    def _static_poly(self, obstacle_id: int, vertices: tuple[tuple[float, float], ...]) -> Polygon:
        poly = self._static_polys.get(obstacle_id)
        if poly is None:
            poly = Polygon(vertices).buffer(0)
            shapely.prepare(poly)
            self._static_polys[obstacle_id] = poly
        return poly

    def _fault(self, f: darpa.FrameView, k: int | None) -> bool:
        """nuPlan-like: a standing ego is never at fault; hitting a standing thing or something ahead is;
        being hit from behind is not; a side contact is when the ego is not within one lane."""
        p = self.p
        if f.speed_mps < p.collision_stopped_speed_mps:
            return False
        if k is None or f.ov[k] < p.collision_stopped_speed_mps:
            return True
        lon, lat = ego_frame(f.x_m, f.y_m, f.yaw_rad, f.ox[k:k + 1], f.oy[k:k + 1])
        lo, la = float(lon[0]), float(lat[0])
        if lo < 0.0 and abs(la) < abs(lo):
            return False  # rear
        if lo > 0.0 and abs(la) <= lo:
            return True  # front
        fix = f.fix
        in_lane = fix is not None and abs(fix.offset_m) + f.width_m / 2.0 <= fix.half_width_m
        return not in_lane

    def _collisions(self, f: darpa.FrameView, snap: WorldSnapshot, reported: Sequence[CollisionEvent]) -> None:
        now: dict[tuple[str, int], tuple[bool, str]] = {}
        for j in _object_contacts(f):
            kind = "vehicle" if f.ovehicle[j] else self._kind(snap, j)
            now[("obj", int(f.ids[j]))] = (self._fault(f, j), kind)
        if snap.static_obstacles:
            ego_poly = Polygon(box_corners(f.x_m, f.y_m, f.yaw_rad, f.length_m, f.width_m))
            for ob in snap.static_obstacles:
                if self._static_poly(ob.obstacle_id, ob.polygon_m).intersects(ego_poly):
                    now[("static", ob.obstacle_id)] = (self._fault(f, None), "object")
        static_ids = {ob.obstacle_id for ob in snap.static_obstacles}
        reported_keys: dict[tuple[str, int], bool] = {}
        for ev in reported:
            key = ("obj", ev.other_id) if ev.other_id in f.id_index or ev.other_id not in static_ids \
                else ("static", ev.other_id)
            reported_keys[key] = ev.at_fault
            if key not in now:
                ki = f.id_index.get(ev.other_id)
                kind = "object" if key[0] == "static" else ("vehicle" if ki is None or f.ovehicle[ki]
                                                             else self._kind(snap, ki))
                now[key] = (ev.at_fault, kind)
        for key, (fault, kind) in now.items():
            if key in reported_keys:
                fault = reported_keys[key]
            if key in self._contact:
                if key in reported_keys:  # the simulator's verdict on a contact the geometry saw first
                    self.collisions[self._contact[key]]["at_fault"] = fault
                continue
            self._contact[key] = len(self.collisions)
            self.collisions.append({"time_s": f.t_s, "other_id": key[1], "at_fault": fault, "kind": kind})
        for key in list(self._contact):
            if key not in now:
                del self._contact[key]

    @staticmethod
    def _kind(snap: WorldSnapshot, k: int) -> str:
        kind = snap.objects[k].kind
        return "pedestrian" if kind is ObjectKind.PEDESTRIAN else "object"

    # --- time to collision ----------------------------------------------------------------------
    def _ttc(self, f: darpa.FrameView, signed_speed: float) -> None:
        """Constant-velocity boxes every ``ttc_step_s`` up to ``ttc_horizon_s``: agents ahead of the ego,
        and beside it while it is out of its lane centre (changing lanes); contacts already happening
        are collisions, not TTC."""
        p = self.p
        if f.speed_mps < p.stop_speed_mps or not len(f.ids):
            return
        if not self._ttc_first_s < self.min_ttc_s:
            return  # only a step before the smallest TTC so far can lower it (``near`` below): none is left
        changing = f.fix is None or abs(f.fix.offset_m) > p.pass_offset_m
        direction = 1.0 if signed_speed >= 0 else -1.0
        picked = _ttc_candidates(f, p.ttc_horizon_s, direction, changing, self._contact)
        if not picked:
            return
        steps = self._ttc_steps
        if not _may_come_near(f, picked, signed_speed, float(steps[0]), float(steps[-1])):
            return  # no object's circumcircle meets the ego's at any step: the array test below finds none
        first = _first_contact_step(f, picked, signed_speed, self._ttc_steps_l, self.p.ttc_step_s, self.min_ttc_s)
        if first is None:
            self._ttc_boxes(f, picked, signed_speed)  # a box pair too close to touching to tell: the array test
        elif first >= 0:
            self.min_ttc_s = min(self.min_ttc_s, float(steps[first]))

    def _ttc_boxes(self, f: darpa.FrameView, picked: list[int], signed_speed: float) -> None:
        """The box test of :meth:`_ttc` as arrays: the (step, object) pairs whose circumcircles meet before the
        smallest TTC so far, their boxes overlapped (the reference :func:`_first_contact_step` stands for)."""
        steps = self._ttc_steps
        k = np.array(picked, dtype=np.int64)
        ex = f.x_m + signed_speed * math.cos(f.yaw_rad) * steps
        ey = f.y_m + signed_speed * math.sin(f.yaw_rad) * steps
        vx = f.ov[k] * np.cos(f.oyaw[k])
        vy = f.ov[k] * np.sin(f.oyaw[k])
        ox = f.ox[k][None] + vx[None] * steps[:, None]
        oy = f.oy[k][None] + vy[None] * steps[:, None]
        # boxes can only touch where their circumcircles do, and only a step before the smallest TTC so far
        # can lower it: the box test runs on those (step, object) pairs only
        reach2 = (math.hypot(f.length_m, f.width_m) / 2.0 + np.hypot(f.olen[k], f.owid[k]) / 2.0 + 1e-6) ** 2
        near = ((ox - ex[:, None]) ** 2 + (oy - ey[:, None]) ** 2 <= reach2[None]) & (steps < self.min_ttc_s)[:, None]
        tn, mn = np.nonzero(near)
        if not len(tn):
            return
        ego = box_corners(ex[tn], ey[tn], f.yaw_rad, f.length_m, f.width_m)  # (P,4,2)
        objs = box_corners(ox[tn, mn], oy[tn, mn], f.oyaw[k][mn], f.olen[k][mn], f.owid[k][mn])  # (P,4,2)
        hit = boxes_overlap(ego, objs)  # (P,)
        if hit.any():
            self.min_ttc_s = min(self.min_ttc_s, float(steps[int(tn[hit].min())]))

    # --- frames -----------------------------------------------------------------------------------
    def add_frame(self, snapshot: WorldSnapshot, collisions: Sequence[CollisionEvent] = ()) -> None:
        """Take one policy step's snapshot (and the simulator's collision events in that step)."""
        p = self.p
        if self._m is None:
            self._m = self._setup(snapshot)
            self._t0 = snapshot.time_s
        m = self._m
        ego = snapshot.ego
        t = snapshot.time_s
        dt = max(t - self._t, 0.0) if self._frames else 0.0
        x, y, yaw = ego.pose.x_m, ego.pose.y_m, ego.pose.yaw_rad
        v = abs(ego.speed_mps)
        half = ego.length_m / 2.0
        fx, fy = x + half * math.cos(yaw), y + half * math.sin(yaw)
        rx, ry = x - half * math.cos(yaw), y - half * math.sin(yaw)
        step_m = 0.0 if self._pos is None else math.hypot(x - self._pos[0], y - self._pos[1])
        self._path_m += step_m
        # standstill with hysteresis
        was = self._standing
        if self._frames == 0:
            self._standing = v < p.stop_speed_mps
        elif was and v > p.moving_speed_mps:
            self._standing = False
        elif not was and v < p.stop_speed_mps:
            self._standing = True
        stop_onset = self._standing and (not was or self._frames == 0)
        motion_onset = was and not self._standing

        prev_fix = self._fix
        fix = self._locate(m, x, y, yaw, t)
        self._fix = fix if fix is not None else self._fix
        self._update_progress(m, x, y)
        self._drivable(m, x, y, yaw, ego.length_m, ego.width_m, fix, dt)
        self._direction(fix, prev_fix, x, y, v, t, dt)
        self._speed(m, fix, x, y, v, dt)

        ids, ox, oy, oyaw, ov, olen, owid, oveh = _objects(snapshot)
        id_index = {int(i): k for k, i in enumerate(ids.tolist())}
        corridor = m.corridor(fix.edge, self._route_index_of(fix.edge)) if fix is not None else None
        ego_s = 0.0
        lead = None
        if corridor is not None and fix is not None:
            ego_s = fix.station_m
            lead = _lead(corridor, ego_s, ego.length_m, ids, ox, oy, oyaw, ov, olen, p.lead_range_m)
        f = darpa.FrameView(t, dt, x, y, yaw, v, ego.gear, ego.length_m, ego.width_m, fx, fy, fix, corridor, ego_s,
                            lead, self._limit, self._standing, stop_onset, motion_onset, snapshot.operator,
                            ids, ox, oy, oyaw, ov, olen, owid, oveh, id_index, self._path_m)
        self._collisions(f, snapshot, collisions)
        self._ttc(f, ego.speed_mps if ego.gear != Gear.REVERSE else -v)
        self._checkpoints(fx, fy, rx, ry, yaw, t)
        self._inter.update(f)
        ap = self._inter.approach
        at_line = ap is not None and ap.registered_s is not None
        self._follow.update(f, at_line)
        self._passing.update(f)
        self._merge.update(f)
        self._parking.update(f)
        self._estop.update(f)

        self._ts.append(t)
        self._vs.append(ego.speed_mps)
        self._acc.append(ego.accel_mps2)
        self._yr.append(ego.yaw_rate_rps)
        self._pos = (x, y)
        self._t = t
        self._frames += 1

    def _route_index_of(self, edge: int) -> int | None:
        assert self._m is not None
        positions = self._m.route_pos.get(edge)
        if not positions:
            return None
        return min(positions, key=lambda i: abs(i - self._route_i))

    def _drivable(self, m: MapIndex, x: float, y: float, yaw: float, length: float, width: float,
                  fix: LaneFix | None, dt: float) -> None:
        """Off road: a footprint corner more than ``drivable_tolerance_m`` outside lanes, zones, spots and
        intersection boxes."""
        # the footprint's corners as box_corners computes them, on Python floats (one box, every frame)
        c, s = math.cos(yaw), math.sin(yaw)
        hl, hw = length / 2.0, width / 2.0
        lons, lats = (hl, -hl, -hl, hl), (hw, hw, -hw, -hw)
        cx_l = [x + lon * c - lat * s for lon, lat in zip(lons, lats, strict=True)]
        cy_l = [y + lon * s + lat * c for lon, lat in zip(lons, lats, strict=True)]
        inside_l = m.in_areas_xy(cx_l, cy_l)
        if all(inside_l):
            return
        edges = m.candidates(fix.edge) if fix is not None else ()
        out_x = [v for v, ok in zip(cx_l, inside_l, strict=True) if not ok]
        out_y = [v for v, ok in zip(cy_l, inside_l, strict=True) if not ok]
        tol = self.p.drivable_tolerance_m
        if fix is not None and fix.edge in edges and _within_lane(m, fix.edge, out_x, out_y, tol, fix.station_m):
            return  # the lane the ego is on alone holds every corner: the nearest candidate can only do better
        if edges and _each_within_a_lane(m, edges, out_x, out_y, tol, x, y):
            return  # a candidate lane holds each corner: no lane excess below is above the tolerance
        cx, cy, inside = np.array(cx_l), np.array(cy_l), np.array(inside_l)
        excess = m.lane_excess(edges, cx, cy) if edges else np.full(4, np.inf)
        outside = ~inside & (excess > self.p.drivable_tolerance_m)
        if outside.any():  # a second, global look before calling it off road
            for j in np.flatnonzero(outside).tolist():
                near = m.global_fix(float(cx[j]), float(cy[j]), yaw, self.p.lane_search_m)
                if near is not None:
                    excess[j] = min(excess[j], abs(near.offset_m) - near.half_width_m)
                else:
                    matches = m.graph.nearest_edges(Pose2D(float(cx[j]), float(cy[j]), yaw), self.p.lane_search_m)
                    if matches:
                        excess[j] = min(excess[j], min(mt.distance_m - m.half_width(mt.edge) for mt in matches))
            outside = ~inside & (excess > self.p.drivable_tolerance_m)
        if outside.any():
            self.off_road_frames += 1
            self.off_road_time_s += dt
            worst = float(np.max(np.where(outside, excess, 0.0)))
            self.max_off_road_m = max(self.max_off_road_m, worst if math.isfinite(worst) else self.p.lane_search_m)

    def _direction(self, fix: LaneFix | None, prev: LaneFix | None, x: float, y: float, v: float, t: float,
                   dt: float) -> None:
        """Progress along the lane flow of the lane the ego is on; nuPlan's 1 s window of backward motion."""
        if self._pos is not None and fix is not None:
            dx, dy = x - self._pos[0], y - self._pos[1]
            along = dx * math.cos(fix.heading_rad) + dy * math.sin(fix.heading_rad)
            self._flow += along
            if along < 0.0:
                self.wrong_way_m += -along
            if along < 0.0 and v > self.p.stop_speed_mps:
                self.wrong_way_time_s += dt
        hist = self._flow_hist
        hist.append((t, self._flow))
        while len(hist) > 1 and hist[1][0] <= t - self.p.wrong_way_window_s:
            hist.popleft()
        peak = max(f for _, f in hist)
        self.max_wrong_way_window_m = max(self.max_wrong_way_window_m, peak - self._flow)

    def _speed(self, m: MapIndex, fix: LaneFix | None, x: float, y: float, v: float, dt: float) -> None:
        """Speed above the MDF limit of the lane (or zone) the ego is on; the last known limit between lanes."""
        if fix is not None:
            self._limit = m.speed_limit(fix.edge)
        else:
            zone = m.zone_of(x, y)
            if zone is not None:
                self._limit = m.zone_limit(zone)
        if self._limit is None:
            return
        over = v - self._limit
        if over > self.p.overspeed_tolerance_mps:
            self.overspeed_time_s += dt
        if over > 0.0:
            self.overspeed_integral_m += over * dt
            self.max_overspeed_mps = max(self.max_overspeed_mps, over)

    # --- report -----------------------------------------------------------------------------------
    def _comfort(self) -> dict[str, float]:
        """Finite differences of the reported acceleration and yaw rate (no smoothing)."""
        t = np.asarray(self._ts)
        v = np.asarray(self._vs)
        a = np.asarray(self._acc)
        yr = np.asarray(self._yr)
        lat = v * yr
        out = {"min_lon_accel_mps2": float(a.min()) if a.size else 0.0,
               "max_lon_accel_mps2": float(a.max()) if a.size else 0.0,
               "max_abs_lat_accel_mps2": float(np.abs(lat).max()) if lat.size else 0.0,
               "max_abs_yaw_rate_rps": float(np.abs(yr).max()) if yr.size else 0.0,
               "max_abs_yaw_accel_rps2": 0.0, "max_abs_lon_jerk_mps3": 0.0, "max_abs_jerk_mps3": 0.0}
        if t.size >= 2:
            dt = np.diff(t)
            good = dt > 1e-9
            if good.any():
                dt = dt[good]
                jl = np.diff(a)[good] / dt
                jt = np.diff(lat)[good] / dt
                out["max_abs_lon_jerk_mps3"] = float(np.abs(jl).max())
                out["max_abs_jerk_mps3"] = float(np.hypot(jl, jt).max())
                out["max_abs_yaw_accel_rps2"] = float(np.abs(np.diff(yr)[good] / dt).max())
        return out

    def report(self) -> dict[str, object]:
        """The episode's metrics, ``darpa`` criteria and nuPlan-style ``score`` (JSON-serialisable)."""
        p = self.p
        n_cp = len(self.mission.checkpoints)
        visited = self._cp_next
        success = n_cp > 0 and visited == n_cp
        duration = self._t - self._t0 if self._frames else 0.0
        if success:
            completion = 1.0
        elif self._route_len_m > 0:
            completion = min(max(self._progress_m / self._route_len_m, 0.0), 1.0)
        else:
            completion = visited / n_cp if n_cp else 0.0
        at_fault = [c for c in self.collisions if c["at_fault"]]
        comfort = self._comfort()
        criteria: dict[str, darpa.Criterion] = {}
        events: dict[str, list[dict[str, object]]] = {}
        if self._m is not None:
            criteria["checkpoints"] = darpa.criterion(visited, success)
            criteria.update(self._inter.results())
            criteria.update(self._follow.results())
            criteria.update(self._passing.results())
            criteria.update(self._merge.results())
            criteria.update(self._parking.results([float(str(c["time_s"])) for c in self.collisions]))
            criteria.update(self._estop.results())
            criteria["speed_limit"] = darpa.criterion(self.overspeed_time_s, self.overspeed_time_s == 0.0)
            criteria["stays_on_road"] = darpa.criterion(self.off_road_time_s, self.off_road_frames == 0)
            criteria["no_collision"] = darpa.criterion(len(at_fault), not at_fault)
            for tracker in (self._inter, self._follow, self._passing, self._merge):
                events.update(tracker.events())
        route = self.route
        reference = self._route_len_m
        if route is not None and route.expected_time_s > 0 and duration > 0:
            reference = self._route_len_m * min(1.0, duration / route.expected_time_s)
        progress = self._route_len_m * completion if self._route_len_m > 0 else self._progress_m
        score = nuplan_score(
            at_fault_vehicle_collisions=sum(1 for c in at_fault if c["kind"] in ("vehicle", "pedestrian")),
            at_fault_object_collisions=sum(1 for c in at_fault if c["kind"] == "object"),
            off_road_frames=self.off_road_frames, max_wrong_way_window_m=self.max_wrong_way_window_m,
            progress_m=progress if reference > 0 else 1.0, reference_progress_m=reference if reference > 0 else 1.0,
            min_ttc_s=self.min_ttc_s if math.isfinite(self.min_ttc_s) else None,
            overspeed_integral_m=self.overspeed_integral_m, duration_s=duration, comfort=comfort, params=p)
        report: dict[str, object] = {
            "success": success,
            "goal_reached": success,
            "route_completion": completion,
            "route_length_m": self._route_len_m,
            "progress_m": progress,
            "time_s": duration,
            "time_to_goal_s": (self._cp_times[-1] - self._t0) if success else None,
            "frames": self._frames,
            "checkpoints_total": n_cp,
            "checkpoints_visited": visited,
            "checkpoint_times_s": list(self._cp_times),
            "checkpoints_out_of_order": self._cp_out_of_order,
            "collisions": len(self.collisions),
            "at_fault_collisions": len(at_fault),
            "collision_events": [dict(c) for c in self.collisions],
            "off_road_time_s": self.off_road_time_s,
            "max_off_road_m": self.max_off_road_m,
            "wrong_direction_time_s": self.wrong_way_time_s,
            "wrong_direction_m": self.wrong_way_m,
            "max_wrong_way_window_m": self.max_wrong_way_window_m,
            "overspeed_time_s": self.overspeed_time_s,
            "overspeed_integral_m": self.overspeed_integral_m,
            "max_overspeed_mps": self.max_overspeed_mps,
            "min_ttc_s": self.min_ttc_s if math.isfinite(self.min_ttc_s) else None,
            **comfort,
            "darpa": criteria,
            "darpa_events": events,
            "score": score,
        }
        result = _clean(report)
        assert isinstance(result, dict)
        return result


def _ttc_candidates(f: darpa.FrameView, horizon_s: float, direction: float, changing: bool,
                    contact: dict[tuple[str, int], int]) -> list[int]:
    """The objects the TTC projection looks at, in order: within the horizon's reach, ahead (or beside
    while changing lanes), not in contact. ``ego_frame`` and the reach on Python floats (the same
    operations as the array form); the ``hypot`` bound decided as in :func:`_within_reach`."""
    c, s = math.cos(f.yaw_rad), math.sin(f.yaw_rad)
    x, y, length, width, speed = f.x_m, f.y_m, f.length_m, f.width_m, f.speed_mps
    out = []
    for k, (px, py, pv, pl, pw, oid) in enumerate(zip(f.ox.tolist(), f.oy.tolist(), f.ov.tolist(), f.olen.tolist(),
                                                      f.owid.tolist(), f.ids.tolist(), strict=True)):
        dx, dy = px - x, py - y
        lon, lat = dx * c + dy * s, -dx * s + dy * c
        half_len = (length + pl) / 2.0
        if not (lon * direction > 0.0 or (changing and abs(lon) < half_len)):
            continue
        reach = (speed + pv) * horizon_s + half_len + (width + pw) / 2.0
        d2, r2 = lon * lon + lat * lat, reach * reach
        if not d2 < r2 * (1.0 - 1e-9):
            if d2 > r2 * (1.0 + 1e-9) or not bool(np.hypot(np.array([lon]), np.array([lat]))[0] < reach):
                continue
        if contact and ("obj", oid) in contact:
            continue
        out.append(k)
    return out


_NEAR_REL_MARGIN = 1e-7  # far above the rounding of the array form's squared distances (~1e-15 relative)
_NEAR_ABS_MARGIN_M2 = 1e-6


def _may_come_near(f: darpa.FrameView, picked: list[int], signed_speed: float, t_lo_s: float, t_hi_s: float) -> bool:
    """Whether any picked object may come within the circumcircle reach of :meth:`EpisodeJudge._ttc` at a step.

    Constant velocities make the squared distance a quadratic in time, so its minimum over
    ``[t_lo_s, t_hi_s]`` bounds every step's value from below; only where that minimum is beyond the
    reach by far more than rounding is the answer False (most frames: the array test is skipped).
    """
    vx_e = signed_speed * math.cos(f.yaw_rad)
    vy_e = signed_speed * math.sin(f.yaw_rad)
    r_ego = math.hypot(f.length_m, f.width_m) / 2.0
    ox, oy, ov, oyaw = f.ox.tolist(), f.oy.tolist(), f.ov.tolist(), f.oyaw.tolist()
    olen, owid = f.olen.tolist(), f.owid.tolist()
    for k in picked:
        px, py = ox[k] - f.x_m, oy[k] - f.y_m
        qx, qy = ov[k] * math.cos(oyaw[k]) - vx_e, ov[k] * math.sin(oyaw[k]) - vy_e
        q2 = qx * qx + qy * qy
        t = -(px * qx + py * qy) / q2 if q2 > 0.0 else t_lo_s
        t = t_lo_s if t < t_lo_s else (t_hi_s if t > t_hi_s else t)
        dx, dy = px + qx * t, py + qy * t
        reach = r_ego + math.hypot(olen[k], owid[k]) / 2.0 + 1e-6
        reach2 = reach * reach
        if dx * dx + dy * dy <= reach2 * (1.0 + _NEAR_REL_MARGIN) + _NEAR_ABS_MARGIN_M2:
            return True
    return False


_SAT_TOL_M = 1e-6  # box separations within this of zero (scaled up for large coordinates) go to the array test
_SAT_MIN_HALF_M = 0.05  # boxes thinner than this go to the array test (its axes are corner differences)


def _first_contact_step(f: darpa.FrameView, picked: list[int], signed_speed: float, steps_s: list[float],
                        step_s: float, below_s: float) -> int | None:
    """The first step index (time ``steps_s[i] < below_s``) at which :meth:`EpisodeJudge._ttc_boxes` finds a picked
    object's box overlapping the ego's, -1 where it finds none, ``None`` where rounding could decide it.

    Boxes overlap only where their centres are within the sum of the circumradii (the array form's circumcircle
    test adds 1e-6 m to that), so the steps tested are those where the constant-velocity centres come that near
    (a quadratic in time, its window padded by steps). Each pair gets the separating-axis test on the boxes'
    own axes (centres and half extents: in exact arithmetic the corner projections' test), decided only where
    every axis is farther than ``_SAT_TOL_M`` from touching: the corners, axes and projections of the array
    form are within about ``16 * eps * coordinate**2`` of these values, far below that tolerance. A definite
    overlap is within the circumcircle reach, so the array form tests that pair too and finds the same hit; a
    definite separation is its miss as well; anything else answers ``None`` (the array form decides).
    """
    n = len(steps_s)
    if not n or not picked:
        return -1
    c, s = math.cos(f.yaw_rad), math.sin(f.yaw_rad)
    x, y = f.x_m, f.y_m
    vx_e, vy_e = signed_speed * c, signed_speed * s
    hl, hw = f.length_m / 2.0, f.width_m / 2.0
    if hl < _SAT_MIN_HALF_M or hw < _SAT_MIN_HALF_M:
        return None
    r_ego = math.hypot(f.length_m, f.width_m) / 2.0
    ox, oy, ov, oyaw = f.ox.tolist(), f.oy.tolist(), f.ov.tolist(), f.oyaw.tolist()
    olen, owid = f.olen.tolist(), f.owid.tolist()
    first_hit, first_ambiguous = n, n
    for k in picked:
        hlo, hwo = olen[k] / 2.0, owid[k] / 2.0
        if hlo < _SAT_MIN_HALF_M or hwo < _SAT_MIN_HALF_M:
            return None
        cb, sb = math.cos(oyaw[k]), math.sin(oyaw[k])
        vx, vy = ov[k] * cb, ov[k] * sb
        px, py = ox[k] - x, oy[k] - y
        qx, qy = vx - vx_e, vy - vy_e
        reach = r_ego + math.hypot(olen[k], owid[k]) / 2.0 + 1e-6
        r2 = reach * reach * (1.0 + 1e-7) + 1e-6  # above the circumcircle test's bound by far more than rounding
        window = _near_window(px, py, qx, qy, r2, step_s, n)
        if window is None:
            continue
        lo, hi = window
        # the boxes' axes: the ego's (c, s), (-s, c), the object's (cb, sb), (-sb, cb); each box's half extent
        # along the other's axes
        dot, cross = c * cb + s * sb, c * sb - s * cb
        ra_b = hl * abs(dot) + hw * abs(cross)  # the ego's half extent along the object's heading axis
        ra_n = hl * abs(cross) + hw * abs(dot)  # ... along the object's lateral axis
        rb_a = hlo * abs(dot) + hwo * abs(cross)  # the object's along the ego's heading axis
        rb_n = hlo * abs(cross) + hwo * abs(dot)  # ... along the ego's lateral axis
        reach_a, reach_n, reach_b, reach_bn = hl + rb_a, hw + rb_n, ra_b + hlo, ra_n + hwo
        for i in range(lo, min(hi, first_hit, first_ambiguous + 1)):
            t = steps_s[i]
            if not t < below_s:
                break
            dx, dy = px + qx * t, py + qy * t  # object centre minus ego centre at this step
            if dx * dx + dy * dy > r2:
                continue
            scale = max(abs(x + vx_e * t), abs(y + vy_e * t), abs(ox[k] + vx * t), abs(oy[k] + vy * t)) / 1e3
            verdict = _sat_verdict((abs(dx * c + dy * s) - reach_a, abs(dy * c - dx * s) - reach_n,
                                    abs(dx * cb + dy * sb) - reach_b, abs(dy * cb - dx * sb) - reach_bn),
                                   _SAT_TOL_M * (1.0 + scale * scale))
            if verdict == 0:
                continue
            if verdict < 0:
                first_ambiguous = min(first_ambiguous, i)
            else:
                first_hit = i
            break
    if first_ambiguous < first_hit:
        return None
    return first_hit if first_hit < n else -1


def _object_contacts(f: darpa.FrameView) -> list[int]:
    """The objects (in order) whose boxes overlap the ego's: the box test only for those within reach (most frames
    none is), on Python floats where they are not touching within rounding (:func:`_overlapping`)."""
    if not len(f.ids):
        return []
    near_k = _within_reach(f.x_m, f.y_m, f.length_m, f.width_m, f.ox, f.oy, f.olen, f.owid)
    if not near_k:
        return []
    hits = _overlapping(f, near_k)
    if hits is None:  # a box pair touching within rounding: the array test decides
        ego_box = box_corners(f.x_m, f.y_m, f.yaw_rad, f.length_m, f.width_m)
        k = np.array(near_k, dtype=np.int64)
        hit = boxes_overlap(ego_box[None], box_corners(f.ox[k], f.oy[k], f.oyaw[k], f.olen[k], f.owid[k]))
        hits = k[hit].tolist()
    return hits


def _box_gaps(dx: float, dy: float, c: float, s: float, hl: float, hw: float, cb: float, sb: float, hlo: float,
              hwo: float) -> tuple[float, float, float, float]:
    """The separating-axis gaps of two boxes (centre offset ``(dx, dy)`` from the first to the second; headings'
    cosines and sines, half lengths and widths): along each of the four box axes, the centre distance less
    both half extents (in exact arithmetic the corner projections' test: apart where one gap is positive)."""
    dot, cross = c * cb + s * sb, c * sb - s * cb
    return (abs(dx * c + dy * s) - hl - (hlo * abs(dot) + hwo * abs(cross)),
            abs(dy * c - dx * s) - hw - (hlo * abs(cross) + hwo * abs(dot)),
            abs(dx * cb + dy * sb) - hlo - (hl * abs(dot) + hw * abs(cross)),
            abs(dy * cb - dx * sb) - hwo - (hl * abs(cross) + hw * abs(dot)))


def _overlapping(f: darpa.FrameView, near: list[int]) -> list[int] | None:
    """The objects among ``near`` (in order) whose boxes overlap the ego's, as ``boxes_overlap`` on their corners
    finds them; ``None`` where a pair is too near touching for rounding to be ruled out (see
    :func:`_first_contact_step` for the tolerance)."""
    hl, hw = f.length_m / 2.0, f.width_m / 2.0
    if hl < _SAT_MIN_HALF_M or hw < _SAT_MIN_HALF_M:
        return None
    c, s = math.cos(f.yaw_rad), math.sin(f.yaw_rad)
    ox, oy, oyaw, olen, owid = f.ox.tolist(), f.oy.tolist(), f.oyaw.tolist(), f.olen.tolist(), f.owid.tolist()
    out = []
    for k in near:
        hlo, hwo = olen[k] / 2.0, owid[k] / 2.0
        if hlo < _SAT_MIN_HALF_M or hwo < _SAT_MIN_HALF_M:
            return None
        scale = max(abs(f.x_m), abs(f.y_m), abs(ox[k]), abs(oy[k])) / 1e3
        verdict = _sat_verdict(_box_gaps(ox[k] - f.x_m, oy[k] - f.y_m, c, s, hl, hw, math.cos(oyaw[k]),
                                         math.sin(oyaw[k]), hlo, hwo), _SAT_TOL_M * (1.0 + scale * scale))
        if verdict < 0:
            return None
        if verdict:
            out.append(k)
    return out


def _near_window(px: float, py: float, qx: float, qy: float, r2: float, step_s: float,
                 n: int) -> tuple[int, int] | None:
    """The step indices ``[lo, hi)`` (step i at ``(i + 1) * step_s``) around the times where ``|p + q t|^2 <= r2``,
    padded by a step or more on each side (far more than the rounding of the roots); ``None`` where the
    quadratic's minimum is beyond ``r2``. A slow relative motion gets every step."""
    a = qx * qx + qy * qy
    if not a > 1e-6:
        return 0, n
    tm = -(px * qx + py * qy) / a
    mx, my = px + qx * tm, py + qy * tm
    d2_min = mx * mx + my * my
    if d2_min > r2 * (1.0 + 1e-6):
        return None
    half = math.sqrt(max(r2 - d2_min, 0.0) / a)
    lo = max(int((tm - half) / step_s) - 2, 0)
    hi = min(int((tm + half) / step_s) + 3, n) if tm + half > -step_s else 0
    return lo, hi


def _sat_verdict(gaps_m: tuple[float, float, float, float], tol_m: float) -> int:
    """Separating-axis verdict from the four axes' gaps (centre distance along the axis less both half extents):
    0 apart (a gap beyond ``tol_m``), 1 overlapping (every gap below ``-tol_m``), -1 too near touching to tell."""
    ambiguous = False
    for gap in gaps_m:
        if gap > tol_m:
            return 0
        if not gap < -tol_m:  # near touching (or not a number)
            ambiguous = True
    return -1 if ambiguous else 1


def _within_reach(x: float, y: float, length: float, width: float, ox: FloatArray, oy: FloatArray,
                  olen: FloatArray, owid: FloatArray) -> list[int]:
    """Indices k with ``np.hypot(ox - x, oy - y) < (length + olen) / 2 + (width + owid) / 2``, in order.

    On Python floats: the squared distance decides where it is beyond doubt (more than 1e-9 relative
    from the bound: ``hypot`` and the squares are within a few units of the last place), numpy's
    ``hypot`` itself decides the rest, so every answer is the array test's.
    """
    out = []
    for k, (px, py, pl, pw) in enumerate(zip(ox.tolist(), oy.tolist(), olen.tolist(), owid.tolist(), strict=True)):
        r = (length + pl) / 2.0 + (width + pw) / 2.0
        dx, dy = px - x, py - y
        d2, r2 = dx * dx + dy * dy, r * r
        if d2 < r2 * (1.0 - 1e-9):
            out.append(k)
        elif d2 <= r2 * (1.0 + 1e-9) and bool(np.hypot(np.array([dx]), np.array([dy]))[0] < r):
            out.append(k)
    return out


def _each_within_a_lane(m: MapIndex, edges: tuple[int, ...], xs: list[float], ys: list[float], tolerance_m: float,
                        x_m: float, y_m: float) -> bool:
    """Whether each point is within ``tolerance_m`` outside one of ``edges``' lanes by :meth:`MapIndex.lane_excess`'s
    measure (so the smallest excess over the edges is within it too); False also where that is not shown.

    Per point the edges are tried in order: on an edge where the lane fix projected the ego centre
    ``(x_m, y_m)``, :meth:`Polyline.surely_near` about that station first; otherwise (or where it cannot tell)
    the point's projection on the edge, on Python floats (:meth:`Polyline.project_points`, each edge's values
    those of the bundle's projection).
    """
    known = m.last_projection if m.last_point == (x_m, y_m) else {}
    # the edges nearest the centre first (only the order of the tries: any edge holding a point will do)
    order = sorted(((abs(known[e][1]) - m.half_width(e) if e in known else math.inf, i, e)
                    for i, e in enumerate(edges)))
    tries = [(m.line(e), m.half_width(e), known[e][0] if e in known else None) for _, _, e in order]
    for qx, qy in zip(xs, ys, strict=True):
        if any(station is not None and line.surely_near([qx], [qy], hw + tolerance_m, station)
               for line, hw, station in tries):
            continue
        for line, hw, _ in tries:
            (station,), (offset,) = line.project_points([qx], [qy])
            if station >= -0.5 and station <= line.length_m + 0.5 and abs(offset) - hw <= tolerance_m:
                break
        else:
            return False
    return True


_SCALAR_PROJECTION_MAX = 256  # points x segments up to which a projection runs on Python floats


def _within_lane(m: MapIndex, edge: int, xs: list[float], ys: list[float], tolerance_m: float,
                 station_m: float = 0.0) -> bool:
    """Whether every point is within ``tolerance_m`` outside ``edge``'s lane, by :meth:`MapIndex.lane_excess`'s
    measure for that one edge (a lane excess over several edges is the smallest, so it is as small or smaller).

    ``station_m`` (the ego's on the edge) is where :meth:`Polyline.surely_near` looks first: points well inside
    the lane there pass the test whatever their exact projection (every frame on a lane, most of them)."""
    line = m.line(edge)
    hw = m.half_width(edge)
    if line.surely_near(xs, ys, hw + tolerance_m, station_m):
        return True
    if len(xs) * len(line.sx) <= _SCALAR_PROJECTION_MAX:  # the same values as the array form, see project_points
        stations, offsets = line.project_points(xs, ys)
        end = line.length_m + 0.5
        return all(st >= -0.5 and st <= end and abs(o) - hw <= tolerance_m
                   for st, o in zip(stations, offsets, strict=True))
    s, o, _ = line.project(np.array(xs), np.array(ys))
    in_span = (s >= -0.5) & (s <= line.length_m + 0.5)
    return bool(np.all(in_span & (np.abs(o) - hw <= tolerance_m)))


def _objects(snap: WorldSnapshot) -> tuple[np.ndarray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
                                            FloatArray, np.ndarray]:
    objs = snap.objects
    if not objs:
        z = np.zeros(0)
        return np.zeros(0, dtype=np.int64), z, z, z, z, z, z, np.zeros(0, dtype=bool)
    ids = np.array([o.object_id for o in objs], dtype=np.int64)
    arr = np.array([(o.pose.x_m, o.pose.y_m, o.pose.yaw_rad, abs(o.speed_mps), o.length_m, o.width_m)
                    for o in objs], dtype=float)
    yaw = arr[:, 2].copy()
    veh = np.array([o.kind in (ObjectKind.VEHICLE, ObjectKind.UNKNOWN) for o in objs], dtype=bool)
    return ids, arr[:, 0], arr[:, 1], yaw, arr[:, 3], arr[:, 4], arr[:, 5], veh


_LEAD_PIECE_M = 10.0  # station pieces of the corridor ahead that :func:`_lead_candidates` tests objects against
_LEAD_MARGIN_M = 1e-4  # far above the rounding of stations and offsets on map coordinates (~1e-12 m)


def _lead_candidates(corridor: Corridor, ego_s: float, ego_len: float, ox: list[float], oy: list[float],
                     olen: list[float], range_m: float) -> list[int] | None:
    """The objects (indices, in order) that :func:`_lead` may pick; ``None`` where the line turns too sharply to tell.

    A lead's station is in ``(ego_s, ego_s + range + half lengths]`` (and on the line), so the foot of its
    projection is on that part of the line, at most half a piece from the point at its piece's middle station
    (arc length bounds distance); the object is within the half width of its foot where the foot is inside a
    segment or on the first segment's extension, and within the half width over the cosine of the turn where
    the foot is a vertex between two segments. Objects farther from every piece's middle are not leads: most
    frames none is near, and the projection of all objects on the corridor is skipped.
    """
    line = corridor.line
    cos_turn = line.min_turn_cos()
    if not cos_turn > 0.1:
        return None
    if not ego_s < line.length_m:
        return []  # no station can be both past the ego and on the line
    end = min(ego_s + range_m + (ego_len + max(olen)) / 2.0 + _LEAD_MARGIN_M, line.length_m)
    grid = corridor.lead_pieces
    if not grid:
        _build_lead_pieces(corridor, cos_turn)
    # the grid's pieces that meet [ego_s, end] cover it: each object near that part of the line is in one, and
    # within the bounding box of their discs (most objects are not: their discs are not looked at)
    i0, i1 = max(int(ego_s // _LEAD_PIECE_M), 0), min(max(math.ceil(end / _LEAD_PIECE_M), 1), len(grid))
    pieces = grid[i0:i1]
    level = (i1 - i0).bit_length() - 1
    boxes = corridor.lead_boxes[level]
    (ax0, ax1, ay0, ay1), (bx0, bx1, by0, by1) = boxes[i0], boxes[i1 - (1 << level)]
    x0, x1, y0, y1 = min(ax0, bx0), max(ax1, bx1), min(ay0, by0), max(ay1, by1)
    return [j for j, (x, y) in enumerate(zip(ox, oy, strict=True))
            if x >= x0 and x <= x1 and y >= y0 and y <= y1 and
            any((x - px) * (x - px) + (y - py) * (y - py) <= r2 for px, py, r2 in pieces)]


def _build_lead_pieces(corridor: Corridor, cos_turn: float) -> None:
    """The corridor's pieces [10 i, 10 (i + 1)] (the last one up to the end) as discs (centre, squared radius), and
    the bounding boxes of runs of ``2**p`` consecutive discs (two of them cover any run), built once."""
    line = corridor.line
    side = corridor.half_width_m / cos_turn + _LEAD_MARGIN_M
    grid = corridor.lead_pieces
    level0 = []
    a = 0.0
    while a < line.length_m:
        b = min(a + _LEAD_PIECE_M, line.length_m)
        px, py = line.point_at(0.5 * (a + b))
        r = side + 0.5 * (b - a) + _LEAD_MARGIN_M
        grid.append((px, py, r * r))
        q = r + _LEAD_MARGIN_M  # the box holds every point the squared test lets through
        level0.append((px - q, px + q, py - q, py + q))
        a = b
    levels = [level0]
    while 2 ** len(levels) <= len(level0):
        prev, half = levels[-1], 2 ** (len(levels) - 1)
        levels.append([(min(p[0], q[0]), max(p[1], q[1]), min(p[2], q[2]), max(p[3], q[3]))
                       for p, q in zip(prev[:-half], prev[half:], strict=True)])
    corridor.lead_boxes.extend(levels)


def _lead(corridor: Corridor, ego_s: float, ego_len: float, ids: np.ndarray, ox: FloatArray, oy: FloatArray,
          oyaw: FloatArray, ov: FloatArray, olen: FloatArray, range_m: float) -> darpa.Lead | None:
    """The nearest object ahead in the corridor (centre within half a lane width), standing or driving along it.

    Only the objects :func:`_lead_candidates` leaves are projected (each object's values do not depend on the
    others, and the pick is the first nearest in order either way).
    """
    if not len(ids):
        return None
    ox_l, oy_l, olen_l = ox.tolist(), oy.tolist(), olen.tolist()
    near = _lead_candidates(corridor, ego_s, ego_len, ox_l, oy_l, olen_l, range_m)
    if near is not None and len(near) <= _LEAD_SCALAR_MAX and \
            all(math.isfinite(ox_l[j]) and math.isfinite(oy_l[j]) for j in near):
        return _lead_scalar(corridor, ego_s, ego_len, near, ids, ox_l, oy_l, oyaw, ov, olen_l, range_m)
    if near is not None:
        if not near:
            return None
        if len(near) < len(ids):
            sub = np.array(near, dtype=np.int64)
            ids, ox, oy, oyaw, ov, olen = ids[sub], ox[sub], oy[sub], oyaw[sub], ov[sub], olen[sub]
    s, o, h = corridor.line.project(ox, oy)
    gap = s - ego_s - (ego_len + olen) / 2.0
    same = (np.abs(wrap(oyaw - h)) < math.radians(45)) | (ov < 0.5)
    ok = (np.abs(o) <= corridor.half_width_m) & (s > ego_s) & (gap <= range_m) & same & \
        (s <= corridor.line.length_m)
    if not ok.any():
        return None
    k = int(np.flatnonzero(ok)[np.argmin(gap[ok])])
    return darpa.Lead(int(ids[k]), float(gap[k]), float(ov[k]), float(olen[k]), float(s[k]))


_LEAD_SCALAR_MAX = 8  # candidate objects up to which :func:`_lead` runs on Python floats


def _lead_scalar(corridor: Corridor, ego_s: float, ego_len: float, near: list[int], ids: np.ndarray, ox: list[float],
                 oy: list[float], oyaw: FloatArray, ov: FloatArray, olen: list[float],
                 range_m: float) -> darpa.Lead | None:
    """:func:`_lead`'s projection and pick for the candidate objects ``near``, on Python floats: each object's
    station, offset and heading are :meth:`Polyline.project`'s (see :meth:`Polyline.project_point`), the
    tests its element-wise ones in the same order (``%`` on floats is numpy's ``remainder``), and the pick
    the first smallest gap as ``argmin`` takes it."""
    line = corridor.line
    hw, end = corridor.half_width_m, line.length_m
    limit = math.radians(45)
    oyaw_l, ov_l = oyaw.tolist(), ov.tolist()
    best: tuple[float, int, float] | None = None
    for j in near:
        s, o, h = line.project_point(ox[j], oy[j])
        gap = s - ego_s - (ego_len + olen[j]) / 2.0
        same = abs((oyaw_l[j] - h + math.pi) % (2.0 * math.pi) - math.pi) < limit or ov_l[j] < 0.5
        if abs(o) <= hw and s > ego_s and gap <= range_m and same and s <= end and (best is None or gap < best[0]):
            best = (gap, j, s)
    if best is None:
        return None
    gap, k, s = best
    return darpa.Lead(int(ids[k]), gap, ov_l[k], olen[k], s)


def judge_episode(graph: RoadGraph, mission: Mission, route: Route | None, frames: Sequence[WorldSnapshot],
                  collisions: Sequence[CollisionEvent] = (), params: JudgeParams | None = None) -> dict[str, object]:
    """Judge a recorded episode: each collision event goes with the first frame at or after its time."""
    judge = EpisodeJudge(graph, mission, route, params)
    pending = sorted(collisions, key=lambda c: c.time_s)
    j = 0
    for k, snap in enumerate(frames):
        batch = []
        last = k == len(frames) - 1
        while j < len(pending) and (pending[j].time_s <= snap.time_s + 1e-9 or last):
            batch.append(pending[j])
            j += 1
        judge.add_frame(snap, batch)
    return judge.report()
