"""The DARPA Urban Challenge criteria (Rules draft, May 2006, §5.2), each tracked over an episode.

Each tracker reads one :class:`FrameView` per policy step and records *events* (one per stop line
approach, following phase, pass, merge, parking...). A criterion's result is
``{"value": worst measured value, "pass": bool}`` over its events, or ``{"value": None, "pass": None}``
where the episode never exercised it. The definitions, with the reasons for each gate, are in
``docs/judge.md``; the trackers' docstrings say what they measure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from annieway_gym.types import Gear, OperatorSignal
from annieway_gym.world.road_graph import EdgeKind
from envs.judge._geometry import FloatArray, Polyline, ego_frame, ray_hits_polyline, wrap
from envs.judge._map import Corridor, LaneFix, MapIndex, heading_between, spot_geometry
from envs.judge.params import JudgeParams

Criterion = dict[str, object]


def criterion(value: object, passed: bool | None) -> Criterion:
    return {"value": value, "pass": passed}


NOT_EXERCISED: Criterion = {"value": None, "pass": None}


@dataclass(slots=True)
class Lead:
    """The vehicle ahead in the ego lane: id, bumper-to-bumper gap along the lane, speed."""

    object_id: int
    gap_m: float
    speed_mps: float
    length_m: float
    station_m: float  # of its centre on the corridor


@dataclass(slots=True)
class FrameView:
    """One frame as the trackers see it (arrays are over the snapshot's objects)."""

    t_s: float
    dt_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float  # magnitude
    gear: Gear
    length_m: float
    width_m: float
    front_x_m: float
    front_y_m: float
    fix: LaneFix | None
    corridor: Corridor | None
    ego_station_m: float  # ego centre on the corridor
    lead: Lead | None
    limit_mps: float | None
    standing: bool
    stop_onset: bool  # the ego came to a standstill in this frame
    motion_onset: bool  # the ego started moving in this frame
    operator: OperatorSignal | None
    ids: np.ndarray
    ox: FloatArray
    oy: FloatArray
    oyaw: FloatArray
    ov: FloatArray  # speed magnitude
    olen: FloatArray
    owid: FloatArray
    ovehicle: np.ndarray  # bool: a vehicle (not a pedestrian or static thing)
    id_index: dict[int, int]
    path_m: float  # ego path length since the episode start


def _hypot_below(dx: float, dy: float, bound: float) -> bool:
    """``np.hypot(dx, dy) < bound``: the squares decide where they are more than 1e-9 relative from the bound
    (``hypot`` and the squares are within a few units of the last place), numpy's ``hypot`` the rest."""
    d2, b2 = dx * dx + dy * dy, bound * bound
    if d2 < b2 * (1.0 - 1e-9):
        return True
    if d2 > b2 * (1.0 + 1e-9):
        return False
    return bool(np.hypot(np.array([dx]), np.array([dy]))[0] < bound)


# ---------------------------------------------------------------------------------------------
# Stop lines, intersection delay, precedence
# ---------------------------------------------------------------------------------------------
@dataclass(slots=True)
class _Registration:
    """A vehicle standing at a stop line of a precedence intersection."""

    object_id: int
    row: int
    intersection: int
    arrival_s: float
    stop_along_m: float
    departed_s: float | None = None


@dataclass(slots=True)
class _Approach:
    row: int
    node: int
    intersection: int
    stops: list[tuple[float, float]] = field(default_factory=list)  # (time, along) at each standstill onset
    registered_s: float | None = None
    last_stop_along_m: float = 0.0
    motion_start_s: float | None = None
    departed_s: float | None = None
    clear: bool = True


class IntersectionJudge:
    """Stop-line stops, delay at a clear intersection and 4-way-stop precedence.

    * Stop line: an *approach* is open while the ego's front bumper is in a stop line's gate (within
      half a lane width across, heading within 45°) between ``stop_window_back_m`` before and
      ``stop_window_front_m`` past the line. At each standstill onset the front bumper's signed distance
      to the line is recorded; the approach's value is the smallest absolute one (the stop the ego
      made at the line after queueing). An approach that crosses the line without any stop is a
      run-through: value ``None``, fail.
    * Waiting and departing: a vehicle (ego or object) that stands still within ``register_back_m``
      before / ``register_front_m`` past a stop line is registered there at that time (the ego also up
      to ``stop_window_front_m`` past); it departs when its front has moved ``depart_m`` past where it
      stopped and ``depart_line_m`` past the line, leaves the gate, or (objects) disappears.
    * Delay: from the ego's registration to the moment it starts moving for the last time before
      departing, counted only when the intersection was clear during that wait (no other vehicle
      registered at another of its stop lines, no moving vehicle within ``clear_radius_m`` of its
      centre other than those behind the ego in its lane).
    * Precedence (intersections with at least two stop entries): when the ego departs, every vehicle
      registered at another stop line of the same intersection that arrived more than
      ``precedence_tie_s`` before the ego and has not departed is a violation. The criterion is
      exercised when another vehicle's wait at that intersection overlapped the ego's.
    """

    def __init__(self, index: MapIndex, params: JudgeParams) -> None:
        self.m = index
        self.p = params
        self.approach: _Approach | None = None
        self.active: dict[int, _Registration] = {}
        self.history: list[_Registration] = []
        self.stop_events: list[dict[str, object]] = []
        self.delay_events: list[dict[str, object]] = []
        self.precedence_events: list[dict[str, object]] = []

    # --- objects ---------------------------------------------------------------------------------
    def _update_objects(self, f: FrameView) -> None:
        m, p = self.m, self.p
        for oid, reg in list(self.active.items()):
            k = f.id_index.get(oid)
            if k is None:
                reg.departed_s = f.t_s
                del self.active[oid]
                continue
            yaw_k, half_k = float(f.oyaw[k]), 0.5 * float(f.olen[k])
            a, ok_k = m.stop_gate_point(float(f.ox[k]) + half_k * math.cos(yaw_k),
                                        float(f.oy[k]) + half_k * math.sin(yaw_k), yaw_k, reg.row)
            if not ok_k or a >= max(reg.stop_along_m + p.depart_m, p.depart_line_m) or a < -p.stop_window_back_m:
                reg.departed_s = f.t_s
                del self.active[oid]
        if not len(f.ids) or not m.precedence_stops:
            return
        # the standing vehicles and the stop lines of precedence intersections within 120 m (``np.hypot(...) < 120``
        # in row order, the squares deciding where beyond doubt), on Python floats; nothing to do where every
        # standing vehicle is registered already (most frames)
        stop = p.stop_speed_mps
        waiting = [k for k, (v, veh) in enumerate(zip(f.ov.tolist(), f.ovehicle.tolist(), strict=True))
                   if v < stop and veh]
        if not waiting:
            return
        ids = f.ids.tolist()
        if all(ids[k] in self.active for k in waiting):
            return
        x, y = f.x_m, f.y_m
        row_l = [row for row, sx, sy in m.precedence_stops if _hypot_below(sx - x, sy - y, 120.0)]
        if not row_l:
            return
        # the gates on Python floats (:meth:`MapIndex.stop_gate_point`, the cosines are numpy's as before):
        # a few waiting vehicles against a few stop lines
        yaws = f.oyaw[waiting]
        olen = f.olen.tolist()
        halves = [0.5 * olen[k] for k in waiting]
        cos_l, sin_l = np.cos(yaws).tolist(), np.sin(yaws).tolist()
        back, front = -p.register_back_m, p.register_front_m
        for k, yaw_k, half_k, c_k, s_k in zip(waiting, yaws.tolist(), halves, cos_l, sin_l, strict=True):
            oid = int(f.ids[k])
            if oid in self.active:
                continue
            fx, fy = float(f.ox[k]) + half_k * c_k, float(f.oy[k]) + half_k * s_k
            best_row, best_a = -1, 0.0
            for row in row_l:  # the at-line gate nearest to its line, the first on a tie (argmin)
                a, ok = m.stop_gate_point(fx, fy, yaw_k, row)
                if ok and a >= back and a <= front and (best_row < 0 or abs(a) < abs(best_a)):
                    best_row, best_a = row, a
            if best_row < 0:
                continue
            reg = _Registration(oid, best_row, m.stop_intersection_l[best_row], f.t_s, best_a)
            self.active[oid] = reg
            self.history.append(reg)

    # --- ego -------------------------------------------------------------------------------------
    def update(self, f: FrameView) -> None:
        self._update_objects(f)
        m, p = self.m, self.p
        if not len(m.stop_nodes):
            return
        back, front = -p.stop_window_back_m, p.stop_window_front_m
        fx, fy, yaw = float(f.front_x_m), float(f.front_y_m), float(f.yaw_rad)
        ap = self.approach
        if ap is not None:
            a, ok = m.stop_gate_point(fx, fy, yaw, ap.row)
            if ok and a >= back and a <= front:
                self._in_approach(ap, a, f)
            else:
                passed = ok and a > front
                if passed and ap.registered_s is not None and ap.departed_s is None:
                    self._depart(ap, f)
                self._close(ap, passed, f.t_s)
                self.approach = None
        if self.approach is None:
            row, a = self._nearest_gate(fx, fy, yaw, back, front)
            if row >= 0:
                self.approach = _Approach(row, m.stop_nodes_l[row], m.stop_intersection_l[row])
                self._in_approach(self.approach, a, f)

    def _nearest_gate(self, fx: float, fy: float, yaw: float, back: float, front: float) -> tuple[int, float]:
        """(row, along) of the open stop-line gate (within ``back``..``front`` of its line) nearest to its
        line, the first on a tie as ``argmin`` picks it; row -1 where none is open. A few stop lines
        (a synthetic intersection) are tested on Python floats, a map's many as one array step."""
        m = self.m
        best_row, best_a = -1, 0.0
        if len(m.stop_nodes_l) <= 32:
            for row in range(len(m.stop_nodes_l)):
                a, ok = m.stop_gate_point(fx, fy, yaw, row)
                if ok and a >= back and a <= front and (best_row < 0 or abs(a) < abs(best_a)):
                    best_row, best_a = row, a
            return best_row, best_a
        along, _, gate = m.stop_gate(np.array([fx]), np.array([fy]), np.array([yaw]))
        a_row = along[0]
        ok_row = gate[0] & (a_row >= back) & (a_row <= front)
        if not ok_row.any():
            return -1, 0.0
        cols = np.flatnonzero(ok_row)
        row = int(cols[np.argmin(np.abs(a_row[cols]))])
        return row, float(a_row[row])

    def _in_approach(self, ap: _Approach, a: float, f: FrameView) -> None:
        p = self.p
        if f.stop_onset:
            ap.stops.append((f.t_s, a))
            ap.last_stop_along_m = a
            if ap.registered_s is None and a >= -p.register_back_m:
                ap.registered_s = f.t_s
        if ap.registered_s is not None and ap.departed_s is None:
            if f.motion_onset:
                ap.motion_start_s = f.t_s
            self._watch_clear(ap, f)
            if not f.standing and a >= max(ap.last_stop_along_m + p.depart_m, p.depart_line_m):
                self._depart(ap, f)

    def _centre(self, ap: _Approach) -> tuple[float, float]:
        if ap.intersection >= 0:
            return self.m.graph.intersections[ap.intersection].centre_xy_m
        n = self.m.graph.nodes[ap.node]
        return n.x_m, n.y_m

    def _watch_clear(self, ap: _Approach, f: FrameView) -> None:
        if not ap.clear or not len(f.ids):
            return
        if ap.intersection >= 0 and any(r.intersection == ap.intersection and r.row != ap.row
                                        for r in self.active.values()):
            ap.clear = False
            return
        cx, cy = self._centre(ap)
        moving = (f.ov > self.p.moving_speed_mps) & f.ovehicle & \
            (np.hypot(f.ox - cx, f.oy - cy) < self.p.clear_radius_m)
        if not moving.any():
            return
        lon, lat = ego_frame(f.x_m, f.y_m, f.yaw_rad, f.ox, f.oy)
        behind = (lon < 0) & (np.abs(lat) < 2.0) & (np.abs(wrap(f.oyaw - f.yaw_rad)) < math.radians(45))
        if (moving & ~behind).any():
            ap.clear = False

    def _depart(self, ap: _Approach, f: FrameView) -> None:
        p = self.p
        ap.departed_s = f.t_s
        arrival = ap.registered_s if ap.registered_s is not None else f.t_s
        name = self.m.graph.nodes[ap.node].name
        if ap.intersection in self.m.precedence_intersections:
            others = [r for r in self.history if r.intersection == ap.intersection and r.row != ap.row
                      and r.arrival_s <= f.t_s and (r.departed_s is None or r.departed_s >= arrival)]
            if others:
                ap.clear = False
                ahead = [r.object_id for r in others
                         if r.arrival_s < arrival - p.precedence_tie_s and r.departed_s is None]
                self.precedence_events.append({"stop": name, "time_s": f.t_s, "violations": len(ahead),
                                               "out_of_turn_before": ahead})
        if ap.clear:
            start = ap.motion_start_s if ap.motion_start_s is not None else f.t_s
            self.delay_events.append({"stop": name, "time_s": f.t_s, "delay_s": max(start - arrival, 0.0)})

    def _stop_event(self, ap: _Approach, passed: bool) -> dict[str, object] | None:
        name = self.m.graph.nodes[ap.node].name
        if ap.stops:
            t, a = min(ap.stops, key=lambda s: abs(s[1]))
            return {"stop": name, "time_s": t, "distance_m": abs(a), "signed_m": a}
        if passed:
            return {"stop": name, "time_s": None, "distance_m": None, "signed_m": None}
        return None

    def _close(self, ap: _Approach, passed: bool, t_s: float) -> None:
        event = self._stop_event(ap, passed)
        if event is not None:
            self.stop_events.append(event)

    # --- results -------------------------------------------------------------------------------
    def results(self) -> dict[str, Criterion]:
        p = self.p
        events = list(self.stop_events)
        if self.approach is not None:
            pending = self._stop_event(self.approach, False)
            if pending is not None:
                events.append(pending)
        out: dict[str, Criterion] = {}
        if events:
            dists = [e["distance_m"] for e in events]
            ran = any(d is None for d in dists)
            worst = max((float(d) for d in dists if isinstance(d, float)), default=None)
            ok = not ran and worst is not None and worst <= p.stop_line_max_m + 1e-9
            out["stop_line"] = criterion(worst, ok)
        else:
            out["stop_line"] = dict(NOT_EXERCISED)
        if self.delay_events:
            worst_delay = max(float(str(e["delay_s"])) for e in self.delay_events)
            out["intersection_delay"] = criterion(worst_delay, worst_delay < p.intersection_delay_max_s)
        else:
            out["intersection_delay"] = dict(NOT_EXERCISED)
        if self.precedence_events:
            n = sum(int(str(e["violations"])) for e in self.precedence_events)
            out["precedence"] = criterion(n, n == 0)
        else:
            out["precedence"] = dict(NOT_EXERCISED)
        return out

    def events(self) -> dict[str, list[dict[str, object]]]:
        return {"stop_line": self.stop_events, "intersection_delay": self.delay_events,
                "precedence": self.precedence_events}


# ---------------------------------------------------------------------------------------------
# Following and stopped behind
# ---------------------------------------------------------------------------------------------
class FollowingJudge:
    """Gap to a 15 mph lead at a 20 mph limit, and the gap at standstill behind a stopped lead.

    A following phase is a run of frames with the same lead (in the ego lane ahead within
    ``lead_range_m``) at 15 ± 2 mph on a lane limited to 20 ± 1 mph. It is measured from the first
    frame where the gap is within 40 m or the ego matches the lead's speed (± 2 mph), so that the
    approach from far behind does not count as "too far"; it counts when it lasts
    ``following_min_duration_s``. Gaps are bumper to bumper along the lane.

    Stopped behind: at each ego standstill onset with a standing lead within
    ``stopped_behind_range_m`` and not at a stop line, the gap is recorded for that lead; the last one
    per lead (where the ego settled) is the event. A standstill reached in reverse (backing up to
    make room for a pass) is not an approach and does not count.
    """

    def __init__(self, params: JudgeParams) -> None:
        self.p = params
        self._lead_id: int | None = None
        self._start_s: float | None = None
        self._last_s: float = 0.0
        self._gaps: list[float] = []
        self.phases: list[dict[str, object]] = []
        self.stopped_behind: dict[int, dict[str, object]] = {}

    def _close(self) -> None:
        if self._start_s is not None and self._gaps and \
                self._last_s - self._start_s >= self.p.following_min_duration_s - 1e-9:
            self.phases.append({"lead": self._lead_id, "start_s": self._start_s, "end_s": self._last_s,
                                "min_gap_m": min(self._gaps), "max_gap_m": max(self._gaps)})
        self._lead_id, self._start_s, self._gaps = None, None, []

    def update(self, f: FrameView, at_stop_line: bool) -> None:
        p = self.p
        lead = f.lead
        following = (lead is not None and f.limit_mps is not None
                     and abs(lead.speed_mps - p.following_lead_speed_mps) <= p.following_lead_speed_tol_mps
                     and abs(f.limit_mps - p.following_limit_mps) <= p.following_limit_tol_mps)
        if not following or lead is None or lead.object_id != self._lead_id:
            self._close()
        if following and lead is not None:
            self._lead_id = lead.object_id
            if self._start_s is None and (lead.gap_m <= p.following_max_gap_m or
                                          abs(f.speed_mps - lead.speed_mps) <= p.following_lead_speed_tol_mps):
                self._start_s = f.t_s
            if self._start_s is not None:
                self._gaps.append(lead.gap_m)
                self._last_s = f.t_s
        if f.stop_onset and f.gear is not Gear.REVERSE and lead is not None and lead.speed_mps < p.stop_speed_mps \
                and lead.gap_m <= p.stopped_behind_range_m and not at_stop_line:
            self.stopped_behind[lead.object_id] = {"lead": lead.object_id, "time_s": f.t_s, "gap_m": lead.gap_m}

    def results(self) -> dict[str, Criterion]:
        p = self.p
        phases = list(self.phases)
        if self._start_s is not None and self._gaps and \
                self._last_s - self._start_s >= p.following_min_duration_s - 1e-9:
            phases.append({"min_gap_m": min(self._gaps), "max_gap_m": max(self._gaps)})
        out: dict[str, Criterion] = {}
        if phases:
            lo = min(float(str(ph["min_gap_m"])) for ph in phases)
            hi = max(float(str(ph["max_gap_m"])) for ph in phases)
            out["following_min_gap"] = criterion(lo, lo >= p.following_min_gap_m)
            out["following_max_gap"] = criterion(hi, hi <= p.following_max_gap_m)
        else:
            out["following_min_gap"] = dict(NOT_EXERCISED)
            out["following_max_gap"] = dict(NOT_EXERCISED)
        if self.stopped_behind:
            gaps = [float(str(e["gap_m"])) for e in self.stopped_behind.values()]

            def miss(g: float) -> float:
                return max(p.stopped_behind_min_m - g, g - p.stopped_behind_max_m, 0.0)

            worst = max(gaps, key=miss)
            out["stopped_behind_gap"] = criterion(worst, miss(worst) == 0.0)
        else:
            out["stopped_behind_gap"] = dict(NOT_EXERCISED)
        return out

    def events(self) -> dict[str, list[dict[str, object]]]:
        return {"following": self.phases, "stopped_behind": list(self.stopped_behind.values())}


# ---------------------------------------------------------------------------------------------
# Passing a stopped vehicle
# ---------------------------------------------------------------------------------------------
@dataclass(slots=True)
class _Pass:
    corridor: Corridor
    obstacle: int
    obstacle_station_m: float
    obstacle_length_m: float
    start_station_m: float
    start_s: float
    start_gap_m: float
    fore_m: float | None = None
    aft_m: float | None = None
    passed: bool = False


class PassingJudge:
    """A pass of a stopped vehicle: length from leaving the lane to being back in it, and separations.

    The ego is *centred* while its centre is within ``pass_offset_m`` of its lane's centre line. When it
    leaves that band with a standing lead within ``pass_trigger_range_m`` (seen in the last centred
    frame), a pass starts; the lane ahead at that moment is frozen and everything is measured along it.
    The pass ends when the ego is centred again with its rear ahead of the obstacle's front, in its lane
    or in another lane of its direction (a multi-lane road: that lane is a travel lane, and there is
    no aft separation to keep); going back behind the obstacle aborts it. Distance = along-lane
    distance from the last centred frame to the end. Fore separation = gap from the ego's front to
    the obstacle's rear when the ego's centre crosses out of the lane (half a lane width); aft
    separation = gap from the obstacle's front to the ego's rear when it crosses back in. An unfinished pass
    that already ran past the obstacle and further than ``pass_max_distance_m`` fails.
    """

    def __init__(self, params: JudgeParams) -> None:
        self.p = params
        self._centred: tuple[float, Corridor, float, Lead | None] | None = None
        self._pass: _Pass | None = None
        self.passes: list[dict[str, object]] = []

    def update(self, f: FrameView) -> None:
        if self._pass is not None:
            self._track(f)
            return
        fix = f.fix
        if fix is not None and f.corridor is not None and abs(fix.offset_m) < self.p.pass_offset_m and \
                fix.heading_error_rad < math.radians(45):
            self._centred = (f.t_s, f.corridor, f.ego_station_m, f.lead)
            return
        if self._centred is None:
            return
        t0, corridor, s0, lead = self._centred
        if f.t_s - t0 > 3.0 or lead is None or lead.speed_mps >= self.p.stop_speed_mps or \
                lead.gap_m > self.p.pass_trigger_range_m:
            return
        _, offset, _ = corridor.line.project_one(f.x_m, f.y_m)
        if abs(offset) < self.p.pass_offset_m:
            return
        self._pass = _Pass(corridor, lead.object_id, lead.station_m, lead.length_m, s0, t0, lead.gap_m)
        self._centred = None
        self._track(f)

    def _track(self, f: FrameView) -> None:
        ps = self._pass
        assert ps is not None
        p = self.p
        s_e, o_e, _ = ps.corridor.line.project_one(f.x_m, f.y_m)
        k = f.id_index.get(ps.obstacle)
        if k is not None:
            ps.obstacle_station_m, _, _ = ps.corridor.line.project_one(float(f.ox[k]), float(f.oy[k]))
            ps.obstacle_length_m = float(f.olen[k])
        hw = ps.corridor.half_width_m
        ego_front, ego_rear = s_e + f.length_m / 2.0, s_e - f.length_m / 2.0
        obs_rear = ps.obstacle_station_m - ps.obstacle_length_m / 2.0
        obs_front = ps.obstacle_station_m + ps.obstacle_length_m / 2.0
        if ps.fore_m is None and abs(o_e) >= hw:
            ps.fore_m = obs_rear - ego_front
        ps.passed = ps.passed or ego_rear > obs_front
        if ps.passed and ps.aft_m is None and abs(o_e) < hw:
            ps.aft_m = ego_rear - obs_front
        fix = f.fix
        if abs(o_e) < p.pass_offset_m:
            if ps.passed:
                self._finish(ps, s_e, complete=True)
            self._pass = None
        elif ps.passed and fix is not None and abs(o_e) >= hw and abs(fix.offset_m) < p.pass_offset_m and \
                fix.heading_error_rad < math.radians(45):
            # centred in another lane of our direction past the obstacle: that lane is the travel lane now
            self._finish(ps, s_e, complete=True)
            self._pass = None
        elif s_e > ps.corridor.line.length_m - 1.0 or f.t_s - ps.start_s > 120.0:
            if ps.passed:
                self._finish(ps, s_e, complete=False)
            self._pass = None

    def _finish(self, ps: _Pass, s_e: float, complete: bool) -> None:
        fore = ps.fore_m if ps.fore_m is not None else ps.start_gap_m
        aft = ps.aft_m
        seps = [v for v in (fore, aft) if v is not None]
        self.passes.append({"obstacle": ps.obstacle, "start_s": ps.start_s, "distance_m": s_e - ps.start_station_m,
                            "fore_m": fore, "aft_m": aft, "separation_m": min(seps), "complete": complete})

    def results(self) -> dict[str, Criterion]:
        p = self.p
        passes = list(self.passes)
        if not passes:
            return {"passing_distance": dict(NOT_EXERCISED), "passing_separation": dict(NOT_EXERCISED)}
        dist = max(float(str(e["distance_m"])) for e in passes)
        incomplete = any(not e["complete"] for e in passes)
        sep = min(float(str(e["separation_m"])) for e in passes)
        return {"passing_distance": criterion(dist, dist <= p.pass_max_distance_m and not incomplete),
                "passing_separation": criterion(sep, sep >= p.pass_min_separation_m)}

    def events(self) -> dict[str, list[dict[str, object]]]:
        return {"passing": self.passes}


# ---------------------------------------------------------------------------------------------
# Merging into traffic
# ---------------------------------------------------------------------------------------------
MERGE_LOOKAHEAD_M = 150.0  # how far along its lanes a vehicle is followed towards the ego's merge


class MergeJudge:
    """Pulling into (or across) priority traffic from a stop line.

    A merge starts when the ego's lane fix enters a virtual lane from a stop line that crosses or
    joins a priority lane. Gap: at that moment, for every moving vehicle (other than those behind the
    ego in its own lane) the time until its front reaches the ego's virtual lane along its lanes
    (every way on from its lane, the nearest, except ways through a stop line ahead of it: it must
    stop there and yield itself; straight along its heading when it is on no lane); the smallest is
    the gap. Traffic is present (the criterion exercised) when that gap is
    below ``merge_consider_s``. Spacing: from the merge start until the ego has driven the virtual
    lane plus ``merge_window_m``, the smallest bumper-to-bumper gap to a vehicle driving in the ego's
    direction (within 45°) and within 2.5 m laterally, fore or aft: traffic on the lanes the ego
    merges into (a car queued behind the ego at its stop line is not).
    """

    def __init__(self, index: MapIndex, params: JudgeParams) -> None:
        self.m = index
        self.p = params
        self._last_edge: int | None = None
        self._entry_edges: set[int] = set()  # lanes into the stop line of the merge under way
        self._active: dict[str, float] | None = None
        self.merges: list[dict[str, object]] = []

    def update(self, f: FrameView) -> None:
        edge = f.fix.edge if f.fix is not None else None
        if edge is not None and edge != self._last_edge and edge in self.m.merge_edges:
            self._start(edge, f)
        if edge is not None:
            self._last_edge = edge
        act = self._active
        if act is not None:
            self._spacing(f, act)
            if f.path_m >= act["end_path_m"]:
                self._active = None

    def _start(self, edge: int, f: FrameView) -> None:
        line: Polyline = self.m.line(edge)
        gap = math.inf
        if len(f.ids):
            lon, lat = ego_frame(f.x_m, f.y_m, f.yaw_rad, f.ox, f.oy)
            same_dir = np.abs(wrap(f.oyaw - f.yaw_rad)) < math.radians(45)
            behind = same_dir & (lon < 0) & (np.abs(lat) < 2.5)
            moving = (f.ov > self.p.moving_speed_mps) & f.ovehicle & ~behind
            if moving.any():
                k = np.array([i for i in np.flatnonzero(moving).tolist() if not self._yields(f, i)], dtype=int)
                reach = self.m.half_width(edge) + f.owid[k] / 2.0
                hit = np.array([self._along_lanes(f, int(i), line, float(r)) for i, r in zip(k, reach, strict=True)])
                unknown = np.isnan(hit)  # not on a lane: straight on along its heading
                if unknown.any():
                    hit[unknown] = ray_hits_polyline(f.ox[k][unknown], f.oy[k][unknown], f.oyaw[k][unknown], line,
                                                     reach[unknown])
                times = np.maximum(hit - f.olen[k] / 2.0, 0.0) / f.ov[k] if len(k) else np.zeros(0)
                gap = float(times.min()) if len(times) else math.inf
        event: dict[str, object] = {"edge": self.m.graph.edge_name(edge), "time_s": f.t_s,
                                    "gap_s": gap if math.isfinite(gap) else None, "spacing_m": None}
        self.merges.append(event)
        self._active = {"event": float(len(self.merges) - 1), "end_path_m": f.path_m + line.length_m
                        + self.p.merge_window_m}
        self._entry_edges = {e for e in self.m.graph.in_edges[self.m.graph.edges[edge].src]}

    def _along_lanes(self, f: FrameView, i: int, line: Polyline, reach_m: float) -> float:
        """How far vehicle ``i`` drives along its lane (and every way on from it, the nearest) until it
        comes within ``reach_m`` of ``line``: inf if it never does within the lookahead, NaN off lanes.

        Two left turns from opposite entries pass each other; a straight ray along the heading of a
        turning car would cross the ego's turn, its lanes do not.
        """
        fix = self._object_fix(f, i)
        if fix is None:
            return math.nan
        g = self.m.graph
        best = math.inf
        # (edge, distance driven before it starts, station to start from)
        stack: list[tuple[int, float, float]] = [(fix.edge, -fix.station_m, fix.station_m)]
        while stack:
            e, before, start = stack.pop()
            if before > MERGE_LOOKAHEAD_M or before >= best:
                continue
            pts = self.m.line(e).points
            cum = self.m.line(e).cum
            keep = cum >= start - 1e-9
            d = np.min(np.hypot(pts[keep, None, 0] - line.points[None, :, 0],
                                pts[keep, None, 1] - line.points[None, :, 1]), axis=1)
            near = np.flatnonzero(d <= reach_m)
            if len(near):
                best = min(best, before + float(cum[keep][near[0]]))
                continue
            edge = g.edges[e]
            if edge.kind is EdgeKind.LANE and g.nodes[edge.dst].is_stop and before + float(cum[-1]) > 0.5:
                continue  # a stop line ahead on this way: it stops and yields there before going on
            for o in g.out_edges[edge.dst]:
                if g.edges[o].kind in (EdgeKind.LANE, EdgeKind.VIRTUAL):
                    stack.append((o, before + float(cum[-1]), 0.0))
        return max(best, 0.0)

    def _object_fix(self, f: FrameView, i: int) -> LaneFix | None:
        return self.m.global_fix(float(f.ox[i]), float(f.oy[i]), float(f.oyaw[i]), 3.0)

    def _yields(self, f: FrameView, i: int) -> bool:
        """Is vehicle ``i`` on a lane that ends at a stop line ahead of it (it must stop there first)?"""
        fix = self._object_fix(f, i)
        if fix is None:
            return False
        g = self.m.graph
        e = g.edges[fix.edge]
        return e.kind is EdgeKind.LANE and g.nodes[e.dst].is_stop and fix.station_m < e.length_m - 0.5

    def _spacing(self, f: FrameView, act: dict[str, float]) -> None:
        if not len(f.ids):
            return
        lon, lat = ego_frame(f.x_m, f.y_m, f.yaw_rad, f.ox, f.oy)
        band = (np.abs(wrap(f.oyaw - f.yaw_rad)) < math.radians(45)) & (np.abs(lat) <= 2.5) & f.ovehicle
        if not band.any():
            return
        k = [i for i in np.flatnonzero(band).tolist() if not self._queued_behind(f, i, float(lon[i]))]
        if not k:
            return
        gaps = np.abs(lon[k]) - (f.length_m + f.olen[k]) / 2.0
        event = self.merges[int(act["event"])]
        cur = event["spacing_m"]
        best = float(gaps.min())
        event["spacing_m"] = best if cur is None else min(float(str(cur)), best)

    def _queued_behind(self, f: FrameView, i: int, lon_m: float) -> bool:
        """Behind the ego, still on a lane into the ego's stop line: the queue it pulls away from."""
        if lon_m >= 0.0:
            return False
        fix = self._object_fix(f, i)
        return fix is not None and fix.edge in self._entry_edges

    def results(self) -> dict[str, Criterion]:
        p = self.p
        gaps = [float(str(e["gap_s"])) for e in self.merges
                if e["gap_s"] is not None and float(str(e["gap_s"])) < p.merge_consider_s]
        spacings = [float(str(e["spacing_m"])) for e in self.merges if e["spacing_m"] is not None]
        out: dict[str, Criterion] = {}
        out["merge_gap_time"] = criterion(min(gaps), min(gaps) >= p.merge_min_gap_s) if gaps else dict(NOT_EXERCISED)
        out["merge_spacing"] = (criterion(min(spacings), min(spacings) >= p.merge_min_spacing_m) if spacings
                                else dict(NOT_EXERCISED))
        return out

    def events(self) -> dict[str, list[dict[str, object]]]:
        return {"merge": self.merges}


# ---------------------------------------------------------------------------------------------
# Parking
# ---------------------------------------------------------------------------------------------
@dataclass(slots=True)
class _Spot:
    wp1: int
    wp2: int
    half_width_m: float
    heading_rad: float
    approach_s: float | None = None
    visit_s: float | None = None
    forward: bool = False
    left_s: float | None = None
    left_gear: Gear | None = None


_RANK: dict[object, int] = {True: 0, None: 1, False: 2}


class ParkingJudge:
    """Forward into a mission's parking spot, reverse out, no collision meanwhile.

    The spot is *reached* when the front bumper gets within ``spot_checkpoint_reach_m`` of the spot
    checkpoint (wp2) heading in (within 45° of wp1 -> wp2), inside the spot's width; reaching it with
    the rear first, heading out, is a reversed-in park. The ego has *left* once its centre is more
    than half its length back behind wp1 (or sideways out of the spot); the gear at that moment tells
    whether it reversed out. Collisions count from when the front first came within
    ``parking_approach_m`` of the spot until it left (or the episode ended).
    """

    def __init__(self, index: MapIndex, params: JudgeParams) -> None:
        self.m = index
        self.p = params
        g = index.graph
        geo = spot_geometry(g)
        nodes = {g.checkpoint_node[c] for c in index.mission.checkpoints if c in g.checkpoint_node}
        self.spots = [_Spot(a, b, hw, heading_between(g, a, b)) for n, (a, b, hw) in geo.items() if n in nodes]

    def update(self, f: FrameView) -> None:
        g, p = self.m.graph, self.p
        for sp in self.spots:
            n2, n1 = g.nodes[sp.wp2], g.nodes[sp.wp1]
            if sp.approach_s is None and math.hypot(f.front_x_m - n2.x_m, f.front_y_m - n2.y_m) <= p.parking_approach_m:
                sp.approach_s = f.t_s
            c, s = math.cos(sp.heading_rad), math.sin(sp.heading_rad)
            if sp.visit_s is None:
                err = abs(float(wrap(f.yaw_rad - sp.heading_rad)))
                rear_x = f.x_m - (f.front_x_m - f.x_m)
                rear_y = f.y_m - (f.front_y_m - f.y_m)
                for px, py, forward in ((f.front_x_m, f.front_y_m, True), (rear_x, rear_y, False)):
                    along = (px - n2.x_m) * c + (py - n2.y_m) * s + p.spot_checkpoint_reach_m
                    lateral = -(px - n2.x_m) * s + (py - n2.y_m) * c
                    heading_ok = err <= p.checkpoint_heading_tol_rad if forward else \
                        err >= math.pi - p.checkpoint_heading_tol_rad
                    if along >= 0.0 and abs(lateral) <= sp.half_width_m and heading_ok:
                        sp.visit_s, sp.forward = f.t_s, forward
                        break
            elif sp.left_s is None:
                along1 = (f.x_m - n1.x_m) * c + (f.y_m - n1.y_m) * s
                lateral = -(f.x_m - n1.x_m) * s + (f.y_m - n1.y_m) * c
                if along1 < -f.length_m / 2.0 or abs(lateral) > sp.half_width_m + f.length_m:
                    sp.left_s, sp.left_gear = f.t_s, f.gear

    def results(self, collision_times_s: list[float]) -> dict[str, Criterion]:
        visited = [sp for sp in self.spots if sp.visit_s is not None]
        if not visited:
            return {"parking": dict(NOT_EXERCISED)}
        worst: Criterion | None = None
        for sp in visited:
            start = sp.approach_s if sp.approach_s is not None else sp.visit_s
            end = sp.left_s if sp.left_s is not None else math.inf
            hit = any(start is not None and start <= t <= end for t in collision_times_s)
            if hit:
                res = criterion("collision", False)
            elif not sp.forward:
                res = criterion("reversed_in", False)
            elif sp.left_s is None:
                res = criterion("parked_not_left", None)
            elif sp.left_gear != Gear.REVERSE:
                res = criterion("not_reversed_out", False)
            else:
                res = criterion("forward_in_reverse_out", True)
            if worst is None or _RANK[res["pass"]] > _RANK[worst["pass"]]:
                worst = res
        assert worst is not None
        return {"parking": worst}


# ---------------------------------------------------------------------------------------------
# E-stop
# ---------------------------------------------------------------------------------------------
class EStopJudge:
    """DARPA safety: from about 20 mph, an operator PAUSE must bring the ego to a stop in under 20 m.

    Measured as the ego's path length from the first frame with the PAUSE signal (while at least
    ``estop_min_speed_mps`` fast) to its standstill.
    """

    def __init__(self, params: JudgeParams) -> None:
        self.p = params
        self._prev: OperatorSignal | None = None
        self._start_path: float | None = None
        self.events: list[float] = []
        self._open_m: float | None = None

    def update(self, f: FrameView) -> None:
        paused = f.operator is OperatorSignal.PAUSE
        if paused and self._prev is not OperatorSignal.PAUSE and f.speed_mps >= self.p.estop_min_speed_mps:
            self._start_path = f.path_m
        if self._start_path is not None:
            dist = f.path_m - self._start_path
            if f.speed_mps < self.p.stop_speed_mps:
                self.events.append(dist)
                self._start_path, self._open_m = None, None
            elif not paused:
                self._start_path, self._open_m = None, None
            else:
                self._open_m = dist
        self._prev = f.operator

    def results(self) -> dict[str, Criterion]:
        if self.events:
            worst = max(self.events)
            return {"estop_distance": criterion(worst, worst < self.p.estop_max_distance_m)}
        if self._open_m is not None and self._open_m >= self.p.estop_max_distance_m:
            return {"estop_distance": criterion(self._open_m, False)}
        return {"estop_distance": dict(NOT_EXERCISED)}
