"""Per-cycle cost of the whole AnnieWAY planner cycle on the NQE map with 20 traffic participants.

One cycle is ``AnnieWayPlanner.step``: world model update (route tracking, objects in route
coordinates), ``EvProcess`` dispatch through the state machine (including the trajectory the
states emit), and the low-level collision check. The ego drives NQE area C's mission in closed
loop (``KinematicBicycle`` + ``TrajectoryController`` at the planner's 10 Hz); 20 vehicles move at
constant speed along the map's lanes around it: a third ahead on the ego's route, a third on
lanes heading against the ego (oncoming), a third on intersection connectors near it. A vehicle
that falls more than ``RESPAWN_M`` behind or away is placed anew near the ego, all from one seed,
so every run of one configuration sees the same scenes.

Only ``planner.step`` is timed (``time.perf_counter``, or the CPU clock, see below). The headline
run has no instrumentation; the same closed loop is then replayed with small timing wrappers
around the three stages (scene building, state machine dispatch with the trajectory generation
and the moving traffic check inside it, collision check with its lane searches inside it) for
the breakdown. The headline run also says in which leaf states the slowest 1 % of the cycles
were, and each leaf state's median cycle. Peers in the same run: the same cycle with the
low-level collision check off, and with no traffic; their ratios show what each stage costs.
Target: p99 under 1 ms, i.e. under 1 % of the paper's 100 ms planning cycle.

``--clock cpu`` times with the process's CPU clock instead of the wall clock: on a machine shared
with other work it leaves out the time the process waits for a core.

Usage: ``python benchmarks/bench_planner.py [--cycles N] [--seed S] [--clock wall|cpu] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import fsm_baseline.planner as planner_module
import fsm_baseline.safety as safety_module
from annieway_gym import DARPA_DIR
from annieway_gym.control import TrajectoryController
from annieway_gym.types import EpisodeInit, Mission, Pose2D, TrackedObject, WorldSnapshot
from annieway_gym.vehicle_model import KinematicBicycle
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from fsm_baseline.context import PlannerContext
from fsm_baseline.managers.traffic import MovingTrafficCheck
from fsm_baseline.planner import AnnieWayPlanner

RNDF = DARPA_DIR / "nqe_rndf_2007-10-15.txt"
MDF = DARPA_DIR / "nqe_area_c_mdf.txt"
CYCLE_S = 0.1  # the paper's planning cycle
BUDGET_MS = 100.0
TARGET_P99_MS = 1.0
N_TRAFFIC = 20
RESPAWN_M = 120.0
MIN_SPAWN_GAP_M = 15.0
DRIVABLE = (EdgeKind.LANE, EdgeKind.VIRTUAL)


# -- traffic ----------------------------------------------------------------------------------------


@dataclass
class Npc:
    """A vehicle at constant speed along a chain of lane edges (a random walk over successors)."""

    object_id: int
    role: str
    speed_mps: float
    line: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    stations: np.ndarray = field(default_factory=lambda: np.zeros(0))
    s_m: float = 0.0
    last_node: int = -1

    def pose(self) -> Pose2D:
        s = min(self.s_m, float(self.stations[-1]))
        x = float(np.interp(s, self.stations, self.line[:, 0]))
        y = float(np.interp(s, self.stations, self.line[:, 1]))
        i = int(np.clip(np.searchsorted(self.stations, s, side="right") - 1, 0, len(self.line) - 2))
        d = self.line[i + 1] - self.line[i]
        return Pose2D(x, y, math.atan2(float(d[1]), float(d[0])))


class Traffic:
    """20 vehicles around the ego, deterministic from the seed (see the module docstring)."""

    def __init__(self, graph: RoadGraph, n: int, seed: int) -> None:
        self.graph = graph
        self.rng = np.random.default_rng(seed)
        roles = ("ahead", "oncoming", "intersection")
        self.npcs = [Npc(k + 1, roles[k % 3], float(self.rng.uniform(3.0, 8.0))) for k in range(n)]

    def _place(self, npc: Npc, edge: int, station_m: float) -> None:
        e = self.graph.edges[edge]
        npc.line, npc.stations, npc.s_m, npc.last_node = e.polyline, cumulative_length(e.polyline), station_m, e.dst
        self._extend(npc)

    def _extend(self, npc: Npc) -> None:
        """Append successor edges until the vehicle has 60 m in front of it."""
        g = self.graph
        while float(npc.stations[-1]) - npc.s_m < 60.0:
            succ = [e for e in g.out_edges[npc.last_node] if g.edges[e].kind in DRIVABLE]
            if not succ:
                break
            e = g.edges[int(self.rng.choice(succ))]
            npc.line = np.vstack([npc.line, e.polyline[1:]])
            npc.stations = cumulative_length(npc.line)
            npc.last_node = e.dst

    def _spawn(self, npc: Npc, ego: Pose2D, route_edges: list[int], route_index: int) -> None:
        g = self.graph
        for _ in range(20):
            if npc.role == "ahead":
                i = min(route_index + int(self.rng.integers(0, 6)), len(route_edges) - 1)
                edge = route_edges[i]
                if g.edges[edge].kind not in DRIVABLE:
                    continue
            else:
                near = g.nearest_edges(Pose2D(ego.x_m, ego.y_m, ego.yaw_rad), max_distance_m=90.0,
                                       heading_weight_m_per_rad=0.0)
                if npc.role == "oncoming":
                    cands = [m.edge for m in near
                             if m.heading_error_rad > 2.3 and g.edges[m.edge].kind is EdgeKind.LANE]
                else:
                    cands = [m.edge for m in near if g.edges[m.edge].kind is EdgeKind.VIRTUAL]
                if not cands:
                    cands = [m.edge for m in near]
                if not cands:
                    continue
                edge = int(self.rng.choice(sorted(cands)))
            station = float(self.rng.uniform(0.0, max(g.edges[edge].length_m, 0.1)))
            self._place(npc, edge, station)
            p = npc.pose()
            if math.hypot(p.x_m - ego.x_m, p.y_m - ego.y_m) >= MIN_SPAWN_GAP_M:
                return
        npc.s_m = -1.0  # nowhere to go now: parked off the map until the next try
        npc.line = np.array([[ego.x_m + 1e4, ego.y_m + 1e4], [ego.x_m + 1e4 + 1.0, ego.y_m + 1e4]])
        npc.stations = cumulative_length(npc.line)

    def step(self, dt_s: float, ego: Pose2D, route_edges: list[int], route_index: int) -> tuple[TrackedObject, ...]:
        out = []
        for npc in self.npcs:
            if len(npc.line):
                npc.s_m += npc.speed_mps * dt_s
                self._extend(npc)
            p = npc.pose() if len(npc.line) else None
            if (p is None or npc.s_m < 0.0 or npc.s_m >= float(npc.stations[-1])
                    or math.hypot(p.x_m - ego.x_m, p.y_m - ego.y_m) > RESPAWN_M):
                self._spawn(npc, ego, route_edges, route_index)
                p = npc.pose()
            out.append(TrackedObject(npc.object_id, p, npc.speed_mps))
        return tuple(out)


# -- the closed loop ------------------------------------------------------------------------------------


@dataclass
class LoopResult:
    cycle_ms: np.ndarray
    leaves: Counter[str]
    cycle_leaf: list[str]
    distance_m: float
    objects_mean: float
    goals: int


CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}
clock = time.perf_counter  # what every timing of this module reads (``--clock``)


def closed_loop(graph: RoadGraph, mission: Mission, start: Pose2D, cycles: int, seed: int, traffic: bool,
                low_level_check: bool, instrument: Callable[[AnnieWayPlanner], None] | None = None,
                after_cycle: Callable[[], None] | None = None) -> LoopResult:
    """Drive the mission for ``cycles`` planner cycles; restart from ``start`` at the goal.

    ``after_cycle`` is called after every timed ``planner.step`` (the stage timer closes its cycle there).
    """
    planner = AnnieWayPlanner(low_level_check=low_level_check)
    planner.reset(EpisodeInit(graph, mission, start))
    if instrument is not None:
        instrument(planner)
    car = KinematicBicycle(pose=start, speed_mps=0.0)
    controller = TrajectoryController()
    npcs = Traffic(graph, N_TRAFFIC if traffic else 0, seed)
    times = np.zeros(cycles)
    leaves: Counter[str] = Counter()
    cycle_leaf: list[str] = []
    t = distance = 0.0
    n_objects = goals = 0
    for k in range(cycles):
        tracker = planner.context.tracker
        route_edges = list(tracker.route.edges) if tracker is not None else []
        objects = npcs.step(CYCLE_S, car.pose, route_edges, tracker.index if tracker is not None else 0) \
            if route_edges else ()
        n_objects += len(objects)
        snapshot = WorldSnapshot(t, car.ego_state(), objects)
        t0 = clock()
        traj = planner.step(snapshot)
        times[k] = clock() - t0
        if after_cycle is not None:
            after_cycle()
        leaf = planner.active_leaf
        leaves[leaf] += 1
        cycle_leaf.append(leaf)
        if leaf in ("Goal", "Error"):
            goals += leaf == "Goal"
            planner.reset(EpisodeInit(graph, mission, start))
            if instrument is not None:
                instrument(planner)
            car = KinematicBicycle(pose=start, speed_mps=0.0)
            controller = TrajectoryController()
            continue
        for _ in range(2):
            before = car.pose
            car.step(controller.command(car.ego_state(), traj, t), CYCLE_S / 2)
            distance += before.distance_to(car.pose)
            t += CYCLE_S / 2
    return LoopResult(1000.0 * times, leaves, cycle_leaf, distance, n_objects / max(cycles, 1), goals)


# -- stage breakdown -------------------------------------------------------------------------------------


class StageTimer:
    """Wraps the cycle's stages with the clock: scene building, dispatch (trajectory, MTC within), check."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {"scene": 0.0, "dispatch": 0.0, "trajectory": 0.0, "mtc": 0.0,
                                         "collision check": 0.0, "lane search": 0.0}
        self.calls: dict[str, int] = dict.fromkeys(self.totals, 0)
        self._cycle: dict[str, float] = dict.fromkeys(self.totals, 0.0)
        self.per_cycle: dict[str, list[float]] = {k: [] for k in self.totals}  # seconds per stage per cycle

    def _timed(self, key: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        totals, calls, cycle = self.totals, self.calls, self._cycle

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = clock() - t0
                totals[key] += dt
                cycle[key] += dt
                calls[key] += 1
        return wrapper

    def end_cycle(self) -> None:
        """Close one planner cycle: its time per stage joins ``per_cycle`` (for the stages' p99)."""
        for key, value in self._cycle.items():
            self.per_cycle[key].append(value)
            self._cycle[key] = 0.0

    @contextmanager
    def installed(self) -> Iterator[Callable[[AnnieWayPlanner], None]]:
        """Wrap the module-level stages for the duration; yield the per-episode installer."""
        saved_scene, saved_drive = planner_module.build_scene, PlannerContext.drive
        saved_mtc, saved_lanes = MovingTrafficCheck.check, safety_module.predicted_path
        setattr(planner_module, "build_scene", self._timed("scene", saved_scene))  # noqa: B010
        setattr(PlannerContext, "drive", self._timed("trajectory", saved_drive))  # noqa: B010
        setattr(MovingTrafficCheck, "check", self._timed("mtc", saved_mtc))  # noqa: B010
        setattr(safety_module, "predicted_path", self._timed("lane search", saved_lanes))  # noqa: B010

        def instrument(planner: AnnieWayPlanner) -> None:
            """After each ``reset`` (it makes a new machine): time the machine's dispatch and the check."""
            machine = planner.machine
            timed = self._timed("dispatch", machine.process_event)
            setattr(machine, "process_event", timed)  # noqa: B010
            check = planner.collision_check
            if check is not None and not getattr(check, "_bench_timed", False):
                wrapped = self._timed("collision check", check)
                setattr(wrapped, "_bench_timed", True)  # noqa: B010
                planner.collision_check = wrapped

        try:
            yield instrument
        finally:
            setattr(planner_module, "build_scene", saved_scene)  # noqa: B010
            setattr(PlannerContext, "drive", saved_drive)  # noqa: B010
            setattr(MovingTrafficCheck, "check", saved_mtc)  # noqa: B010
            setattr(safety_module, "predicted_path", saved_lanes)  # noqa: B010


# -- report ---------------------------------------------------------------------------------------------


def stats(ms: np.ndarray) -> dict[str, float]:
    return {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(np.max(ms)), "mean_ms": float(np.mean(ms))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--warmup", type=int, default=50, help="cycles dropped from the statistics")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                    help="wall: perf_counter; cpu: this process's CPU time (a shared machine's waits left out)")
    ap.add_argument("--json", type=str, default=None)
    args = ap.parse_args()
    global clock
    clock = CLOCKS[args.clock]

    graph = RoadGraph.from_files(RNDF, MDF)
    mission = read_mdf(MDF, graph.rndf).to_mission()
    cp0 = graph.nodes[graph.checkpoint_node[mission.checkpoints[0]]]
    start = Pose2D(cp0.x_m, cp0.y_m, cp0.heading_rad)

    print(f"planner cycle on the NQE map, area C mission, {args.cycles} cycles at {1000 * CYCLE_S:.0f} ms, "
          f"seed {args.seed}, {args.clock} clock; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    configs = {"full cycle, 20 vehicles": (True, True), "collision check off": (True, False),
               "no traffic": (False, True)}
    results: dict[str, dict[str, Any]] = {}
    w = args.warmup
    full: LoopResult | None = None
    for name, (traffic, check) in configs.items():
        r = closed_loop(graph, mission, start, args.cycles, args.seed, traffic, check)
        full = full or r
        s = stats(r.cycle_ms[w:])
        results[name] = {**s, "distance_m": r.distance_m, "objects_mean": r.objects_mean, "goals": r.goals}
    assert full is not None
    head = results["full cycle, 20 vehicles"]
    print(f"\n{'configuration':<26}{'median':>9}{'p90':>9}{'p99':>9}{'max':>9}{'mean':>9}  {'vs full (mean)':>14}")
    for name, s in results.items():
        print(f"{name:<26}{s['median_ms']:>8.3f} {s['p90_ms']:>8.3f} {s['p99_ms']:>8.3f} {s['max_ms']:>8.3f} "
              f"{s['mean_ms']:>8.3f}  {s['mean_ms'] / head['mean_ms']:>13.2f}x")
    print("(ms per cycle)")

    timer = StageTimer()
    with timer.installed() as instrument:
        r = closed_loop(graph, mission, start, args.cycles, args.seed, True, True, instrument, timer.end_cycle)
    total = float(np.sum(r.cycle_ms)) / 1000.0
    per = {k: 1000.0 * v / args.cycles for k, v in timer.totals.items()}
    other = 1000.0 * total / args.cycles - per["scene"] - per["dispatch"] - per["collision check"]
    stage_p99 = {k: float(np.percentile(1000.0 * np.asarray(v[w:]), 99)) if len(v) > w else float("nan")
                 for k, v in timer.per_cycle.items()}
    print(f"\nstage breakdown, full cycle (instrumented replay, ms per cycle; "
          f"instrumented total {1000.0 * total / args.cycles:.3f} ms mean):")
    mean_ms = 1000.0 * total / args.cycles
    print(f"  {'stage':<32}{'mean':>8}  {'share':>7}{'p99':>9}")
    for label, key, value in (("scene building", "scene", per["scene"]),
                              ("state machine dispatch", "dispatch", per["dispatch"]),
                              ("  of which trajectory (drive)", "trajectory", per["trajectory"]),
                              ("  of which moving traffic check", "mtc", per["mtc"]),
                              ("collision check", "collision check", per["collision check"]),
                              ("  of which lane search (misses)", "lane search", per["lane search"]),
                              ("rest (input checks, bookkeeping)", None, other)):
        p99 = f"{stage_p99[key]:>9.3f}" if key is not None else f"{'':>9}"
        print(f"  {label:<32}{value:>8.3f}  {100.0 * value / mean_ms:>5.1f} %{p99}")

    n_mtc = timer.calls["mtc"]
    mtc_call_ms = 1000.0 * timer.totals["mtc"] / max(n_mtc, 1)
    print(f"  moving traffic check per call: {mtc_call_ms:.3f} ms over {n_mtc} calls")

    slow = full.cycle_ms[w:] >= head["p99_ms"]
    slow_leaves = Counter(leaf for leaf, is_slow in zip(full.cycle_leaf[w:], slow.tolist(), strict=True) if is_slow)
    print("\nleaf states of the cycles at or above p99 (full cycle): "
          + ", ".join(f"{k} {v}" for k, v in slow_leaves.most_common(4)))
    by_leaf = {leaf: float(np.median(full.cycle_ms[w:][[x == leaf for x in full.cycle_leaf[w:]]]))
               for leaf, _ in full.leaves.most_common(5)}
    print("median ms by leaf state (full cycle): " + ", ".join(f"{k} {v:.2f}" for k, v in by_leaf.items()))
    print(f"\nego drove {full.distance_m:.0f} m, reached the goal {full.goals}x, "
          f"{full.objects_mean:.1f} objects per cycle; leaf states: "
          + ", ".join(f"{k} {v}" for k, v in full.leaves.most_common(6)))
    print(f"p99 {head['p99_ms']:.3f} ms = {100.0 * head['p99_ms'] / BUDGET_MS:.2f} % of the paper's "
          f"{BUDGET_MS:.0f} ms cycle (median {100.0 * head['median_ms'] / BUDGET_MS:.2f} %); "
          f"target p99 < {TARGET_P99_MS:.0f} ms: {'met' if head['p99_ms'] < TARGET_P99_MS else 'NOT met'}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"configs": results, "stages_ms": per, "stages_p99_ms": stage_p99, "mtc_calls": n_mtc,
                       "mtc_ms_per_call": mtc_call_ms,
                       "leaves": dict(full.leaves),
                       "p99_leaves": dict(slow_leaves), "median_ms_by_leaf": by_leaf}, fh, indent=2)


if __name__ == "__main__":
    main()
