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

The per-NPC loops of steps 1 and 3 are compiled (:mod:`envs.traffic_kernels`, the same floats as
their Python forms); the rules of step 2 stay in Python.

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
from envs import traffic_kernels
from envs.road_builder import LaneIndex, RoadNetworkIndex, RoutePath

EGO_ID = 0
EGO_CROSSING_TIMEOUT_S = 20.0  # an ego that stands inside the intersection longer releases its hold
MAX_DECEL_MPS2 = 9.0  # physical braking limit
LOOKAHEAD_M = 80.0
TURN_THRESHOLD_RAD = math.radians(30.0)
_COS_40 = math.cos(math.radians(40.0))
_BEND_REACH_M = 25.0  # an ego this close, off an NPC's straight box ahead, is looked for on its curving path
_BESIDE_MARGIN_M = 1e-6  # far above the rounding of a projection on map coordinates (~1e-12 m)


def _read_only(values: list[float]) -> np.ndarray:
    """A read-only float array of ``values`` (the traffic keeps its state as Python lists)."""
    arr = np.array(values, dtype=np.float64)
    arr.flags.writeable = False
    return arr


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
        self.diag_m = float(np.hypot(length_m, width_m))  # the footprint's diagonal (contact tests)
        # the manager's pose-lookup table for this vehicle: (station offset, shifted vertex stations, ...)
        self.bank_entry: tuple[float, list[float], int, float, tuple[list[float], ...]] | None = None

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


@dataclass(slots=True)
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


def _corners(x: float, y: float, h: float, length: float, width: float) -> list[tuple[float, float]]:
    """:func:`_box`'s corners (the same floats) as Python tuples."""
    c, s = math.cos(h), math.sin(h)
    dx, dy = length / 2, width / 2
    return [(x + c * dx - s * dy, y + s * dx + c * dy), (x - c * dx - s * dy, y - s * dx + c * dy),
            (x - c * dx + s * dy, y - s * dx - c * dy), (x + c * dx + s * dy, y + s * dx - c * dy)]


