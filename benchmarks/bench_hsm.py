"""Per-cycle cost of the HSM engine against python-statemachine 3.x and sismic on the same chart.

All three run the AnnieWAY-shaped skeleton of ``fsm_baseline.hsm.skeleton`` (43 states). The peers'
charts are generated from the skeleton's declared states and transitions (each guard is the flag its
label names, tried in declaration order, inner states first), so the three are the same chart; a
conformance scenario checks that they visit the same leaves with the same entry/exit counts before
anything is timed. Cycles timed: *idle* (DriveOnLane, all flags false: 7 guards, no transition) and
*transition* (DriveOnLane <-> LaneChangePrepare, one transition per cycle, flag set and reset
around the event). Our engine gets a new ``EvProcess`` object each cycle, as in real use.

Run: ``python benchmarks/bench_hsm.py [--quick] [--json FILE]``. Timing uses ``timeit`` (GC off
during each batch), best and median of the batches; both are printed.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import timeit
from collections.abc import Callable
from importlib import metadata
from typing import Any

from fsm_baseline.hsm.engine import Chart, Machine
from fsm_baseline.hsm.events import EvError, EvMissionLoaded, EvMovedWhilePaused, EvPause, EvProcess, EvRun
from fsm_baseline.hsm.skeleton import CHART, CONSUMES_EVPROCESS, SkeletonWorld

EVENTS = {"EvProcess": EvProcess, "EvRun": EvRun, "EvPause": EvPause, "EvError": EvError,
          "EvMissionLoaded": EvMissionLoaded, "EvMovedWhilePaused": EvMovedWhilePaused}


class PeerWorld(SkeletonWorld):
    """The skeleton's flags plus the entry/exit callbacks the peers call by name."""

    def count_entry(self) -> None:
        self.entries += 1

    def count_exit(self) -> None:
        self.exits += 1


# -- adapters: send(event name), leaf(), clear_history() -------------------------------------------------


class Ours:
    name = "ours (fsm_baseline.hsm)"

    def __init__(self, chart: Chart = CHART) -> None:
        self.world = PeerWorld()
        self.machine = Machine(chart, self.world, trace_maxlen=1000)
        self.machine.initiate(0.0)
        self.t = 0.0

    def send(self, name: str) -> None:
        self.t += 0.1
        self.machine.process_event(EVENTS[name](self.t))

    def leaf(self) -> str:
        return self.machine.active_leaves()[0]

    def clear_history(self) -> None:
        self.machine.clear_history("Active")

    def process(self) -> Callable[[], Any]:
        pe, ev = self.machine.process_event, EvProcess
        return lambda: pe(ev(0.0))


def _peer_targets(chart: Chart, history_suffix: str) -> dict[str, list[tuple[str, str, str]]]:
    """Per source state: (event, target id, guard) in declaration order; EvError from each top state."""
    out: dict[str, list[tuple[str, str, str]]] = {name: [] for name in chart.states}
    for t in chart.transitions:
        tgt = t.target
        tcls = chart.by_name[tgt]
        if chart.info[tcls].history and tcls not in chart.info[chart.by_name[t.source]].path:
            tgt += history_suffix
        if t.source == chart.root.__name__:  # the peers' roots cannot react: give it to each top state
            for top in chart.info[chart.root].children[0]:
                out[top.__name__].append((t.event, tgt, t.guard))
        else:
            out[t.source].append((t.event, tgt, t.guard))
    return out


class PythonStatemachine:
    name = f"python-statemachine {metadata.version('python-statemachine')}"

    def __init__(self, chart: Chart = CHART) -> None:
        from statemachine.io import create_machine_class_from_definition

        edges = _peer_targets(chart, "H")
        info = chart.info

        def state_def(cls: type) -> dict[str, Any]:
            i = info[cls]
            d: dict[str, Any] = {"enter": "count_entry", "exit": "count_exit"}
            if i.parent is not None and info[i.parent].initials and info[i.parent].initials[0] is cls:
                d["initial"] = True
            on: dict[str, list[dict[str, Any]]] = {}
            for ev, tgt, guard in edges[i.name]:
                tr: dict[str, Any] = {"target": tgt}
                if guard:
                    tr["cond"] = guard
                on.setdefault(ev, []).append(tr)
            if i.name in CONSUMES_EVPROCESS:
                on.setdefault("EvProcess", []).append({"target": None})
            if on:
                d["on"] = on
            if i.children:
                d["states"] = {c.__name__: state_def(c) for c in i.children[0]}
            if i.history:
                d["history"] = {f"{i.name}H": {"type": "deep", "transitions": [{"target": i.initials[0].__name__}]}}
            return d

        states = {c.__name__: state_def(c) for c in info[chart.root].children[0]}
        definition: Any = states
        cls = create_machine_class_from_definition("SkeletonPSM", definition, catch_errors_as_events=False)
        self.world = PeerWorld()
        self.sm = cls(model=self.world)
        self._hist = [f"{i.name}H" for i in info.values() if i.history]

    def send(self, name: str) -> None:
        self.sm.send(name)

    def leaf(self) -> str:
        return next(s.id for s in self.sm.configuration if not s.states)

    def clear_history(self) -> None:
        for h in self._hist:
            self.sm.history_values.pop(h, None)

    def process(self) -> Callable[[], Any]:
        send = self.sm.send
        return lambda: send("EvProcess")


