"""Semantics of the HSM engine, checked against Boost.Statechart's rules on small charts.

Each chart logs entries and exits into a list, so the tests compare exact sequences.
"""

from __future__ import annotations

from typing import Any, ClassVar

import pytest

from fsm_baseline.hsm.engine import (
    Chart,
    ChartError,
    Event,
    Machine,
    ReentrantDispatchError,
    Result,
    State,
    UndeclaredTransitionError,
    reacts,
)


class Go(Event):
    __slots__ = ()


class Tick(Event):
    __slots__ = ()


class Boom(Event):
    __slots__ = ()


class Ctx:
    def __init__(self) -> None:
        self.log: list[str] = []
        self.flags: set[str] = set()
        self.seen: list[tuple[str, str]] = []


class Logged(State):
    context: Ctx

    def on_entry(self) -> None:
        self.context.log.append(f"+{self.name}")

    def on_exit(self) -> None:
        self.context.log.append(f"-{self.name}")


# -- chart A: nesting, LCA, forward, discard, history -------------------------------------------------------
#
# Root ─┬─ Off
#       ├─ On (deep history) ─┬─ A ─┬─ A1
#       │                     │     └─ A2
#       │                     └─ B
#       └─ Err


class Root(Logged):
    initial = "Off"


class Off(Logged):
    parent = Root

    @reacts(Go, targets=("On",))
    def go(self, ev: Go) -> Result:
        return self.transit(On, reason="go")


class On(Logged):
    parent = Root
    initial = "A"
    history = "deep"

    @reacts(Tick, targets=("B", "On", "A2", "Off"))
    def tick(self, ev: Tick) -> Result:
        f = self.context.flags
        self.context.seen.append(("On", "Tick"))
        if "on_to_b" in f:
            return self.transit(B)
        if "on_self" in f:
            return self.transit(On)
        if "on_to_a2" in f:
            return self.transit(A2)
        if "pause" in f:
            return self.transit(Off)
        return self.discard()


class A(Logged):
    parent = On
    initial = "A1"

    @reacts(Tick, targets=("A2",))
    def tick(self, ev: Tick) -> Result:
        self.context.seen.append(("A", "Tick"))
        if "a_to_a2" in self.context.flags:
            return self.transit(A2)
        return self.forward()


class A1(Logged):
    parent = A

    @reacts(Tick, targets=("A1", "B"))
    def tick(self, ev: Tick) -> Result:
        self.context.seen.append(("A1", "Tick"))
        f = self.context.flags
        if "self" in f:
            return self.transit(A1)
        if "a1_to_b" in f:
            return self.transit(B)
        if "a1_discard" in f:
            return self.discard()
        if "a1_none" in f:
            return None
        if "raise" in f:
            raise ValueError("broken sensor")
        if "undeclared" in f:
            return self.transit(Off)
        if "garbage" in f:
            return 42  # type: ignore[return-value]
        return self.forward()


class A2(Logged):
    parent = A


class B(Logged):
    parent = On

    @reacts(Go, targets=("A",))
    def go(self, ev: Go) -> Result:
        return self.transit(A)


class Err(Logged):
    parent = Root

    @reacts(Go, targets=("Off",))
    def go(self, ev: Go) -> Result:
        return self.transit(Off, reason="recover")


CHART_A = Chart(Root, error_state=Err)


def machine_a() -> tuple[Machine, Ctx]:
    ctx = Ctx()
    m = Machine(CHART_A, ctx)
    m.initiate(0.0)
    return m, ctx


def tick(m: Machine, ctx: Ctx, *flags: str, t: float = 1.0) -> list[str]:
    ctx.log.clear()
    ctx.seen.clear()
    ctx.flags = set(flags)
    m.process_event(Tick(t))
    ctx.flags = set()
    return list(ctx.log)


