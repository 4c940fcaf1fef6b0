"""Traffic that obeys the rules: IDM along fixed routes, full stops, 4-way-stop order, gap acceptance.

Every NPC is a :class:`TrafficVehicle` (a highway-env ``Vehicle`` with its own :class:`IDMParams`
and its route of lane indices) whose state lives in the :class:`TrafficManager`'s numpy arrays:
the station along its route polyline and its speed. Vehicles never search for their lane; the
route says which edge a station is on. Per frame the manager

1. finds each NPC's leader from the edges it is about to drive (other NPCs and the ego on those
   edges, blockades on them) and, for vehicles not on the route, from a forward corridor;
2. runs the intersection rules, one crossing at a time per NPC: a full stop at a stop line (front
   bumper within a metre of it), then at an all-way stop the first vehicle by arrival time goes
   (first come, first served; ties by id), at a yield entry a gap in the priority traffic is
   needed (time to the conflict point above the vehicle's gap-acceptance time), and on the
   priority road a left turn waits for oncoming traffic. Every movement also needs its
   conflicting movements (crossing or merging virtual lanes) free of reservations and of the ego,
   and room behind the exit;
3. integrates the IDM acceleration of all NPCs at once (no negative speeds, ballistic stop).

Parameters are per instance (drawn at spawn from the env's seeded generator): nothing is written
to a class, unlike highway-env's ``IntersectionEnv`` that mutates ``IDMVehicle``'s class attributes.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.kinematics import Vehicle

from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from envs.road_builder import LaneIndex, RoadNetworkIndex, RoutePath

EGO_ID = 0
EGO_CROSSING_TIMEOUT_S = 20.0  # an ego that stands inside the intersection longer releases its hold
MAX_DECEL_MPS2 = 9.0  # physical braking limit
LOOKAHEAD_M = 80.0
TURN_THRESHOLD_RAD = math.radians(30.0)
_COS_40 = math.cos(math.radians(40.0))


@dataclass(frozen=True, slots=True)
class IDMParams:
    """One driver: IDM parameters plus the rule-following ones (per vehicle, never per class)."""

    desired_speed_mps: float = 10.0
    time_headway_s: float = 1.5
    min_gap_m: float = 2.0
    max_accel_mps2: float = 1.5
    comfort_decel_mps2: float = 2.0
    delta: float = 4.0
    gap_acceptance_s: float = 5.0  # the gap in priority traffic this driver needs
    stop_wait_s: float = 1.0  # standing time at a stop line before it may go
    turn_speed_mps: float = 5.0

    @classmethod
    def sample(cls, rng: np.random.Generator, desired_speed_mps: float = 10.0) -> IDMParams:
        return cls(desired_speed_mps=float(desired_speed_mps * rng.uniform(0.85, 1.1)),
                   time_headway_s=float(rng.uniform(1.2, 1.8)), min_gap_m=float(rng.uniform(1.5, 2.5)),
                   max_accel_mps2=float(rng.uniform(1.2, 2.0)), comfort_decel_mps2=float(rng.uniform(1.8, 2.6)),
                   delta=4.0, gap_acceptance_s=float(rng.uniform(4.5, 6.5)),
                   stop_wait_s=float(rng.uniform(0.8, 1.5)), turn_speed_mps=float(rng.uniform(4.5, 6.0)))


class TrafficVehicle(Vehicle):
    """An NPC: a highway-env vehicle that follows its route; the :class:`TrafficManager` moves it.

    ``act`` and ``step`` do nothing, so a highway-env ``Road.act()/step()`` leaves NPCs alone and
    nothing here ever calls the global nearest-lane search.
    """

    def __init__(self, road: Road, vehicle_id: int, path: RoutePath, route: list[LaneIndex], idm: IDMParams,
                 length_m: float = 4.8, width_m: float = 1.9) -> None:
        self.LENGTH = length_m
        self.WIDTH = width_m
        x, y, h = path.pose_at(0.0)
        super().__init__(None, [x, y], h, 0.0)  # no road here: that skips highway-env's lane search
        self.road = road
        self.vehicle_id = vehicle_id
        self.path = path
        self.route = route
        self.idm = idm
        self.stalled = False
        self.color = (100, 200, 255)
        self.lane_index = route[0] if route else None
        self.lane = road.network.get_lane(self.lane_index) if self.lane_index is not None else None

    def act(self, action: dict | str | None = None) -> None:
        pass

    def step(self, dt: float) -> None:
        pass


APPROACH, WAITING, GO, DONE = range(4)


@dataclass(slots=True)
class Crossing:
    """One pass of an NPC through an intersection along a virtual edge."""

    intersection: int
    edge: int
    entry_node: int
    s_entry_m: float
    s_exit_m: float
    stop: bool
    left_turn: bool
    state: int = APPROACH
    arrival_s: float = math.inf


@dataclass
class IntersectionState:
    """Arrival-order registry and reservations of one intersection."""

    waiting: dict[int, float] = field(default_factory=dict)  # vehicle id -> arrival time at its line
    reserved: dict[int, int] = field(default_factory=dict)  # vehicle id -> virtual edge
    entered: list[tuple[float, int]] = field(default_factory=list)  # (time, id) of every go, for tests
    arrivals: list[tuple[float, int]] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class CollisionPair:
    time_s: float
    a: int
    b: int


@dataclass
class EgoView:
    """What the traffic needs to know of the ego each frame."""

    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    length_m: float
    width_m: float
    edge: int | None
    station_m: float


def _box(x: float, y: float, h: float, length: float, width: float) -> np.ndarray:
    c, s = math.cos(h), math.sin(h)
    dx, dy = length / 2, width / 2
    return np.array([[x + c * dx - s * dy, y + s * dx + c * dy], [x - c * dx - s * dy, y - s * dx + c * dy],
                     [x - c * dx + s * dy, y - s * dx - c * dy], [x + c * dx + s * dy, y + s * dx - c * dy]])


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex polygons (4x2 vertex arrays)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.column_stack([-edges[:, 1], edges[:, 0]])
        pa, pb = a @ normals.T, b @ normals.T
        if np.any(pa.max(axis=0) < pb.min(axis=0)) or np.any(pb.max(axis=0) < pa.min(axis=0)):
            return False
    return True


class TrafficManager:
    """All NPCs of one env (see the module docstring)."""

    def __init__(self, graph: RoadGraph, index: RoadNetworkIndex, road: Road, default_speed_mps: float = 10.0,
                 ego_precedence_timeout_s: float = 8.0) -> None:
        self.graph = graph
        self.index = index
        self.road = road
        self.default_speed_mps = default_speed_mps
        self.ego_precedence_timeout_s = ego_precedence_timeout_s
        self.vehicles: list[TrafficVehicle] = []
        self.next_id = 1
        self.time_s = 0.0
        self.s = np.zeros(0)
        self.v = np.zeros(0)
        self.crossings: list[list[Crossing]] = []
        self.cursor: list[int] = []
        self.states = [IntersectionState() for _ in graph.intersections]
        self.blockades: dict[int, list[tuple[float, float]]] = {}  # edge -> [(from, to) stations]
        self.npc_collisions: list[CollisionPair] = []
        self.ego_waiting: tuple[int, float] | None = None  # (intersection, arrival time)
        self._ego_entry: int | None = None  # the stop node the ego waits or waited at
        # once the ego pulls away from its stop line it holds every movement it might take until clear
        self.ego_crossing: tuple[int, frozenset[int], float] | None = None  # (intersection, edges, since)
        self._conflicts = self._conflict_table()
        self._edge_speed = [self._speed_of_edge(e.index) for e in graph.edges]
        self._stop_inter = {n: i.index for i in reversed(graph.intersections) for n in i.stop_entries}
        self._dirty = True
        self.xy = np.zeros((0, 2))
        self.heading = np.zeros(0)

    # --- static tables ------------------------------------------------------------------------
    def _conflict_table(self) -> dict[int, set[int]]:
        """Virtual edge -> the edges whose movements it must not share the intersection with."""
        g = self.graph
        table: dict[int, set[int]] = {}
        for inter in g.intersections:
            for v in inter.virtual_edges:
                ev = g.edges[v]
                out = set(ev.crossing)
                out |= {w for w in inter.virtual_edges if w != v and g.edges[w].dst == ev.dst}
                table[v] = out
        for e in g.edges:
            if e.kind is EdgeKind.LANE and e.crossing:
                for v in e.crossing:
                    table.setdefault(v, set()).add(e.index)
                    table.setdefault(e.index, set()).add(v)
        return table

    def _speed_of_edge(self, edge: int) -> float:
        e = self.graph.edges[edge]
        return min(e.max_speed_mps or self.default_speed_mps, self.default_speed_mps * 1.5)

    # --- spawning -----------------------------------------------------------------------------
    def is_free(self, x_m: float, y_m: float, radius_m: float, ego: EgoView | None) -> bool:
        if len(self.vehicles):
            self._positions()
            if np.any(np.hypot(self.xy[:, 0] - x_m, self.xy[:, 1] - y_m) < radius_m):
                return False
        return not (ego is not None and math.hypot(ego.x_m - x_m, ego.y_m - y_m) < radius_m)

    def spawn(self, edges: Sequence[int], rng: np.random.Generator, station_m: float = 0.0,
              speed_mps: float | None = None, idm: IDMParams | None = None, ego: EgoView | None = None,
              clearance_m: float = 12.0) -> TrafficVehicle | None:
        """Add an NPC on the route ``edges`` at ``station_m``; ``None`` if the spot is occupied."""
        path = RoutePath(self.graph, edges)
        x, y, _ = path.pose_at(station_m)
        if not self.is_free(x, y, clearance_m, ego):
            return None
        params = idm or IDMParams.sample(rng, self.default_speed_mps)
        route = [self.index.lane_of_edge[e] for e in edges if e in self.index.lane_of_edge]
        veh = TrafficVehicle(self.road, self.next_id, path, route, params, length_m=float(rng.uniform(4.3, 5.0)),
                             width_m=float(rng.uniform(1.8, 2.0)))
        self.next_id += 1
        v0 = min(params.desired_speed_mps, self._edge_speed[edges[0]])
        speed = v0 * float(rng.uniform(0.6, 0.9)) if speed_mps is None else speed_mps
        self.vehicles.append(veh)
        self.s = np.append(self.s, station_m)
        self.v = np.append(self.v, speed)
        self.crossings.append(self._crossings_of(path, params))
        self.cursor.append(0)
        self._skip_passed(len(self.vehicles) - 1)
        self._dirty = True
        self.road.vehicles.append(veh)
        return veh

    def _crossings_of(self, path: RoutePath, idm: IDMParams) -> list[Crossing]:
        g = self.graph
        out = []
        for k, e in enumerate(path.edges):
            edge = g.edges[e]
            if edge.kind is not EdgeKind.VIRTUAL or edge.intersection is None:
                continue
            s0 = float(path.edge_start_m[k])
            out.append(Crossing(edge.intersection, e, edge.src, s0, s0 + edge.length_m,
                                stop=g.nodes[edge.src].is_stop, left_turn=edge.turn_angle_rad > TURN_THRESHOLD_RAD))
        return out

    def _skip_passed(self, i: int) -> None:
        cr = self.crossings[i]
        while self.cursor[i] < len(cr) and cr[self.cursor[i]].s_entry_m < self.s[i] - 1.0:
            cr[self.cursor[i]].state = DONE
            self.cursor[i] += 1

    def remove(self, indices: Iterable[int]) -> None:
        drop = set(indices)
        if not drop:
            return
        for i in drop:
            veh = self.vehicles[i]
            for st in self.states:
                st.waiting.pop(veh.vehicle_id, None)
                st.reserved.pop(veh.vehicle_id, None)
            if veh in self.road.vehicles:
                self.road.vehicles.remove(veh)
        keep = [i for i in range(len(self.vehicles)) if i not in drop]
        self.vehicles = [self.vehicles[i] for i in keep]
        self.crossings = [self.crossings[i] for i in keep]
        self.cursor = [self.cursor[i] for i in keep]
        self.s, self.v = self.s[keep], self.v[keep]
        self._dirty = True

    def stall(self, vehicle_id: int) -> bool:
        for veh in self.vehicles:
            if veh.vehicle_id == vehicle_id:
                veh.stalled = True
                self._dirty = True
                return True
        return False

    def add_blockade(self, edge: int, from_m: float, to_m: float) -> None:
        self.blockades.setdefault(edge, []).append((from_m, to_m))

    # --- positions ----------------------------------------------------------------------------
    def _rebuild_bank(self) -> None:
        pts, cum, head, lo, hi, off = [], [], [], [], [], []
        base, n = 0.0, 0
        for veh in self.vehicles:
            p = veh.path
            pts.append(p.points)
            cum.append(p.cum + base)
            h = np.append(p.seg_heading, p.seg_heading[-1])
            head.append(h)
            off.append(base)
            lo.append(n)
            hi.append(n + max(len(p.points) - 2, 0))
            n += len(p.points)
            base += p.length_m + 1000.0
        if self.vehicles:
            self._bank_pts, self._bank_cum, self._bank_head = np.vstack(pts), np.concatenate(cum), np.concatenate(head)
        self._off, self._lo, self._hi = np.array(off), np.array(lo), np.array(hi)
        self._len = np.array([veh.path.length_m for veh in self.vehicles])
        self._length = np.array([veh.LENGTH for veh in self.vehicles])
        self._width = np.array([veh.WIDTH for veh in self.vehicles])
        idms = [veh.idm for veh in self.vehicles]
        self._a = np.array([q.max_accel_mps2 for q in idms])
        self._b = np.array([q.comfort_decel_mps2 for q in idms])
        self._T = np.array([q.time_headway_s for q in idms])
        self._s0 = np.array([q.min_gap_m for q in idms])
        self._delta = np.array([q.delta for q in idms])
        self._a_l, self._b_l = self._a.tolist(), self._b.tolist()
        self._T_l, self._s0_l = self._T.tolist(), self._s0.tolist()
        self._root_l = (2.0 * np.sqrt(self._a * self._b)).tolist()
        self._reach2 = (self._width[:, None] + self._width[None, :]) / 2 + 0.3
        self._len2 = (self._length[:, None] + self._length[None, :]) / 2
        self._diag = np.hypot(self._length, self._width)
        self._diag2 = (self._diag[:, None] + self._diag[None, :]) / 2
        self._dirty = False

    def _positions(self) -> None:
        if self._dirty:
            self._rebuild_bank()
        if not self.vehicles:
            self.xy = np.zeros((0, 2))
            self.heading = np.zeros(0)
            return
        g = self._off + np.minimum(np.maximum(self.s, 0.0), self._len)
        idx = np.minimum(np.maximum(np.searchsorted(self._bank_cum, g, side="right") - 1, self._lo), self._hi)
        h = self._bank_head[idx]
        d = g - self._bank_cum[idx]
        self.xy = self._bank_pts[idx] + np.column_stack([np.cos(h), np.sin(h)]) * d[:, None]
        self.heading = h

    # --- one frame ----------------------------------------------------------------------------
    def step(self, dt_s: float, ego: EgoView | None) -> list[int]:
        """Advance all NPCs by ``dt_s``; returns the ids of NPCs the ego overlaps after the step."""
        self.time_s += dt_s
        n = len(self.vehicles)
        if n == 0:
            self._update_ego_registry(ego)
            return []
        if self._dirty or len(self.xy) != n:
            self._positions()
        self._update_ego_registry(ego)
        s, v = self.s, self.v
        half = self._length / 2
        gap, lead_v, lead_s = self._route_leaders(ego, half)
        # speed: the edge's limit, slower through turns, braking ahead of a slower edge
        v0 = np.empty(n)
        speed_cap_accel = np.full(n, math.inf)
        s_l, v_l, half_l = s.tolist(), v.tolist(), half.tolist()
        for i, veh in enumerate(self.vehicles):
            k0 = self._edge_k_list[i]
            path, idm = veh.path, veh.idm
            v0[i] = 0.0 if veh.stalled else min(idm.desired_speed_mps, self._cap(path.edges[k0], idm))
            if k0 + 1 < len(path.edges):
                nxt = self._cap(path.edges[k0 + 1], idm)
                d = path.edge_starts[k0 + 1] - s_l[i] - half_l[i]
                vi = v_l[i]
                if vi > nxt and d < 40.0:
                    speed_cap_accel[i] = (nxt * nxt - vi * vi) / (2.0 * max(d, 0.5))
        # intersection rules, in vehicle order (a go reserves lanes for the vehicles after it); only
        # vehicles with a crossing in reach or under way can change any rule state this frame
        stop_gap = np.full(n, 1e6)
        for i in self._rule_candidates(half):
            si = float(s[i])
            line = self._rules(i, self.vehicles[i], si, float(lead_s[i]), ego)
            if line is not None:
                stop_gap[i] = line - si - float(half[i])
        self._corridor(gap, lead_v, ego)
        self._integrate(gap, lead_v, v0, stop_gap, speed_cap_accel, dt_s)
        self._positions()
        done = np.nonzero(self.s >= self._len - 0.5)[0].tolist()
        ego_hits = self._collisions(ego)
        if done:
            self.remove(done)
            self._positions()
        return ego_hits

    def _integrate(self, gap: np.ndarray, lead_v: np.ndarray, v0: np.ndarray, stop_gap: np.ndarray,
                   speed_cap_accel: np.ndarray, dt_s: float) -> None:
        """IDM acceleration (free road, leader, stop line as a virtual standing leader), the caps and the
        ballistic update (no negative speeds), per NPC on Python floats.

        The same IEEE operations as the array form (only the power stays an array call, so its
        rounding is numpy's); for tens of NPCs a scalar loop is cheaper than ~25 array calls.
        """
        v = self.v.tolist()
        v0l = v0.tolist()
        ratio = [min(vi / max(v0i, 0.01), 10.0) for vi, v0i in zip(v, v0l, strict=True)]
        power = np.power(np.array(ratio), self._delta).tolist()
        s_new, v_out = [], []
        for vi, v0i, pw, gi, lvi, sgi, cap, si, a, b, t_h, s0, root in zip(
                v, v0l, power, gap.tolist(), lead_v.tolist(), stop_gap.tolist(), speed_cap_accel.tolist(),
                self.s.tolist(), self._a_l, self._b_l, self._T_l, self._s0_l, self._root_l, strict=True):
            free = -b * min(vi, 1.0) * 2.0 if v0i <= 0.01 else a * (1.0 - pw)
            s_star = s0 + max(0.0, vi * t_h + vi * (vi - lvi) / root)
            q = s_star / max(gi, 0.1)
            inter = a * (q * q)
            s_line = 0.5 + max(0.0, vi * 1.0 + vi * vi / root)
            if sgi < 1e5:
                ql = s_line / max(sgi, 0.05)
                line = a * (ql * ql)
            else:
                line = 0.0
            acc = free - inter - line
            acc = min(acc, max(cap, -MAX_DECEL_MPS2))
            # hold at a stop line once (almost) stopped there, so IDM's asymptote does not creep
            if sgi < 1.0 and vi < 0.5:
                acc = -vi / dt_s
            acc = max(acc, -MAX_DECEL_MPS2)
            vn = vi + acc * dt_s
            ds = vi * vi / (2.0 * max(-acc, 1e-9)) if vn < 0.0 else 0.5 * (vi + vn) * dt_s
            s_new.append(si + max(ds, 0.0))
            v_out.append(max(vn, 0.0))
        self.s = np.array(s_new)
        self.v = np.array(v_out)

    def _route_leaders(self, ego: EgoView | None, half: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(gap, leader speed, leader rear station) of every NPC from the edges it is about to drive.

        Candidates are the other NPCs and the ego on those edges, and blockades on them; the first
        strictly nearest wins. A scan over Python floats: with tens of NPCs this beats an
        all-pairs array formulation, whose per-call overhead dominates at these sizes.
        """
        s = self.s.tolist()
        v = self.v.tolist()
        lengths = self._length.tolist()
        halves = half.tolist()
        n = len(s)
        edge_k = [0] * n
        occ: dict[int, list[tuple[int, float, float, float]]] = {}
        for i, veh in enumerate(self.vehicles):
            path = veh.path
            k = bisect.bisect_right(path.edge_starts, s[i]) - 1 if len(path.edges) > 1 else 0
            k = max(k, 0)
            edge_k[i] = k
            occ.setdefault(path.edges[k], []).append((i, s[i] - path.edge_starts[k], v[i], lengths[i]))
        if ego is not None and ego.edge is not None:
            occ.setdefault(ego.edge, []).append((-1, ego.station_m, max(ego.speed_mps, 0.0), ego.length_m))
        self._edge_k_list = edge_k
        gap = [1e6] * n
        lead_v = [0.0] * n
        lead_s = [math.inf] * n
        blockades = self.blockades
        for i, veh in enumerate(self.vehicles):
            si, hi = s[i], halves[i]
            path = veh.path
            starts, edges = path.edge_starts, path.edges
            g, lv, ls = 1e6, 0.0, math.inf
            for k in range(edge_k[i], len(edges)):
                start = starts[k]
                if start - si > LOOKAHEAD_M:
                    break
                e = edges[k]
                for j, sj, vj, lj in occ.get(e, ()):
                    if j == i:
                        continue
                    st = start + sj
                    if st > si and st - si - hi - lj / 2 < g:
                        g, lv, ls = st - si - hi - lj / 2, vj, st - lj / 2
                if blockades:
                    for a, _b in blockades.get(e, ()):
                        st = start + a
                        if st > si - hi and st - si - hi < g:
                            g, lv, ls = st - si - hi, 0.0, st
            gap[i], lead_v[i], lead_s[i] = g, lv, ls
        return np.array(gap), np.array(lead_v), np.array(lead_s)

    def _rule_candidates(self, half: np.ndarray) -> list[int]:
        """NPCs whose crossing is under way or within the lookahead: the only ones :meth:`_rules` acts on."""
        out = []
        s, h = self.s.tolist(), half.tolist()
        for i, (cr_list, k) in enumerate(zip(self.crossings, self.cursor, strict=True)):
            if k < len(cr_list):
                cr = cr_list[k]
                if cr.state == GO or not cr.s_entry_m - s[i] - h[i] > LOOKAHEAD_M:
                    out.append(i)
        return out

    def _cap(self, edge: int, idm: IDMParams) -> float:
        e = self.graph.edges[edge]
        cap = self._edge_speed[edge]
        if e.kind is EdgeKind.VIRTUAL and abs(e.turn_angle_rad) > TURN_THRESHOLD_RAD:
            cap = min(cap, idm.turn_speed_mps)
        return cap

    def _occupants(self, edge_k: list[int], ego: EgoView | None) -> dict[int, list[tuple[int, float, float, float]]]:
        occ: dict[int, list[tuple[int, float, float, float]]] = {}
        for i, veh in enumerate(self.vehicles):
            k = edge_k[i]
            e = veh.path.edges[k]
            occ.setdefault(e, []).append((i, float(self.s[i]) - float(veh.path.edge_start_m[k]), float(self.v[i]),
                                          veh.LENGTH))
        if ego is not None and ego.edge is not None:
            occ.setdefault(ego.edge, []).append((-1, ego.station_m, max(ego.speed_mps, 0.0), ego.length_m))
        return occ

    def _corridor(self, gap: np.ndarray, lead_v: np.ndarray, ego: EgoView | None) -> None:
        """Leaders not on the route: the ego anywhere ahead, NPCs ahead heading the same way."""
        xy, h = self.xy, self.heading
        c, s = np.cos(h), np.sin(h)
        if ego is not None:  # per NPC on Python floats (a handful of NPCs: cheaper than array calls)
            ex, ey, elen, ewid = ego.x_m, ego.y_m, ego.length_m, ego.width_m
            for i, (x, y, ci, si, hi, wi, li) in enumerate(zip(xy[:, 0].tolist(), xy[:, 1].tolist(), c.tolist(),
                                                              s.tolist(), h.tolist(), self._width.tolist(),
                                                              self._length.tolist(), strict=True)):
                dx, dy = ex - x, ey - y
                lon = dx * ci + dy * si
                if not 0 < lon < 40.0:
                    continue
                lat = -dx * si + dy * ci
                rel = ego.yaw_rad - hi  # the ego's half extent across this NPC's heading
                across_e = 0.5 * (abs(math.sin(rel)) * elen + abs(math.cos(rel)) * ewid)
                if not abs(lat) < wi / 2 + across_e + 0.3:
                    continue
                # the straight box ahead points off a curving path (the end of a turn): the ego
                # only leads if it is also beside the NPC's own path ahead
                veh = self.vehicles[i]
                s_e, lat_path = veh.path.project(ex, ey, hint_m=float(self.s[i]) + lon)
                if s_e > float(self.s[i]) and abs(lat_path) >= wi / 2 + across_e + 0.3:
                    continue
                g = lon - li / 2 - elen / 2
                if g < gap[i]:
                    gap[i] = g
                    lead_v[i] = max(ego.speed_mps * math.cos(ego.yaw_rad - hi), 0.0)
        n = len(h)
        if n > 1:
            dx = xy[None, :, 0] - xy[:, None, 0]
            dy = xy[None, :, 1] - xy[:, None, 1]
            self._npc_pair_collisions(dx, dy)
            lon = dx * c[:, None] + dy * s[:, None]
            lat = -dx * s[:, None] + dy * c[:, None]
            same_way = c[:, None] * c[None, :] + s[:, None] * s[None, :] > _COS_40
            reach = self._reach2
            g = lon - self._len2
            hit = (lon > 0) & (lon < 40.0) & (np.abs(lat) < reach) & same_way
            g = np.where(hit, g, 1e6)
            j = np.argmin(g, axis=1)
            gj = g[np.arange(n), j]
            better = gj < gap
            gap[better] = gj[better]
            lead_v[better] = self.v[j[better]]

    # --- intersection rules -------------------------------------------------------------------
    def _update_ego_registry(self, ego: EgoView | None) -> None:
        """The ego joins the arrival order when it stands at a stop line, leaves it when it moves on."""
        g = self.graph
        near = None
        if ego is not None and ego.edge is not None:
            e = g.edges[ego.edge]
            if e.kind is EdgeKind.LANE and g.nodes[e.dst].is_stop:
                to_line = e.length_m - ego.station_m - ego.length_m / 2
                inter = self._stop_inter.get(e.dst)
                if inter is not None and -1.0 < to_line < 3.0 and abs(ego.speed_mps) < 0.3:
                    near = inter
        if near is None:
            if self.ego_waiting is not None:
                self.states[self.ego_waiting[0]].waiting.pop(EGO_ID, None)
                if ego is not None and ego.speed_mps >= 0.3 and self._ego_entry is not None:
                    self.ego_crossing = (self.ego_waiting[0], self._ego_moves(self.ego_waiting[0], self._ego_entry),
                                         self.time_s)
            self.ego_waiting = None
        elif self.ego_waiting is None or self.ego_waiting[0] != near:
            self.ego_waiting = (near, self.time_s)
            assert ego is not None and ego.edge is not None
            self._ego_entry = g.edges[ego.edge].dst
            self.states[near].waiting[EGO_ID] = self.time_s
            self.states[near].arrivals.append((self.time_s, EGO_ID))
        if self.ego_crossing is not None:
            inter, moves, since = self.ego_crossing
            on_it = ego is not None and ego.edge is not None and (
                ego.edge in moves or g.edges[ego.edge].dst == self._ego_entry)
            if not on_it or self.time_s - since > EGO_CROSSING_TIMEOUT_S:
                self.ego_crossing = None

    def _ego_moves(self, inter: int, entry: int) -> frozenset[int]:
        """The edges the ego may take from its stop line into the intersection."""
        g = self.graph
        return frozenset(e for e in g.out_edges[entry]
                         if g.edges[e].kind in (EdgeKind.VIRTUAL, EdgeKind.LANE)
                         and (g.edges[e].intersection == inter or g.edges[e].kind is EdgeKind.VIRTUAL))

    def _rules(self, i: int, veh: TrafficVehicle, si: float, lead_rear_m: float, ego: EgoView | None
               ) -> float | None:
        """Run NPC ``i``'s crossing state machine; returns the path station it must stop at, if any."""
        cr_list = self.crossings[i]
        k = self.cursor[i]
        if k >= len(cr_list):
            return None
        cr = cr_list[k]
        st = self.states[cr.intersection]
        vid = veh.vehicle_id
        half = veh.LENGTH / 2
        if cr.state == GO:
            if si - half > cr.s_exit_m:
                st.reserved.pop(vid, None)
                cr.state = DONE
                self.cursor[i] += 1
            return None
        to_line = cr.s_entry_m - si - half
        if to_line > LOOKAHEAD_M:
            return None
        v = float(self.v[i])
        if cr.stop:
            if cr.state == APPROACH and v < 0.1 and to_line < 1.0:
                cr.state = WAITING
                cr.arrival_s = self.time_s
                st.waiting[vid] = self.time_s
                st.arrivals.append((self.time_s, vid))
            if cr.state == WAITING and self.time_s - cr.arrival_s >= veh.idm.stop_wait_s and \
                    self._may_go(i, veh, cr, lead_rear_m, ego):
                self._go(vid, cr, st)
                return None
            return cr.s_entry_m
        # priority entry: decide once within braking reach, keep deciding while held at the line
        reach = v * v / (2.0 * veh.idm.comfort_decel_mps2) + 6.0
        if to_line > reach:
            return None
        if self._may_go(i, veh, cr, lead_rear_m, ego):
            self._go(vid, cr, st)
            return None
        return cr.s_entry_m

    def _go(self, vid: int, cr: Crossing, st: IntersectionState) -> None:
        cr.state = GO
        st.waiting.pop(vid, None)
        st.reserved[vid] = cr.edge
        st.entered.append((self.time_s, vid))

    def _may_go(self, i: int, veh: TrafficVehicle, cr: Crossing, lead_rear_m: float,  # noqa: C901
                ego: EgoView | None) -> bool:
        g = self.graph
        st = self.states[cr.intersection]
        inter = g.intersections[cr.intersection]
        conflicts = self._conflicts.get(cr.edge, set())
        vid = veh.vehicle_id
        # room behind the exit
        if lead_rear_m < cr.s_exit_m + veh.LENGTH + 1.0:
            return False
        # conflicting movements reserved by others, or the ego on one
        for other, e in st.reserved.items():
            if other != vid and (e in conflicts or e == cr.edge):
                return False
        if ego is not None and ego.edge is not None and (ego.edge in conflicts or
                                                         (ego.edge == cr.edge and ego.station_m < 3.0)):
            return False
        if self.ego_crossing is not None and self.ego_crossing[0] == cr.intersection:
            held = self.ego_crossing[1]
            if cr.edge in held or any(m in conflicts for m in held):
                return False  # the ego has pulled away from its stop line into one of these
        # first come, first served among the vehicles standing at stop lines
        if cr.stop:
            mine = st.waiting.get(vid, math.inf)
            for other, t in st.waiting.items():
                if other == vid:
                    continue
                if other == EGO_ID and self.time_s - t > self.ego_precedence_timeout_s:
                    continue
                if (t, other) < (mine, vid):
                    return False
            if inter.is_all_way_stop:
                return True
        # gap acceptance against traffic with priority over this movement
        gap_s = veh.idm.gap_acceptance_s
        for j, other in enumerate(self.vehicles):
            if j == i:
                continue
            kj = self.cursor[j]
            if kj >= len(self.crossings[j]):
                continue
            oc = self.crossings[j][kj]
            if oc.intersection != cr.intersection or oc.state == GO or oc.edge not in conflicts:
                continue
            if not self._has_priority(cr, oc):
                continue
            d = oc.s_entry_m - float(self.s[j]) - other.LENGTH / 2
            if d < 60.0 and d / max(float(self.v[j]), 0.5) < gap_s:
                return False
        if ego is not None and ego.edge is not None and not self._ego_gap_ok(cr, conflicts, ego, gap_s):
            return False
        return True

    @staticmethod
    def _has_priority(me: Crossing, other: Crossing) -> bool:
        if me.stop and not other.stop:
            return True
        return not me.stop and not other.stop and me.left_turn and not other.left_turn

    def _ego_gap_ok(self, cr: Crossing, conflicts: set[int], ego: EgoView, gap_s: float) -> bool:
        """The ego approaching an entry with priority from which a conflicting movement starts."""
        g = self.graph
        assert ego.edge is not None
        e = g.edges[ego.edge]
        if e.kind is not EdgeKind.LANE or g.nodes[e.dst].is_stop:
            return True
        if not any(g.edges[c].src == e.dst for c in conflicts):
            return True
        if not cr.stop and not cr.left_turn:
            return True
        d = e.length_m - ego.station_m - ego.length_m / 2
        return not (d < 60.0 and d / max(ego.speed_mps, 0.5) < gap_s)

    # --- collisions ---------------------------------------------------------------------------
    def _collisions(self, ego: EgoView | None) -> list[int]:
        n = len(self.vehicles)
        xy, h = self.xy, self.heading
        diag = self._diag
        hits: list[int] = []
        n = len(h)
        if ego is not None and n:
            d = np.hypot(xy[:, 0] - ego.x_m, xy[:, 1] - ego.y_m)
            near = np.nonzero(d < (diag + math.hypot(ego.length_m, ego.width_m)) / 2)[0]
            if len(near):
                eb = _box(ego.x_m, ego.y_m, ego.yaw_rad, ego.length_m, ego.width_m)
                for i in near.tolist():
                    if boxes_overlap(eb, _box(xy[i, 0], xy[i, 1], h[i], self._length[i], self._width[i])):
                        hits.append(self.vehicles[i].vehicle_id)
        return hits

    def _npc_pair_collisions(self, dx: np.ndarray, dy: np.ndarray) -> None:
        """Overlapping NPC pairs (from the frame's pairwise offsets), recorded for the tests and the info dict."""
        near = dx * dx + dy * dy < self._diag2 * self._diag2
        if np.count_nonzero(near) <= len(near):  # only the diagonal (each NPC with itself)
            return
        close = np.nonzero(np.triu(near, 1))
        if not len(close[0]):
            return
        xy, h = self.xy, self.heading
        for a, b in zip(close[0].tolist(), close[1].tolist(), strict=True):
            if boxes_overlap(_box(xy[a, 0], xy[a, 1], h[a], self._length[a], self._width[a]),
                             _box(xy[b, 0], xy[b, 1], h[b], self._length[b], self._width[b])):
                pair = CollisionPair(self.time_s, self.vehicles[a].vehicle_id, self.vehicles[b].vehicle_id)
                if not any(p.a == pair.a and p.b == pair.b for p in self.npc_collisions[-20:]):
                    self.npc_collisions.append(pair)

    # --- views --------------------------------------------------------------------------------
    def sync(self) -> None:
        """Copy the array state into the highway-env vehicle objects (for rendering and snapshots)."""
        self._positions()
        for i, veh in enumerate(self.vehicles):
            veh.position = self.xy[i].copy()
            veh.heading = float(self.heading[i])
            veh.speed = float(self.v[i])
            k = bisect.bisect_right(veh.path.edge_starts, float(self.s[i])) - 1
            e = veh.path.edges[max(k, 0)]
            lane = self.index.lane_of_edge.get(e)
            if lane is not None:
                veh.lane_index = lane
                veh.lane = self.index.lanes[e]

    def edge_of(self, i: int) -> int:
        veh = self.vehicles[i]
        k = bisect.bisect_right(veh.path.edge_starts, float(self.s[i])) - 1
        return veh.path.edges[max(k, 0)]