class Sismic:
    name = f"sismic {metadata.version('sismic')}"

    def __init__(self, chart: Chart = CHART) -> None:
        from sismic.interpreter import Interpreter
        from sismic.io.datadict import import_from_dict

        edges = _peer_targets(chart, "H")
        info = chart.info

        def state_def(cls: type) -> dict[str, Any]:
            i = info[cls]
            d: dict[str, Any] = {"name": i.name, "on entry": "w.entries += 1", "on exit": "w.exits += 1"}
            trs: list[dict[str, Any]] = []
            mine = edges[i.name]
            for k, (ev, tgt, guard) in enumerate(mine):
                tr: dict[str, Any] = {"target": tgt, "event": ev, "priority": len(mine) - k + 1}
                if guard:
                    tr["guard"] = f"w.{guard}"
                trs.append(tr)
            if i.name in CONSUMES_EVPROCESS:
                trs.append({"event": "EvProcess", "priority": 0})
            if trs:
                d["transitions"] = trs
            if i.children:
                d["initial"] = i.initials[0].__name__
                d["states"] = [state_def(c) for c in i.children[0]]
                if i.history:
                    d["states"].append({"name": f"{i.name}H", "type": "deep history", "memory": d["initial"]})
            return d

        root = {"name": chart.root.__name__, "initial": info[chart.root].initials[0].__name__,
                "states": [state_def(c) for c in info[chart.root].children[0]]}
        self.statechart = import_from_dict({"statechart": {"name": "skeleton", "root state": root}})
        self.world = PeerWorld()
        self.it = Interpreter(self.statechart, initial_context={"w": self.world})
        self.it.execute()
        self._hist = [f"{i.name}H" for i in info.values() if i.history]

    def send(self, name: str) -> None:
        self.it.queue(name)
        self.it.execute()

    def leaf(self) -> str:
        return sorted(self.statechart.leaf_for(self.it.configuration))[0]

    def clear_history(self) -> None:
        for h in self._hist:  # sismic has no public API for this
            self.it._memory.pop(h, None)

    def process(self) -> Callable[[], Any]:
        queue, once = self.it.queue, self.it.execute_once

        def step() -> None:
            queue("EvProcess")
            once()

        return step


# -- conformance -------------------------------------------------------------------------------------------

# (flags set for this step, event, expected leaf); "clear" clears Active's history first (moved while paused)
SCENARIO: list[tuple[tuple[str, ...], str, str]] = [
    ((), "EvRun", "DriveStart"),
    ((), "EvProcess", "DriveOnLane"),
    ((), "EvProcess", "DriveOnLane"),
    (("lane_change",), "EvProcess", "LaneChangePrepare"),
    (("lc_left",), "EvProcess", "ChangeToLeftLane"),
    (("done",), "EvProcess", "DriveOnLane"),
    (("near_intersection",), "EvProcess", "IntersectionApproach"),
    (("prio_blocked",), "EvProcess", "IntersectionPrioStop"),
    (("stopped",), "EvProcess", "IntersectionPrioWait"),
    ((), "EvPause", "PauseShortTerm"),
    (("pause_long",), "EvProcess", "PauseLongTerm"),
    ((), "EvRun", "IntersectionPrioWait"),
    (("prio_clear",), "EvProcess", "IntersectionPrioDriveInside"),
    (("passed",), "EvProcess", "DriveStart"),
    ((), "EvProcess", "DriveOnLane"),
    (("replan",), "EvProcess", "Reroute"),
    (("rerouted",), "EvProcess", "GetBackOnTrack"),
    ((), "EvPause", "PauseShortTerm"),
    (("clear",), "EvMovedWhilePaused", "PauseShortTerm"),
    ((), "EvRun", "DriveStart"),
    ((), "EvProcess", "DriveOnLane"),
    (("global_stuck",), "EvProcess", "GlobalRecover"),
    (("global_stuck",), "EvProcess", "GlobalRecover"),
    (("checkpoint_reached",), "EvProcess", "DriveStart"),
    (("int_stuck", "lane_change"), "EvProcess", "DriveOnLane"),
    (("lane_change",), "EvProcess", "LaneChangePrepare"),
    (("lc_danger", "lc_left"), "EvProcess", "ChangeToLeftLane"),  # the inner state's guard wins
    (("lc_danger",), "EvProcess", "LaneChangeAbort"),  # a composite to its own substate: external
    ((), "EvError", "Error"),
    (("clear",), "EvMissionLoaded", "PauseShortTerm"),
]