def test_initiate_enters_initial_substates_outer_first() -> None:
    ctx = Ctx()
    m = Machine(CHART_A, ctx)
    recs = m.initiate(0.0)
    assert ctx.log == ["+Root", "+Off"]
    assert m.active_configuration() == ("Off",)
    assert recs[0].kind == "initiate" and recs[0].entered == ("Root", "Off")
    ctx.log.clear()
    m.process_event(Go(0.1))
    assert ctx.log == ["-Off", "+On", "+A", "+A1"]
    assert m.active_configuration() == ("On", "A", "A1")
    assert m.active_leaves() == ("A1",)


# (flags, expected log, expected leaf): exit child->parent, enter parent->child, through the LCA
TRANSITIONS = [
    pytest.param(("self",), ["-A1", "+A1"], "A1", id="self-transition exits and re-enters"),
    pytest.param(("a1_to_b",), ["-A1", "-A", "+B"], "B", id="leaf to an uncle: LCA is On"),
    pytest.param(("a_to_a2",), ["-A1", "-A", "+A", "+A2"], "A2", id="composite to own substate is external"),
    pytest.param(("on_to_b",), ["-A1", "-A", "-On", "+On", "+B"], "B", id="composite to own child exits itself too"),
    pytest.param(("on_self",), ["-A1", "-A", "-On", "+On", "+A", "+A1"], "A1", id="composite self-transition"),
    pytest.param(("on_to_a2",), ["-A1", "-A", "-On", "+On", "+A", "+A2"], "A2", id="composite to a grandchild"),
    pytest.param((), [], "A1", id="forwarded to On, which discards"),
    pytest.param(("a1_discard",), [], "A1", id="discard"),
]


@pytest.mark.parametrize(("flags", "log", "leaf"), TRANSITIONS)
def test_external_transitions_follow_boost(flags: tuple[str, ...], log: list[str], leaf: str) -> None:
    m, ctx = machine_a()
    m.process_event(Go(0.0))
    assert tick(m, ctx, *flags) == log
    assert m.active_leaves() == (leaf,)


def test_forward_reaches_parent_and_discard_stops() -> None:
    m, ctx = machine_a()
    m.process_event(Go(0.0))
    tick(m, ctx)
    assert ctx.seen == [("A1", "Tick"), ("A", "Tick"), ("On", "Tick")]
    tick(m, ctx, "a1_discard")
    assert ctx.seen == [("A1", "Tick")]
    tick(m, ctx, "a1_none")  # None is a discard too
    assert ctx.seen == [("A1", "Tick")]


def test_unhandled_event_is_dropped_and_counted() -> None:
    m, ctx = machine_a()
    ctx.log.clear()
    assert m.process_event(Tick(0.5)) == ()  # Off has no Tick reaction, nor has Root
    assert ctx.log == [] and m.active_leaves() == ("Off",)
    assert m.unhandled["Tick"] == 1
    m.process_event(Boom(0.6))
    assert m.unhandled["Boom"] == 1


def test_deep_history_restores_after_pause_and_resume() -> None:
    m, ctx = machine_a()
    m.process_event(Go(0.0))
    tick(m, ctx, "a_to_a2")
    assert m.active_leaves() == ("A2",)
    tick(m, ctx, "pause")
    assert m.active_leaves() == ("Off",)
    assert m.history_of(On) == ("A", "A2")
    ctx.log.clear()
    m.process_event(Go(2.0))
    assert ctx.log == ["-Off", "+On", "+A", "+A2"]


def test_clear_history_then_resume_enters_initial() -> None:
    m, ctx = machine_a()
    m.process_event(Go(0.0))
    tick(m, ctx, "a1_to_b")
    tick(m, ctx, "pause")
    assert m.history_of("On") == ("B",)
    m.clear_history(On)
    assert m.history_of(On) is None
    m.process_event(Go(2.0))
    assert m.active_leaves() == ("A1",)