def corners_overlap(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> bool:
    """:func:`boxes_overlap` of two corner lists, with its decision.

    The separating-axis test on Python floats, deciding only where the result is beyond doubt:
    numpy's products of the corners with the edge normals can differ from these in the last bits
    (a matrix product may fuse a multiply-add), by far less than ``tol``; any axis whose gap or
    overlap is within ``tol`` goes to :func:`boxes_overlap` itself, so the answer is always its answer.
    """
    scale = 1.0
    for px, py in a + b:
        m = abs(px) + abs(py)
        scale = m if m > scale else scale
    tol = 1e-9 * scale * scale
    doubt = False
    for poly in (a, b):
        for k in range(4):
            x0, y0 = poly[k]
            x1, y1 = poly[(k + 1) % 4]
            nx, ny = -(y1 - y0), x1 - x0
            pa = [px * nx + py * ny for px, py in a]
            pb = [px * nx + py * ny for px, py in b]
            gap = max(min(pb) - max(pa), min(pa) - max(pb))
            if gap > tol:
                return False
            if gap >= -tol:
                doubt = True
    if doubt:
        return boxes_overlap(np.array(a), np.array(b))
    return True


_NO_BLOCKADES = np.zeros((0, 2))
_NO_EGO = np.array((-1.0, 0.0, 0.0, 0.0))
_NO_EGO_END = np.array((0.0, 0.0, -1.0))


@dataclass(frozen=True)
class _KernelBank:
    """The per-NPC constants of :mod:`envs.traffic_kernels`, rebuilt with the bank (a spawn, a removal, a stall).

    ``npc_f``/``npc_i``: one row per NPC (columns ``traffic_kernels.LENGTH``... and ``ROUTE_LO``...).
    The per-NPC lists of varying length are laid end to end, NPC ``i``'s columns from its ``*_LO`` to
    its ``*_HI``: ``route_f`` (edge start, desired speed, speed cap) with ``route_e`` (edge) for each
    route edge, ``table`` (bank station, x, y, heading, cos, sin) for each path vertex.
    """

    npc_f: np.ndarray
    npc_i: np.ndarray
    route_f: np.ndarray
    route_e: np.ndarray
    table: np.ndarray

    @staticmethod
    def build(tm: TrafficManager) -> _KernelBank:
        n = len(tm.vehicles)
        k = traffic_kernels
        npc_f = np.zeros((n, 12))
        npc_i = np.zeros((n, 5), dtype=np.int64)
        route: list[tuple[float, float, float]] = []
        route_e: list[int] = []
        rows: list[list[float]] = [[], [], [], [], [], []]
        for i, (entry, starts, edges, v0s, caps) in enumerate(zip(tm._bank, tm._starts_l, tm._edges_l, tm._v0_l,
                                                                 tm._caps, strict=True)):
            off, cum_b, last, length, table = entry
            if not len(starts) == len(edges) == len(v0s) == len(caps) or any(len(t) != len(cum_b) for t in table):
                raise ValueError(f"NPC {tm.vehicles[i].vehicle_id}: route or pose tables of different lengths")
            npc_f[i] = (tm._length_l[i], tm._half_l[i], tm._width_l[i], tm._diag_l[i], off, length, tm._delta_l[i],
                        tm._a_l[i], tm._b_l[i], tm._T_l[i], tm._s0_l[i], tm._root_l[i])
            npc_i[i, k.ROUTE_LO], npc_i[i, k.POSE_LO], npc_i[i, k.POSE_LAST] = len(route_e), len(rows[0]), last
            route.extend(zip(starts, v0s, caps, strict=True))
            route_e.extend(edges)
            for col, values in zip(rows, (cum_b, *table), strict=True):
                col.extend(values)
            npc_i[i, k.ROUTE_HI], npc_i[i, k.POSE_HI] = len(route_e), len(rows[0])
        return _KernelBank(npc_f, npc_i, np.array(route, dtype=np.float64).reshape(-1, 3).T.copy(),
                           np.array(route_e, dtype=np.int64), np.array(rows, dtype=np.float64))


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
        self.hit_states: dict[int, tuple[float, float, float]] = {}  # ego contacts of the last step: speed, x, y
        # stations and speeds: Python lists (the frame reads and writes them as lists); ``s`` and ``v``
        # are read-only numpy views of them, built when asked for
        self._s_list: list[float] = []
        self._v_list: list[float] = []
        self._s_arr: np.ndarray | None = None
        self._v_arr: np.ndarray | None = None
        self._s_version = 0  # bumped whenever the stations change (the poses are a function of them)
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
        # per-NPC pose of the current frame as Python floats (see ``_positions``); ``xy`` and
        # ``heading`` are numpy views of them, built when someone asks
        self._x: list[float] = []
        self._y: list[float] = []
        self._h: list[float] = []
        self._cos: list[float] = []
        self._sin: list[float] = []
        self._xy_arr: np.ndarray | None = None
        self._heading_arr: np.ndarray | None = None
        self._s_l: list[float] = []
        self._v_l: list[float] = []
        self._caps: list[list[float]] = []
        self._pose_of = -1  # the station version the pose lists were computed from
        self._frame: tuple[np.ndarray, tuple[list[float], ...]] | None = None  # see ``_frame_arrays``

    @property
    def s(self) -> np.ndarray:
        """(n,) NPC stations along their routes (read-only; assign a new array to change them)."""
        if self._s_arr is None:
            self._s_arr = _read_only(self._s_list)
        return self._s_arr

    @s.setter
    def s(self, value: np.ndarray | Sequence[float]) -> None:
        self._s_list = np.asarray(value, dtype=np.float64).tolist()
        self._s_arr = None
        self._s_version += 1

    @property
    def v(self) -> np.ndarray:
        """(n,) NPC speeds (read-only; assign a new array to change them)."""
        if self._v_arr is None:
            self._v_arr = _read_only(self._v_list)
        return self._v_arr

    @v.setter
    def v(self, value: np.ndarray | Sequence[float]) -> None:
        self._v_list = np.asarray(value, dtype=np.float64).tolist()
        self._v_arr = None

    def _set_state(self, s: list[float], v: list[float]) -> None:
        """New station and speed lists (Python floats), as the frame computed them."""
        self._s_list, self._v_list = s, v
        self._s_arr = self._v_arr = None
        self._s_version += 1

    @property
    def xy(self) -> np.ndarray:
        """(n, 2) NPC centre positions of the current frame."""
        if self._xy_arr is None:
            self._xy_arr = np.array([self._x, self._y], dtype=np.float64).T
        return self._xy_arr

    @property
    def heading(self) -> np.ndarray:
        """(n,) NPC headings of the current frame."""
        if self._heading_arr is None:
            self._heading_arr = np.array(self._h, dtype=np.float64)
        return self._heading_arr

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
        path = self.index.route_path(self.graph, edges)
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
        # what ``np.append`` stored: the values as float64
        self._set_state([*self._s_list, float(np.float64(station_m))], [*self._v_list, float(np.float64(speed))])
        self.crossings.append(self._crossings_of(path, params))
        self._caps.append([self._cap(e, params) for e in path.edges])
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
        while self.cursor[i] < len(cr) and cr[self.cursor[i]].s_entry_m < self._s_list[i] - 1.0:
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
        self._caps = [self._caps[i] for i in keep]
        self.cursor = [self.cursor[i] for i in keep]
        self._set_state([self._s_list[i] for i in keep], [self._v_list[i] for i in keep])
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
        """Per-NPC constants as Python lists, after a spawn, a removal or a stall.

        Stations are laid end to end on one axis (each path starting 1 km after the previous one
        ends), as the array form of the pose lookup did, so that a pose is computed from the same
        floats: ``offset + station`` against the shifted vertex stations.
        """
        self._bank: list[tuple[float, list[float], int, float, tuple[list[float], ...]]] = []
        base = 0.0
        for veh in self.vehicles:
            p = veh.path
            entry = veh.bank_entry
            if entry is None or entry[0] != base:  # new, or shifted along by a removal before it
                entry = veh.bank_entry = (base, [c + base for c in p.cum_list], max(len(p.points) - 2, 0),
                                          p.length_m, p.pose_table())
            self._bank.append(entry)
            base += p.length_m + 1000.0
        self._length = np.array([veh.LENGTH for veh in self.vehicles])
        self._width = np.array([veh.WIDTH for veh in self.vehicles])
        self._length_l: list[float] = self._length.tolist()
        self._width_l: list[float] = self._width.tolist()
        self._half_l: list[float] = [w / 2 for w in self._length_l]
        self._diag_l: list[float] = [veh.diag_m for veh in self.vehicles]
        idms = [veh.idm for veh in self.vehicles]
        self._a_l = [q.max_accel_mps2 for q in idms]
        self._b_l = [q.comfort_decel_mps2 for q in idms]
        self._T_l = [q.time_headway_s for q in idms]
        self._s0_l = [q.min_gap_m for q in idms]
        self._delta_l = [q.delta for q in idms]
        self._root_l = [2.0 * math.sqrt(a * b) for a, b in zip(self._a_l, self._b_l, strict=True)]
        # per NPC: its route's edge starts and edges, and the desired speed on every route edge
        # (``min(desired, cap)``, 0 when stalled: the caps are fixed at spawn, a stall rebuilds this)
        self._starts_l: list[list[float]] = [veh.path.edge_starts for veh in self.vehicles]
        self._edges_l: list[list[int]] = [veh.path.edges for veh in self.vehicles]
        self._v0_l: list[list[float]] = [
            [0.0] * len(caps) if veh.stalled else [min(veh.idm.desired_speed_mps, c) for c in caps]
            for veh, caps in zip(self.vehicles, self._caps, strict=True)]
        # two NPCs further apart than this along x can neither touch nor lead one another: the
        # corridor reaches 40 m ahead and a width across, a contact needs the half diagonals
        self._pair_reach_m = max(40.0 + max(self._width_l, default=0.0) + 1.3, max(self._diag_l, default=0.0) + 1.0)
        self._kernel_bank = _KernelBank.build(self)
        self._dirty = False

    def _positions(self) -> None:
        """Each NPC's pose from its station: the path vertex before it, plus the rest along its heading."""
        if self._dirty:
            self._rebuild_bank()
        xs, ys, hs, cs, sns = [], [], [], [], []
        for (off, cum_b, hi, length, (px, py, ph, pc, ps)), si in zip(self._bank, self._s_list, strict=True):
            g = off + min(max(si, 0.0), length)
            k = min(max(bisect.bisect_right(cum_b, g) - 1, 0), hi)
            d = g - cum_b[k]
            xs.append(px[k] + pc[k] * d)
            ys.append(py[k] + ps[k] * d)
            hs.append(ph[k])
            cs.append(pc[k])
            sns.append(ps[k])
        self._x, self._y, self._h, self._cos, self._sin = xs, ys, hs, cs, sns
        self._xy_arr = self._heading_arr = None
        self._pose_of = self._s_version

    def _ensure_positions(self) -> None:
        """:meth:`_positions` unless the poses are those of the current stations already (the frame's IDM
        pass sets them with the new stations; the pose is a function of the station and the bank)."""
        if self._dirty or self._pose_of != self._s_version or len(self._x) != len(self.vehicles):
            self._positions()

    # --- one frame ----------------------------------------------------------------------------
    def step(self, dt_s: float, ego: EgoView | None) -> list[int]:
        """Advance all NPCs by ``dt_s``; returns the ids of NPCs the ego overlaps after the step.

        The per-NPC loops run compiled (:mod:`envs.traffic_kernels`): the route leaders, then the
        intersection rules and the ego-lead path checks in Python, then the pair sweep, the IDM update
        and the frame's end tests in one kernel call. Python reads the kernels' rows as lists
        (``tolist`` once per kernel): with up to a few tens of NPCs a numpy call costs more than the
        arithmetic it does.
        """
        self.time_s += dt_s
        n = len(self.vehicles)
        if n == 0:
            self._update_ego_registry(ego)
            return []
        if self._dirty or len(self._x) != n:
            self._positions()
        self._update_ego_registry(ego)
        s_l, v_l = self._s_list, self._v_list  # replaced, never changed in place, at the end of the frame
        self._s_l, self._v_l = s_l, v_l
        b = self._kernel_bank
        sv, pose = self._frame_arrays()
        route = traffic_kernels.route_leaders(sv, b.npc_f, b.npc_i, b.route_f, b.route_e, self._ego_row(ego),
                                              self._blockade_rows(), LOOKAHEAD_M)
        gap, lead_v, lead_s = route[:3].tolist()
        stop_gap = self._rule_stops(s_l, v_l, lead_s, ego)
        if ego is not None:
            self._ego_leads(gap, lead_v, ego, pose, route[0])
        ego_end = _NO_EGO_END if ego is None else np.array((ego.x_m, ego.y_m, math.hypot(ego.length_m, ego.width_m)))
        new, contacts, near, done_a = traffic_kernels.frame_update(
            sv, pose, np.array((gap, lead_v, stop_gap)), route, b.npc_f, b.npc_i, b.table, self._pair_reach_m,
            _COS_40, dt_s, MAX_DECEL_MPS2, ego_end)
        if len(contacts):  # the box test on the poses the sweep saw (the frame's start)
            self._record_contacts(sorted((a, c) for a, c in contacts.tolist()))
        s_new, v_new, self._x, self._y, self._cos, self._sin, self._h = new.tolist()
        self._xy_arr = self._heading_arr = None
        self._set_state(s_new, v_new)
        self._pose_of = self._s_version  # the update set the poses at these stations
        # the next frame starts from these rows, while the lists are the ones made from them
        self._frame = (new, (self._s_list, self._v_list, self._x, self._y, self._cos, self._sin, self._h))
        done = done_a.tolist()
        ego_hits = self._collisions(ego, near.tolist()) if ego is not None and len(near) else []
        # what the env records of a contact, taken before an NPC that ends its route this frame is removed
        index = {self.vehicles[i].vehicle_id: i for i in range(n)} if ego_hits else {}
        self.hit_states = {vid: (v_new[index[vid]], self._x[index[vid]], self._y[index[vid]]) for vid in ego_hits}
        if done:
            self.remove(done)
            self._positions()
        return ego_hits

    def _frame_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(stations and speeds, poses: x, y, cos, sin, heading) as rows for the kernels: the last frame's
        update rows while the lists are still the ones made from them (lists are replaced, never changed
        in place), else built from the lists."""
        fr = self._frame
        if fr is not None:
            rows, (s_l, v_l, x, y, c, sn, h) = fr
            if s_l is self._s_list and v_l is self._v_list and x is self._x and y is self._y and c is self._cos \
                    and sn is self._sin and h is self._h:
                return rows[0:2], rows[2:7]
        return np.array((self._s_list, self._v_list)), np.array((self._x, self._y, self._cos, self._sin, self._h))

    @staticmethod
    def _ego_row(ego: EgoView | None) -> np.ndarray:
        """(edge, station, speed, length) of the ego for :func:`traffic_kernels.route_leaders`; edge -1: on no edge."""
        if ego is None or ego.edge is None:
            return _NO_EGO
        return np.array((float(ego.edge), float(ego.station_m), float(ego.speed_mps), float(ego.length_m)))

    def _blockade_rows(self) -> np.ndarray:
        """(edge, start station) of every blockade, edge by edge in the dict's order, spans in theirs."""
        if not self.blockades:
            return _NO_BLOCKADES
        return np.array([(float(e), float(a)) for e, spans in self.blockades.items() for a, _b in spans])

    def _rule_stops(self, s_l: list[float], v_l: list[float], lead_s: list[float], ego: EgoView | None
                    ) -> list[float]:
        """Each NPC's distance to the stop line its intersection rules hold it at (1e6 where none)."""
        # in vehicle order (a go reserves lanes for the vehicles after it); only vehicles with a crossing in
        # reach or under way can change any rule state this frame, and a vehicle's rules change only its own
        # crossing and cursor, which are all the tests below read
        n = len(s_l)
        half_l = self._half_l
        stop_gap = [1e6] * n
        crossings, cursor, vehicles = self.crossings, self.cursor, self.vehicles
        lookahead = LOOKAHEAD_M
        time_s, comfort_l = self.time_s, self._b_l
        for i in range(n):
            k = cursor[i]
            cr_list = crossings[i]
            if k >= len(cr_list):
                continue
            cr = cr_list[k]
            si = s_l[i]
            # the frames in which ``_rules`` changes nothing are decided here, as it decides them (most
            # frames of most vehicles: on the way to a line, standing out the wait, inside the box)
            if cr.state == GO:
                if si - half_l[i] > cr.s_exit_m:
                    self._rules(i, vehicles[i], si, lead_s[i], ego)  # leaves the intersection: no stop line
                continue
            to_line = cr.s_entry_m - si - half_l[i]
            if to_line > lookahead:
                continue
            vi = v_l[i]
            if cr.stop:
                if (cr.state == APPROACH and not (vi < 0.1 and to_line < 1.0)) or (
                        cr.state == WAITING and not time_s - cr.arrival_s >= vehicles[i].idm.stop_wait_s):
                    stop_gap[i] = cr.s_entry_m - si - half_l[i]
                    continue
            elif to_line > vi * vi / (2.0 * comfort_l[i]) + 6.0:
                continue  # a priority entry beyond braking reach: not decided yet
            line = self._rules(i, vehicles[i], si, lead_s[i], ego)
            if line is not None:
                stop_gap[i] = line - si - half_l[i]
        return stop_gap

    def _cap(self, edge: int, idm: IDMParams) -> float:
        e = self.graph.edges[edge]
        cap = self._edge_speed[edge]
        if e.kind is EdgeKind.VIRTUAL and abs(e.turn_angle_rad) > TURN_THRESHOLD_RAD:
            cap = min(cap, idm.turn_speed_mps)
        return cap

    def _ego_leads(self, gap: list[float], lead_v: list[float], ego: EgoView, pose: np.ndarray | None = None,
                   route_gap: np.ndarray | None = None) -> None:
        """The ego in the box 40 m ahead of an NPC (and beside its path) leads it, if nearer than its leader.

        The box tests run compiled (:func:`envs.traffic_kernels.ego_lead_cases`) against ``route_gap``, the
        gaps before this check, which it alone changes (``gap`` by default); the NPCs they leave are decided
        here on their paths. ``pose`` (x, y, cos, sin, heading rows) defaults to the current poses.
        """
        if pose is None:
            pose = np.array((self._x, self._y, self._cos, self._sin, self._h))
        if route_gap is None:
            route_gap = np.array(gap, dtype=np.float64)
        ex, ey, elen, eyaw = ego.x_m, ego.y_m, ego.length_m, ego.yaw_rad
        flagged, cases = traffic_kernels.ego_lead_cases(pose, self._kernel_bank.npc_f,
                                                        np.array((ex, ey, eyaw, elen, ego.width_m)), route_gap,
                                                        _BEND_REACH_M)
        if not len(flagged):
            return
        s_l = self._s_l
        hs, widths, lengths = self._h, self._width_l, self._length_l
        for i in flagged.tolist():
            code, lon, lat, across_e = cases[:, i].tolist()
            hi, wi, li = hs[i], widths[i], lengths[i]
            path = self.vehicles[i].path
            if code == traffic_kernels.EGO_ROUND_BEND:
                # off the straight box ahead, but the NPC's path may curve to it (an ego standing across
                # the lane round a bend): a leader where its own path ahead passes the ego
                hint = s_l[i] + math.hypot(lon, lat)
                reach = wi / 2 + across_e + 0.3
                # most egos near an NPC are well off its path (a crossing road): that is certain without
                # the projection, which is then no lead either (``surely_off``)
                if path.surely_off(ex, ey, hint, s_l[i], reach):
                    continue
                s_e, lat_path = path.project(ex, ey, hint_m=hint)
                g = s_e - s_l[i] - li / 2 - elen / 2
                if s_e > s_l[i] and abs(lat_path) < reach and g < gap[i]:
                    gap[i] = g
                    lead_v[i] = max(ego.speed_mps * math.cos(eyaw - hi), 0.0)
                continue
            # in the straight box ahead and nearer than the leader; the box may point off a curving path
            # (the end of a turn): the ego only leads if it is also beside the NPC's own path ahead. The
            # projection's lateral offset is the perpendicular one to its nearest segment, never more than
            # the distance to any segment of its window: where one of them (the one at the hint) is nearer
            # than the bound (by far more than any rounding), the check cannot skip and the projection is
            # not needed
            g = lon - li / 2 - elen / 2
            beside = wi / 2 + across_e + 0.3
            hint = s_l[i] + lon
            if not math.sqrt(path.distance_sq_at(ex, ey, hint)) < beside - _BESIDE_MARGIN_M:
                s_e, lat_path = path.project(ex, ey, hint_m=hint)
                if s_e > s_l[i] and abs(lat_path) >= beside:
                    continue
            gap[i] = g
            lead_v[i] = max(ego.speed_mps * math.cos(eyaw - hi), 0.0)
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
        v = self._v_l[i]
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
            d = oc.s_entry_m - self._s_l[j] - other.LENGTH / 2
            if d < 60.0 and d / max(self._v_l[j], 0.5) < gap_s:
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
    def _collisions(self, ego: EgoView, near: list[int]) -> list[int]:
        """Ids of the NPCs whose box overlaps the ego's, of those whose circumcircle meets the ego's
        (``near``, from :func:`traffic_kernels.frame_update`): the box test decides."""
        hits: list[int] = []
        eb = _corners(ego.x_m, ego.y_m, ego.yaw_rad, ego.length_m, ego.width_m)
        for i in near:
            if corners_overlap(eb, _corners(self._x[i], self._y[i], self._h[i], self._length_l[i], self._width_l[i])):
                hits.append(self.vehicles[i].vehicle_id)
        return hits
    def _record_contacts(self, pairs: list[tuple[int, int]]) -> None:
        """Overlapping NPC pairs among ``pairs`` (index pairs whose circumcircles meet, in order),
        recorded for the tests and the info dict."""
        xs, ys, hs, lengths, widths = self._x, self._y, self._h, self._length_l, self._width_l
        for a, b in pairs:
            if corners_overlap(_corners(xs[a], ys[a], hs[a], lengths[a], widths[a]),
                               _corners(xs[b], ys[b], hs[b], lengths[b], widths[b])):
                pair = CollisionPair(self.time_s, self.vehicles[a].vehicle_id, self.vehicles[b].vehicle_id)
                if not any(p.a == pair.a and p.b == pair.b for p in self.npc_collisions[-20:]):
                    self.npc_collisions.append(pair)

    # --- views --------------------------------------------------------------------------------
    def sync(self) -> None:
        """Copy the array state into the highway-env vehicle objects (for rendering and snapshots)."""
        self._ensure_positions()
        for i, (veh, x, y, h, v) in enumerate(zip(self.vehicles, self._x, self._y, self._h, self._v_list,
                                                  strict=True)):
            veh.position = np.array([x, y])
            veh.heading = h
            veh.speed = v
            k = bisect.bisect_right(veh.path.edge_starts, self._s_list[i]) - 1
            e = veh.path.edges[max(k, 0)]
            lane = self.index.lane_of_edge.get(e)
            if lane is not None:
                veh.lane_index = lane
                veh.lane = self.index.lanes[e]

    def edge_of(self, i: int) -> int:
        veh = self.vehicles[i]
        k = bisect.bisect_right(veh.path.edge_starts, self._s_list[i]) - 1
        return veh.path.edges[max(k, 0)]