def run_scenario(engine: Any) -> list[tuple[str, int, int]]:
    """Leaf and entry/exit counts after each step; EvMovedWhilePaused is a history clear for the peers."""
    out = []
    for flags, event, _expected in SCENARIO:
        for f in flags:
            if f == "clear":
                if not isinstance(engine, Ours):
                    engine.clear_history()
            else:
                setattr(engine.world, f, True)
        if not (isinstance(engine, (PythonStatemachine, Sismic)) and event == "EvMovedWhilePaused"):
            engine.send(event)
        engine.world.reset_flags()
        out.append((engine.leaf(), engine.world.entries, engine.world.exits))
    return out


def check_conformance(engines: list[Any]) -> None:
    ref = run_scenario(engines[0])
    expected = [leaf for _, _, leaf in SCENARIO]
    if [r[0] for r in ref] != expected:
        raise SystemExit(f"our engine deviates from the scenario: {[r[0] for r in ref]}")
    for e in engines[1:]:
        got = run_scenario(e)
        if got != ref:
            step = next(i for i, (a, b) in enumerate(zip(got, ref, strict=True)) if a != b)
            raise SystemExit(f"{e.name} deviates at step {step} {SCENARIO[step]}: {got[step]} vs ours {ref[step]}")


# -- timing ------------------------------------------------------------------------------------------------


def _to_idle(engine: Any) -> None:
    engine.send("EvRun")
    engine.send("EvProcess")
    assert engine.leaf() == "DriveOnLane", engine.leaf()


def transition_cycle(engine: Any) -> Callable[[], Any]:
    """One cycle with one transition: DriveOnLane -> LaneChangePrepare, then back."""
    step = engine.process()
    w = engine.world
    state = [False]

    def cycle() -> None:
        if state[0]:
            w.lc_reason_gone = True
            step()
            w.lc_reason_gone = False
        else:
            w.lane_change = True
            step()
            w.lane_change = False
        state[0] = not state[0]

    return cycle


def time_per_call(fn: Callable[[], Any], number: int, repeat: int) -> tuple[float, float]:
    """(best, median) µs per call over ``repeat`` batches of ``number`` calls."""
    runs = timeit.Timer(fn).repeat(repeat=repeat, number=number)
    per = [r / number * 1e6 for r in runs]
    return min(per), statistics.median(per)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="fewer cycles (a smoke run, not for numbers)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    scale = 0.05 if args.quick else 1.0
    repeat = 3 if args.quick else 7
    makers: list[Any] = [Ours, PythonStatemachine, Sismic]
    check_conformance([m() for m in makers])
    print(f"conformance: {len(SCENARIO)} steps, same leaves and entry/exit counts in all engines")
    print(f"python {platform.python_version()} on {platform.machine()}; chart: {len(CHART.states)} states, "
          f"{len(CHART.transitions)} declared transitions")
    cycles = {"Ours": 200_000, "PythonStatemachine": 3_000, "Sismic": 3_000}
    results: dict[str, dict[str, float]] = {}
    for maker in makers:
        n = max(200, int(cycles[maker.__name__] * scale))
        idle_engine = maker()
        _to_idle(idle_engine)
        idle = time_per_call(idle_engine.process(), n, repeat)
        assert idle_engine.leaf() == "DriveOnLane"
        tr_engine = maker()
        _to_idle(tr_engine)
        trans = time_per_call(transition_cycle(tr_engine), max(100, n // 4), repeat)
        results[maker.name] = {"idle_best_us": idle[0], "idle_median_us": idle[1],
                               "transition_best_us": trans[0], "transition_median_us": trans[1]}
    ours = results[Ours.name]
    print()
    print(f"{'engine':<30} {'idle µs/cycle':>15} {'median':>9} {'transition µs':>15} {'median':>9} "
          f"{'idle ×ours':>11} {'trans ×ours':>12}")
    for name, r in results.items():
        print(f"{name:<30} {r['idle_best_us']:>15.2f} {r['idle_median_us']:>9.2f} {r['transition_best_us']:>15.2f} "
              f"{r['transition_median_us']:>9.2f} {r['idle_median_us'] / ours['idle_median_us']:>11.0f} "
              f"{r['transition_median_us'] / ours['transition_median_us']:>12.0f}")
    print("\n×ours: the peer's median over ours (how many times slower than our engine)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