def test_explicit_target_inside_history_composite_wins_over_history() -> None:
    m, ctx = machine_a()
    m.process_event(Go(0.0))
    tick(m, ctx, "a1_to_b")
    tick(m, ctx, "pause")
    m.process_event(Go(1.0))  # resumes B
    m.process_event(Go(1.1))  # B -> A: A's initial, not history
    assert m.active_leaves() == ("A1",)


def test_exception_in_reaction_goes_to_error_and_machine_keeps_running() -> None:
    m, ctx = machine_a()
    m.process_event(Go(0.0))
    log = tick(m, ctx, "raise", t=3.0)
    assert log == ["-A1", "-A", "-On", "+Err"]
    assert m.active_leaves() == ("Err",)
    err = m.last_error
    assert err is not None and err.phase == "reaction" and err.state == "A1" and err.event == "Tick"
    assert isinstance(err.exception, ValueError) and "broken sensor" in err.message
    assert "ValueError" in err.traceback and err.time_s == 3.0
    rec = m.cycle_trace[-1]
    assert rec.kind == "error" and rec.target == "Err" and "broken sensor" in rec.reason
    m.process_event(Go(4.0))  # later events are processed
    assert m.active_leaves() == ("Off",)
    assert m.coverage.error_transitions[("A1", "reaction")] == 1


@pytest.mark.parametrize(("flag", "exc_type"), [("undeclared", UndeclaredTransitionError), ("garbage", TypeError)])
def test_bad_reaction_results_are_errors(flag: str, exc_type: type[Exception]) -> None:
    m, ctx = machine_a()
    m.process_event(Go(0.0))
    tick(m, ctx, flag)
    assert m.active_leaves() == ("Err",)
    assert m.last_error is not None and isinstance(m.last_error.exception, exc_type)


def test_non_strict_chart_allows_undeclared_targets() -> None:
    m = Machine(Chart(Root, error_state=Err, strict=False), Ctx())
    m.process_event(Go(0.0))
    m.context.flags = {"undeclared"}
    m.process_event(Tick(1.0))
    assert m.active_leaves() == ("Off",)
    assert m.coverage.undeclared_transitions() == (("A1", "Tick", "Off"),)


# -- entry / exit failures ------------------------------------------------------------------------------------


class FRoot(State):
    initial = "FIdle"


class FIdle(Logged):
    parent = FRoot
    fail_exit: ClassVar[bool] = False

    @reacts(Go, targets=("FBad",))
    def go(self, ev: Go) -> Result:
        return self.transit(FBad)

    def on_exit(self) -> None:
        super().on_exit()
        if FIdle.fail_exit:
            raise RuntimeError("exit failed")


class FBad(Logged):
    parent = FRoot
    initial = "FInner"
    fail_entry: ClassVar[bool] = True

    def on_entry(self) -> None:
        super().on_entry()
        if FBad.fail_entry:
            raise KeyError("entry failed")


class FInner(Logged):
    parent = FBad


class FErr(Logged):
    parent = FRoot

    @reacts(Go, targets=("FIdle",))
    def go(self, ev: Go) -> Result:
        return self.transit(FIdle)


CHART_F = Chart(FRoot, error_state=FErr)


def test_exception_in_entry_goes_to_error_without_exiting_the_failed_state() -> None:
    FBad.fail_entry, FIdle.fail_exit = True, False
    ctx = Ctx()
    m = Machine(CHART_F, ctx)
    m.initiate()
    ctx.log.clear()
    m.process_event(Go(1.0))
    # FBad's entry raised: FInner is never entered and FBad's exit is skipped (a constructor that threw)
    assert ctx.log == ["-FIdle", "+FBad", "+FErr"]
    assert m.active_leaves() == ("FErr",)
    assert m.last_error is not None and m.last_error.phase == "entry" and m.last_error.state == "FBad"
    m.process_event(Go(2.0))
    assert m.active_leaves() == ("FIdle",)


