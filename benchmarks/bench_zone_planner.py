"""Zone planner benchmark: park in every spot of the DARPA zones, leave, drive to an exit; vs OMPL.

Problems: every spot of the DARPA sample RNDF zone 14, the NQE zone 44 and the NQE practice
parking zone 3, with cars parked in the neighbouring spots. For each spot: zone entry -> spot
(forward in), spot -> exit (leaving in reverse). Ours is the hybrid A* zone planner; the peers are
OMPL's RRT-Connect (time to first solution) and RRT* (path length after its full time budget) in
OMPL's Reeds-Shepp state space, with *our* footprint checker as their state validity checker
(motions checked every ``sample_spacing_m``), on the same problems, measured in the same run.
Also: a K-turn on a 2-lane road of 7 m total width (timed twice: the first call in a process also
builds the footprint cells that later calls reuse).

What is timed, so that both sides do the same work from the same inputs: the per-zone set-up is
outside the clock for both (ours: building the ``ZonePlanner`` — grid, distance field, footprint
offsets; OMPL: the state space, bounds, validity checker, ``SimpleSetup.setup()``). RRT-Connect's
time is ``SimpleSetup.solve`` until its first solution (no simplification). Ours is timed twice,
in the same ``ZonePlanner.plan`` call, on the planner's injected clock: to the first solution
(``ZonePlan.time_to_first_solution_s``: obstacle input, problem checks and the candidate stage /
search, up to the moment the planner holds its first complete collision-free path from start to
goal that keeps the goal's gear rules) and the whole plan (``planning_time_s``: also the
shortcut, smoothing and trajectories). Both ratios are printed: RRT-Connect / ours-first is the
issue's "faster to the first solution", RRT-Connect / ours-whole compares our finished product
with RRT-Connect's raw first path. ``--clock cpu`` times both sides with ``time.thread_time``
(OMPL's solve runs in the calling thread) instead of the wall clock, which a loaded machine
disturbs less. The warm-up runs on a separate planner, so no measured problem finds a cache
filled by it. OMPL calls the checker once per state through Python; the summary prints the share
of RRT-Connect's time spent in that callback.

Gear rules: ours must park forward in and leave a spot in reverse first (each for at least one
search step, 0.8 m); OMPL's Reeds-Shepp planners have no such rule. Each OMPL path is decomposed
into its Reeds-Shepp words (ours, which match OMPL's lengths) and checked against the problem's
rule; the length target is judged against RRT* paths that obey it, and the others are listed.

Repeats: ours and RRT-Connect run ``--repeat`` times each per problem (default 5), alternately, and
their median times are compared (one run of a few milliseconds is at the mercy of a loaded
machine's scheduler); the ratios of the first run alone are printed too. Both planners are
deterministic (RRT-Connect's paths are the same in every run of the bench), so the repeats differ
only by the machine's noise. Every measured plan of ours starts with the planner's caches cleared.

Run: ``.venv/bin/python benchmarks/bench_zone_planner.py [--budget-s 2.0] [--quick] [--clock cpu] [--repeat 5]``
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from annieway_gym import DARPA_DIR
from annieway_gym.types import Pose2D
from annieway_gym.world.rndf import read_rndf
from fsm_baseline.planning.footprint import FootprintChecker
from fsm_baseline.planning.kturn import plan_kturn
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.reeds_shepp import reeds_shepp_length, reeds_shepp_path
from fsm_baseline.planning.zone_map import build_zone_map, port_pose
from fsm_baseline.planning.zone_planner import ZoneGoal, ZonePlanner

ZONES = (("darpa_sample_rndf_rev1.5_gz.txt", 14), ("nqe_rndf_2007-10-15.txt", 44),
         ("nqe_practice_area1_parking_rndf.txt", 3))


@dataclass
class Problem:
    name: str
    planner: ZonePlanner
    start: Pose2D
    goal: ZoneGoal


@dataclass
class Outcome:
    found: bool
    time_s: float  # ours: the whole plan; OMPL: solve (RRT-Connect: until its first solution)
    length_m: float
    obeys: bool = True
    callback_s: float = 0.0
    first_s: float = math.nan  # time to the first solution (ours: before shortcut and smoothing)
    stages: tuple[tuple[str, float], ...] = ()  # ours: ZonePlan.stage_times_s


def problems(params: ZonePlannerParams, clock: Callable[[], float] = time.perf_counter) -> list[Problem]:
    out: list[Problem] = []
    v = params.vehicle
    for fname, zone_id in ZONES:
        zone = build_zone_map(read_rndf(DARPA_DIR / fname, strict=False), zone_id)
        for sid in sorted(zone.spots):
            z = zone.with_parked_cars(zone.neighbour_spots(sid), v)
            planner = ZonePlanner.from_zone_map(z, params, clock)
            entry = port_pose(z.entries[0], planner.base_checker, v, entering=True)
            exit_pose = port_pose(z.exits[0], planner.base_checker, v, entering=False)
            assert entry is not None and exit_pose is not None
            parked = z.spot(sid).parked_pose(v)
            out.append(Problem(f"{sid} park", planner, entry, ZoneGoal.park(z.spot(sid), v)))
            out.append(Problem(f"{sid} leave", planner, parked, ZoneGoal.leave_spot(exit_pose)))
    return out


def run_ours(p: Problem) -> Outcome:
    p.planner.clear_caches()  # every measured plan starts as on a fresh planner
    plan = p.planner.plan(p.start, p.goal)
    return Outcome(plan.found, plan.planning_time_s, plan.length_m, first_s=plan.time_to_first_solution_s,
                   stages=plan.stage_times_s)


def run_ompl(p: Problem, planner_name: str, budget_s: float, seed: int,
             clock: Callable[[], float] = time.perf_counter) -> Outcome:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(seed)
    checker: FootprintChecker = p.planner.base_checker
    params = p.planner.params
    space = ob.ReedsSheppStateSpace(params.vehicle.turning_radius_m)
    minx, miny, maxx, maxy = checker.grid.drivable.bounds
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, minx)
    bounds.setHigh(0, maxx)
    bounds.setLow(1, miny)
    bounds.setHigh(1, maxy)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    buf = np.zeros((1, 3))
    spent = [0.0]

    def valid(state: object) -> bool:
        t = clock()
        buf[0, 0] = state.getX()  # type: ignore[attr-defined]
        buf[0, 1] = state.getY()  # type: ignore[attr-defined]
        buf[0, 2] = state.getYaw()  # type: ignore[attr-defined]
        ok = bool(checker.free(buf)[0])
        spent[0] += clock() - t
        return ok

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(params.search.sample_spacing_m / space.getMaximumExtent())
    start = space.allocState()
    start.setX(p.start.x_m)
    start.setY(p.start.y_m)
    start.setYaw(p.start.yaw_rad)
    goal = space.allocState()
    goal.setX(p.goal.pose.x_m)
    goal.setY(p.goal.pose.y_m)
    goal.setYaw(p.goal.pose.yaw_rad)
    ss.setStartAndGoalStates(start, goal, params.search.goal_position_tolerance_m)
    planner = og.RRTConnect(si) if planner_name == "rrtconnect" else og.RRTstar(si)
    ss.setPlanner(planner)
    ss.setup()  # per-zone set-up, outside the clock like building our ZonePlanner
    spent[0] = 0.0
    t0 = clock()
    ss.solve(budget_s)
    elapsed = clock() - t0
    if not ss.haveExactSolutionPath():
        return Outcome(False, elapsed, math.nan, callback_s=spent[0])
    path = ss.getSolutionPath()
    states = [(s.getX(), s.getY(), s.getYaw()) for s in path.getStates()]
    return Outcome(True, elapsed, float(path.length()), obeys_gear_rules(states, p.goal, params),
                   callback_s=spent[0], first_s=elapsed)


def obeys_gear_rules(states: list[tuple[float, float, float]], goal: ZoneGoal, params: ZonePlannerParams) -> bool:
    """Whether a path through ``states`` (joined by shortest Reeds-Shepp words, as OMPL joins them)
    starts and ends in the gears the goal asks for, each for at least one search step."""
    radius = params.vehicle.turning_radius_m
    segments: list[float] = []
    for a, b in itertools.pairwise(states):
        segments.extend(ln for _k, ln in reeds_shepp_path(a, b, radius).segments)
    runs: list[list[float]] = []  # [gear, length] of each run of equal gear
    for ln in segments:
        gear = 1.0 if ln > 0 else -1.0
        if runs and runs[-1][0] == gear:
            runs[-1][1] += abs(ln)
        else:
            runs.append([gear, abs(ln)])
    step = params.search.step_m
    for wanted, run in ((goal.start_direction, runs[0] if runs else None),
                        (goal.final_direction, runs[-1] if runs else None)):
        if wanted is not None and (run is None or run[0] != wanted or run[1] < step - 1e-9):
            return False
    return True


def _yes(o: Outcome) -> str:
    return "-" if not o.found else ("yes" if o.obeys else "no")


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def _ratio_line(label: str, ratios: list[tuple[str, float]]) -> str:
    values = [x for _n, x in ratios]
    low = sorted(ratios, key=lambda r: r[1])[:3]
    below = [n for n, x in ratios if x < 5.0]
    return (f"{label}: median {statistics.median(values):.1f}x, min {min(values):.1f}x, geometric mean "
            f"{math.exp(statistics.mean(map(math.log, values))):.1f}x (target >= 5x on every problem: "
            f"{sum(x >= 5.0 for x in values)}/{len(values)} met; lowest "
            + ", ".join(f"{n} {x:.1f}x" for n, x in low) + (f"; below 5x: {below})" if below else ")"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--budget-s", type=float, default=2.0, help="OMPL time budget per problem")
    ap.add_argument("--quick", action="store_true", help="only the first 4 problems")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="time both sides with the wall clock (perf_counter) or this thread's CPU time")
    ap.add_argument("--repeat", type=int, default=5,
                    help="runs of ours and of RRT-Connect per problem (alternately); their median times are compared")
    args = ap.parse_args(argv)
    clock = time.perf_counter if args.clock == "wall" else time.thread_time
    params = ZonePlannerParams()
    probs = problems(params, clock)
    if args.quick:
        probs = probs[:4]
    # warm up (imports, first numpy calls) so that no problem pays for them, on a planner of its
    # own: the measured problems' planners start with empty caches
    warm = probs[0]
    run_ours(Problem(warm.name, ZonePlanner(warm.planner.base_grid.drivable, [], params, clock), warm.start,
                     warm.goal))
    print(f"times: {args.clock} clock ({'time.perf_counter' if args.clock == 'wall' else 'time.thread_time'}), "
          f"median of {args.repeat} runs of ours and of RRT-Connect per problem")
    print(f"{'problem':<12} {'ours 1st':>8} {'ours s':>8} {'ours m':>8} {'RRTC s':>8} {'RRTC m':>8} {'RRT* m':>8} "
          f"{'RS lb m':>8} {'RRTC/1st':>8} {'RRTC/all':>8} {'ours/RRT*':>9}  gear rule kept by RRTC / RRT*")
    rows = []
    single: list[tuple[str, float, float]] = []  # (problem, RRTC / ours first, RRTC / ours whole) of run 1
    for k, p in enumerate(probs):
        # ours and RRT-Connect alternately, --repeat times each; the times are the medians of the
        # runs (both planners are deterministic: the runs differ only by the machine's noise)
        ours_runs, rrtc_runs = [], []
        for r in range(args.repeat):
            ours_runs.append(run_ours(p))
            rrtc_runs.append(run_ompl(p, "rrtconnect", args.budget_s, args.seed + k + 1000 * r, clock))
        ours, rrtc = ours_runs[0], rrtc_runs[0]
        single.append((p.name, rrtc.time_s / ours.first_s, rrtc.time_s / ours.time_s))
        ours = Outcome(ours.found, statistics.median(o.time_s for o in ours_runs), ours.length_m,
                       first_s=statistics.median(o.first_s for o in ours_runs),
                       stages=tuple((name, statistics.median(dict(o.stages).get(name, 0.0) for o in ours_runs))
                                    for name, _t in ours.stages))
        rrtc = Outcome(rrtc.found, statistics.median(o.time_s for o in rrtc_runs), rrtc.length_m, rrtc.obeys,
                       statistics.median(o.callback_s for o in rrtc_runs), first_s=rrtc.first_s)
        rrts = run_ompl(p, "rrtstar", args.budget_s, args.seed + k, clock)
        g = p.goal.pose
        lb = reeds_shepp_length((p.start.x_m, p.start.y_m, p.start.yaw_rad), (g.x_m, g.y_m, g.yaw_rad),
                                params.vehicle.turning_radius_m)
        rows.append((p, ours, rrtc, rrts))
        print(f"{p.name:<12} {ours.first_s:8.4f} {ours.time_s:8.4f} {ours.length_m:8.1f} {rrtc.time_s:8.3f} "
              f"{rrtc.length_m:8.1f} {rrts.length_m:8.1f} {lb:8.1f} {rrtc.time_s / ours.first_s:7.1f}x "
              f"{rrtc.time_s / ours.time_s:7.1f}x {ours.length_m / rrts.length_m:9.3f}  {_yes(rrtc)} / {_yes(rrts)}",
              flush=True)
    ours_ok = [r for r in rows if r[1].found]
    times = [r[1].time_s for r in ours_ok]
    firsts = [r[1].first_s for r in ours_ok]
    print()
    print(f"ours: success {len(ours_ok)}/{len(rows)} ({100.0 * len(ours_ok) / len(rows):.0f}%), "
          f"whole plan median {statistics.median(times):.4f} s, p95 {_pct(times, 95):.4f} s, total {sum(times):.3f} s; "
          f"first solution median {statistics.median(firsts):.4f} s, p95 {_pct(firsts, 95):.4f} s, "
          f"total {sum(firsts):.3f} s; median length {statistics.median([r[1].length_m for r in ours_ok]):.1f} m")
    stages: dict[str, float] = {}
    for r in ours_ok:
        for name, t in r[1].stages:
            stages[name] = stages.get(name, 0.0) + t
    print("ours by stage, total over the problems: " + ", ".join(f"{n} {t:.3f} s" for n, t in stages.items()))
    ompl_solved = [r for r in rows if r[2].found or r[3].found]
    missed = [r[0].name for r in ompl_solved if not r[1].found]
    print(f"OMPL solved {len(ompl_solved)}/{len(rows)}; ours missed {len(missed)} of those {missed if missed else ''}")
    both_c = [r for r in rows if r[1].found and r[2].found]
    if both_c:
        print(_ratio_line("time to first solution, RRT-Connect / ours (first solution)",
                          [(r[0].name, r[2].time_s / r[1].first_s) for r in both_c])
              + f"; aggregate {sum(r[2].time_s for r in both_c) / sum(r[1].first_s for r in both_c):.1f}x")
        print(_ratio_line("RRT-Connect first solution / ours whole plan",
                          [(r[0].name, r[2].time_s / r[1].time_s) for r in both_c])
              + f"; aggregate {sum(r[2].time_s for r in both_c) / sum(r[1].time_s for r in both_c):.1f}x")
        if args.repeat > 1:
            names = {r[0].name for r in both_c}
            print("  the same from the first run of each alone (one sample per side): "
                  + _ratio_line("first solution", [(n, a) for n, a, _b in single if n in names]) + "; "
                  + _ratio_line("whole plan", [(n, b) for n, _a, b in single if n in names]))
        share = sum(r[2].callback_s for r in both_c) / sum(r[2].time_s for r in both_c)
        kept = [r for r in both_c if r[2].obeys]
        print(f"RRT-Connect spent {100 * share:.0f}% of its time in the Python validity callback; its first path "
              f"keeps the goal's gear rule on {len(kept)}/{len(both_c)} problems"
              + (f" (on those, RRT-Connect / ours first solution: median "
                 f"{statistics.median([r[2].time_s / r[1].first_s for r in kept]):.1f}x)" if kept else ""))
    both_s = [r for r in rows if r[1].found and r[3].found]
    if both_s:
        ratio = [r[1].length_m / r[3].length_m for r in both_s]
        print(f"path length, ours (final path) / RRT* after {args.budget_s:.1f} s: "
              f"median {statistics.median(ratio):.3f}, "
              f"max {max(ratio):.3f} (target <= 1.0 on every problem: {sum(x <= 1.0 for x in ratio)}/{len(ratio)} met; "
              f"not met: {[r[0].name for r, x in zip(both_s, ratio, strict=True) if x > 1.0]}); aggregate "
              f"(total ours / total RRT*): "
              f"{sum(r[1].length_m for r in both_s) / sum(r[3].length_m for r in both_s):.3f}")
        fair = [(r, x) for r, x in zip(both_s, ratio, strict=True) if r[3].obeys]
        print(f"  against RRT* paths that keep the goal's gear rule ({len(fair)}/{len(both_s)}; breaking it: "
              f"{[r[0].name for r in both_s if not r[3].obeys]}): ours <= RRT* on "
              f"{sum(x <= 1.0 for _r, x in fair)}/{len(fair)} (not met: {[r[0].name for r, x in fair if x > 1.0]})")
    # K-turn
    lane = 3.5
    cur = np.array([[-40, -lane / 2], [40, -lane / 2]])
    onc = np.array([[40, lane / 2], [-40, lane / 2]])
    times = []
    for _ in range(2):  # the first call in a process also builds the footprint cells it keeps
        t0 = clock()
        kt = plan_kturn(Pose2D(0.0, -lane / 2, 0.0), cur, onc, lane)
        times.append(clock() - t0)
    print(f"K-turn, 2-lane road 7.0 m wide: found={kt.found} direction_changes={kt.direction_changes} "
          f"length={kt.length_m:.1f} m time={times[0]:.2f} s (first call in the process), {times[1]:.2f} s (next)")
    sys.stdout.flush()
    os._exit(0)  # skip nanobind's leak report at interpreter exit
    return 0


if __name__ == "__main__":
    sys.exit(main())