def test_exception_in_exit_goes_to_error() -> None:
    FBad.fail_entry, FIdle.fail_exit = False, True
    try:
        ctx = Ctx()
        m = Machine(CHART_F, ctx)
        m.initiate()
        m.process_event(Go(1.0))
        assert m.active_leaves() == ("FErr",)
        assert m.last_error is not None and m.last_error.phase == "exit" and m.last_error.state == "FIdle"
    finally:
        FBad.fail_entry, FIdle.fail_exit = True, False


# -- state-local storage, outer(), the event queue ---------------------------------------------------------------


class QRoot(State):
    initial = "Counter"


class Counter(State):
    parent = QRoot
    initial = "Inner"
    context: Ctx

    def on_entry(self) -> None:
        self.n = 0

    @reacts(Tick, targets=("Counter",))
    def tick(self, ev: Tick) -> Result:
        self.n += 1
        if "reset" in self.context.flags:
            return self.transit(Counter)
        return self.discard()


class Inner(State):
    parent = Counter
    context: Ctx

    @reacts(Go)
    def go(self, ev: Go) -> Result:
        self.context.seen.append(("go", str(self.outer(Counter).n)))
        if "post" in self.context.flags:
            self.post_event(Tick(ev.time_s))
            self.post_event(Boom(ev.time_s))
            self.context.seen.append(("posted", ",".join(self.machine.active_configuration())))
        if "reenter" in self.context.flags:
            self.machine.process_event(Tick(ev.time_s))
        return self.discard()

    @reacts(Boom)
    def boom(self, ev: Boom) -> Result:
        self.context.seen.append(("boom", str(self.outer(Counter).n)))
        return self.forward()


class QErr(State):
    parent = QRoot


CHART_Q = Chart(QRoot, error_state=QErr)


def test_state_local_storage_lives_with_the_activation() -> None:
    ctx = Ctx()
    m = Machine(CHART_Q, ctx)
    for _ in range(3):
        m.process_event(Tick(0.1))
    first = m.state(Counter)
    assert first.n == 3
    ctx.flags = {"reset"}
    m.process_event(Tick(0.2))  # n becomes 4 in the old instance, then the state is re-entered
    ctx.flags = set()
    assert m.state(Counter) is not first and m.state(Counter).n == 0
    assert m.state(Inner).outer(Counter) is m.state(Counter)
    with pytest.raises(LookupError):
        m.state(Counter).outer(Inner)


def test_posted_events_run_after_the_current_one_in_order() -> None:
    ctx = Ctx()
    m = Machine(CHART_Q, ctx)
    ctx.flags = {"post"}
    m.process_event(Go(1.0))
    # the posts are queued: Go finishes first, then Tick (n -> 1), then Boom sees n == 1
    assert ctx.seen == [("go", "0"), ("posted", "Counter,Inner"), ("boom", "1")]


def test_reentrant_process_event_is_refused() -> None:
    ctx = Ctx()
    m = Machine(CHART_Q, ctx)
    ctx.flags = {"reenter"}
    m.process_event(Go(1.0))
    assert m.active_leaves() == ("QErr",)
    assert m.last_error is not None and isinstance(m.last_error.exception, ReentrantDispatchError)


def test_runaway_posting_is_cut_off() -> None:
    class LRoot(State):
        initial = "Loop"

    class Loop(State):
        parent = LRoot

        @reacts(Tick)
        def tick(self, ev: Tick) -> Result:
            self.post_event(Tick(ev.time_s))
            return None

    class LErr(State):
        parent = LRoot

    m = Machine(Chart(LRoot, error_state=LErr), max_posted_per_call=50)
    m.process_event(Tick(0.0))
    assert m.active_leaves() == ("LErr",)
    assert m.last_error is not None and m.last_error.phase == "dispatch"


# -- orthogonal regions ------------------------------------------------------------------------------------------


class ORoot(Logged):
    initial = "Par"


class Par(Logged):
    parent = ORoot
    regions = ("Left1", "Right1")
    history = "deep"

    @reacts(Tick)
    def tick(self, ev: Tick) -> Result:
        self.context.seen.append(("Par", "Tick"))
        return None

    @reacts(Boom, targets=("OOther",))
    def boom(self, ev: Boom) -> Result:
        return self.transit(OOther)


class _Region(Logged):
    @reacts(Tick, targets=("Left2", "Right2", "OOther"))
    def tick(self, ev: Tick) -> Result:
        self.context.seen.append((self.name, "Tick"))
        f = self.context.flags
        if f"{self.name}->Left2" in f:
            return self.transit(Left2)
        if f"{self.name}->Right2" in f:
            return self.transit(Right2)
        if f"{self.name}->out" in f:
            return self.transit(OOther)
        if f"{self.name}:consume" in f:
            return None
        return self.forward()


class Left1(_Region):
    parent = Par


class Left2(_Region):
    parent = Par


class Right1(_Region):
    parent = Par
    region = 1


class Right2(_Region):
    parent = Par
    region = 1


class OOther(Logged):
    parent = ORoot

    @reacts(Go, targets=("Par", "Right2"))
    def go(self, ev: Go) -> Result:
        return self.transit(Right2 if "to_right2" in self.context.flags else Par)


class OErr(Logged):
    parent = ORoot


CHART_O = Chart(ORoot, error_state=OErr)


def machine_o() -> tuple[Machine, Ctx]:
    ctx = Ctx()
    m = Machine(CHART_O, ctx)
    m.initiate()
    return m, ctx


def test_orthogonal_regions_are_all_active_and_entered_in_region_order() -> None:
    m, ctx = machine_o()
    assert ctx.log == ["+ORoot", "+Par", "+Left1", "+Right1"]
    assert m.active_configuration() == ("Par", "Left1", "Right1")
    assert m.active_leaves() == ("Left1", "Right1")


def test_events_reach_every_region_and_the_parent_only_if_all_forward() -> None:
    m, ctx = machine_o()
    tick(m, ctx)
    assert ctx.seen == [("Left1", "Tick"), ("Right1", "Tick"), ("Par", "Tick")]
    tick(m, ctx, "Left1:consume")
    assert ctx.seen == [("Left1", "Tick"), ("Right1", "Tick")]


def test_transition_inside_one_region_leaves_the_other_alone() -> None:
    m, ctx = machine_o()
    assert tick(m, ctx, "Left1->Left2") == ["-Left1", "+Left2"]
    assert m.active_leaves() == ("Left2", "Right1")
    assert ctx.seen == [("Left1", "Tick"), ("Right1", "Tick")]  # Right1 still got it; Par did not


def test_leaving_the_orthogonal_state_exits_regions_in_reverse_and_stops_dispatch() -> None:
    m, ctx = machine_o()
    assert tick(m, ctx, "Left1->out") == ["-Right1", "-Left1", "-Par", "+OOther"]
    assert ctx.seen == [("Left1", "Tick")]  # Right1 was no longer active
    assert m.history_of(Par) == ("Left1", "Right1")


def test_orthogonal_history_and_entry_into_one_region() -> None:
    m, ctx = machine_o()
    tick(m, ctx, "Left1->Left2", "Right1->Right2")
    assert m.active_leaves() == ("Left2", "Right2")
    m.process_event(Boom(1.0))
    ctx.log.clear()
    m.process_event(Go(2.0))  # default entry of Par restores both regions
    assert ctx.log == ["-OOther", "+Par", "+Left2", "+Right2"]
    m.process_event(Boom(3.0))
    m.clear_history(Par)
    ctx.flags = {"to_right2"}
    ctx.log.clear()
    m.process_event(Go(4.0))  # explicit target in region 1: region 0 enters its initial first
    assert ctx.log == ["-OOther", "+Par", "+Left1", "+Right2"]


def test_cross_region_transition_reenters_both_regions() -> None:
    m, ctx = machine_o()
    assert tick(m, ctx, "Left1->Right2") == ["-Right1", "-Left1", "+Left1", "+Right2"]


# -- trace, coverage, chart validation ---------------------------------------------------------------------------


def test_trace_records_each_cycle_with_reason_and_time() -> None:
    m, _ = machine_a()
    recs = m.process_event(Go(5.0))
    assert len(recs) == 1
    r = recs[0]
    assert (r.time_s, r.event, r.source, r.target, r.reason, r.kind) == (5.0, "Go", "Off", "On", "go", "transition")
    assert r.exited == ("Off",) and r.entered == ("On", "A", "A1")
    assert m.process_event(Tick(5.1)) == ()  # idle cycle: no record
    assert m.cycle_trace == ()
    assert [x.kind for x in m.trace] == ["initiate", "transition"]


def test_coverage_counts_states_and_declared_transitions() -> None:
    m, ctx = machine_a()
    cov = m.coverage
    assert set(cov.declared_states) == set(CHART_A.states)
    assert ("Off", "Go", "On") in cov.declared_transitions
    m.process_event(Go(0.0))
    tick(m, ctx, "self")
    tick(m, ctx, "self")
    assert cov.transitions[("A1", "Tick", "A1")] == 2
    assert cov.state_entries["A1"] == 3
    assert "A2" in cov.unentered_states() and ("A1", "Tick", "B") in cov.untaken_transitions()
    assert 0 < cov.transition_ratio < 1 and 0 < cov.state_ratio < 1
    assert "states" in cov.summary()
    other = Machine(CHART_A, Ctx()).coverage
    other.update(cov)
    assert other.transitions[("A1", "Tick", "A1")] == 2


def test_on_record_listener_sees_every_record_and_cannot_break_the_machine() -> None:
    seen: list[str] = []

    def listener(rec: Any) -> None:
        seen.append(rec.target)
        raise RuntimeError("listener bug")

    m = Machine(CHART_A, Ctx(), on_record=listener)
    m.process_event(Go(0.0))
    assert seen == ["Root", "On"] and m.active_leaves() == ("A1",)


def test_process_event_initiates_lazily() -> None:
    m = Machine(CHART_A, Ctx())
    m.process_event(Go(0.0))
    assert m.started and m.active_leaves() == ("A1",)


def test_nested_class_declaration() -> None:
    class NRoot(State):
        initial = "NA"

        class NA(State):
            @reacts(Go, targets=("NB",))
            def go(self, ev: Go) -> Result:
                return self.transit("NB")

        class NB(State):
            pass

        class NErr(State):
            pass

    m = Machine(Chart(NRoot, error_state="NErr"))
    m.process_event(Go(0.0))
    assert m.active_leaves() == ("NB",)


def _chart_of(**attrs: Any) -> Chart:
    root = type("VRoot", (State,), dict(attrs))
    type("VErr", (State,), {"parent": root})
    return Chart(root, error_state="VErr")


@pytest.mark.parametrize(("attrs", "match"), [
    ({}, "substates but no initial"),
    ({"initial": "Nope"}, "no state named"),
    ({"initial": "VErr", "history": "shallow"}, "history must be"),
])
def test_chart_validation(attrs: dict[str, Any], match: str) -> None:
    with pytest.raises(ChartError, match=match):
        _chart_of(**attrs)


def test_duplicate_names_and_bad_targets_are_rejected() -> None:
    class DRoot(State):
        initial = "DA"

    class DA(State):
        parent = DRoot

        @reacts(Go, targets=("Missing",))
        def go(self, ev: Go) -> Result:
            return None

    class DErr(State):
        parent = DRoot

    with pytest.raises(ChartError, match="Missing"):
        Chart(DRoot, error_state=DErr)
