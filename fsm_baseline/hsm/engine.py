"""A domain-free hierarchical state machine with Boost.Statechart semantics.

One class per state; a state reacts to an event type with a method marked ``@reacts(Ev, targets=...)``
that returns ``self.transit(T)``, ``self.forward()`` or ``self.discard()`` (``None`` means discard).
Reactions are searched from the innermost active state outwards; ``forward`` continues with the
parent, no reaction at all drops the event. Transitions are external: they exit every active state
below the innermost common context (a region of the least common proper ancestor) and re-enter
down to the target, so a self-transition exits and re-enters. A state instance lives exactly as long
as the state is active, so instance attributes are state-local storage.

Beyond Boost: every orthogonal region's leaf is offered the event (Boost stops at the first region
that consumes it), so each region reacts to the fixed-cycle event each cycle; the parent of an
orthogonal composite sees the event only if no region consumed it. Any exception raised by a
reaction, an entry or an exit action is caught, recorded and turned into a transition to the chart's
error state; it never propagates out of :meth:`Machine.process_event`.

The structure is fixed when a :class:`Chart` is built: paths, region indices, children and the
declared transitions are computed once; the context of each (source, target) pair is cached, so an
idle cycle is a short loop over the active states' reaction tables.
"""

from __future__ import annotations

import enum
import inspect
import math
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeAlias, TypeVar

__all__ = [
    "DISCARD",
    "FORWARD",
    "Chart",
    "ChartError",
    "Coverage",
    "DeclaredTransition",
    "ErrorRecord",
    "Event",
    "Machine",
    "Outcome",
    "ReentrantDispatchError",
    "Result",
    "State",
    "StateInfo",
    "Transit",
    "TransitionRecord",
    "UndeclaredTransitionError",
    "reacts",
]


# ---------------------------------------------------------------------------------------------
# Events and reaction results
# ---------------------------------------------------------------------------------------------


class Event:
    """Base of all events. ``time_s`` is the only clock the machine knows (no wall-clock reads)."""

    __slots__ = ("time_s",)

    def __init__(self, time_s: float = math.nan) -> None:
        self.time_s = time_s

    def __repr__(self) -> str:
        return f"{type(self).__name__}(time_s={self.time_s!r})"


class Outcome(enum.Enum):
    """The two non-transition results of a reaction."""

    FORWARD = "forward"
    DISCARD = "discard"


FORWARD = Outcome.FORWARD
DISCARD = Outcome.DISCARD


class Transit:
    """A requested external transition; made by :meth:`State.transit`, executed by the machine."""

    __slots__ = ("reason", "target")

    def __init__(self, target: type[State] | str, reason: str = "") -> None:
        self.target = target
        self.reason = reason

    def __repr__(self) -> str:
        name = self.target if isinstance(self.target, str) else self.target.__name__
        return f"Transit({name}, reason={self.reason!r})"


Result: TypeAlias = "Transit | Outcome | None"
TargetSpec: TypeAlias = "type[State] | str | tuple[type[State] | str, str]"
F = TypeVar("F", bound=Callable[..., Any])


class ChartError(ValueError):
    """The chart's declaration is inconsistent (found when the chart is built, not at run time)."""


class ReentrantDispatchError(RuntimeError):
    """``process_event`` was called from inside a reaction; use ``post_event`` instead."""


class UndeclaredTransitionError(RuntimeError):
    """A reaction transited to a target its ``@reacts(targets=...)`` does not declare."""


def reacts(*events: type[Event], targets: Iterable[TargetSpec] = ()) -> Callable[[F], F]:
    """Mark a method as the reaction of its state to ``events``.

    ``targets`` lists every state the reaction may transit to (a class, its name, or a
    ``(target, guard_label)`` pair); diagrams and coverage are built from these declarations, and a
    transit to an undeclared target is an error in a strict chart.
    """
    if not events:
        raise TypeError("@reacts needs at least one event type")
    specs = tuple(targets)

    def mark(fn: F) -> F:
        fn._hsm_reacts = (events, specs)  # type: ignore[attr-defined]
        return fn

    return mark


# ---------------------------------------------------------------------------------------------
# States
# ---------------------------------------------------------------------------------------------


class State:
    """Base of every state. Subclass it once per state.

    Structure (read from the class's own namespace, never inherited): ``parent`` (the enclosing
    state; a state class defined inside another state's body gets it implicitly), ``region``
    (index of the parent's orthogonal region, default 0), ``initial`` (the initial substate of a
    single-region composite) or ``regions`` (the initial substate of each orthogonal region), and
    ``history = "deep"``. Names or classes are accepted wherever a state is referred to.

    Behaviour (inherited through Python subclassing): ``@reacts`` methods, ``on_entry``/``on_exit``.
    """

    parent: ClassVar[type[State] | None] = None
    region: ClassVar[int] = 0
    initial: ClassVar[type[State] | str | None] = None
    regions: ClassVar[tuple[type[State] | str, ...]] = ()
    history: ClassVar[str | None] = None

    # Set by the machine on every activation.
    machine: Machine
    context: Any
    _hsm_parent: State | None
    _hsm_sub: list[State | None]
    _hsm_active: bool
    _hsm_skip_exit: bool

    _hsm_children: ClassVar[list[type[State]]]
    _hsm_rx: ClassVar[dict[type, _Reaction | None]]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._hsm_children = []
        own = cls.__dict__
        for value in list(own.values()):  # state classes defined in this body are its substates
            if (isinstance(value, type) and issubclass(value, State) and "parent" not in value.__dict__
                    and value.__qualname__ == f"{cls.__qualname__}.{value.__name__}"):
                value.parent = cls
                cls._hsm_children.append(value)
        parent = own.get("parent")
        if parent is not None:
            if not (isinstance(parent, type) and issubclass(parent, State)):
                raise ChartError(f"{cls.__name__}.parent must be a State class, got {parent!r}")
            parent._hsm_children.append(cls)

    # -- results --------------------------------------------------------------------------
    def transit(self, target: type[State] | str, reason: str = "") -> Transit:
        """Leave for ``target`` (external transition through the innermost common context)."""
        return Transit(target, reason)

    def forward(self) -> Outcome:
        """Let the enclosing state react to the event."""
        return FORWARD

    def discard(self) -> Outcome:
        """Consume the event without a transition."""
        return DISCARD

    # -- hooks ------------------------------------------------------------------------------
    def on_entry(self) -> None:
        """Entry action; state-local storage is initialised here. Must not transit (post instead)."""

    def on_exit(self) -> None:
        """Exit action; the instance is dropped afterwards."""

    # -- access -----------------------------------------------------------------------------
    def outer(self, cls: type[S]) -> S:
        """The active instance of the enclosing state ``cls`` (to reach its state-local storage)."""
        node: State | None = self._hsm_parent
        while node is not None:
            if type(node) is cls:
                return node
            node = node._hsm_parent
        raise LookupError(f"{cls.__name__} does not enclose {type(self).__name__}")

    def post_event(self, event: Event) -> None:
        """Queue an event; it is processed after the current one (no re-entrant dispatch)."""
        self.machine.post_event(event)

    def clear_history(self, cls: type[State] | str) -> None:
        """Forget the remembered configuration of ``cls`` and the composites inside it."""
        self.machine.clear_history(cls)

    @property
    def name(self) -> str:
        return type(self).__name__

    def __repr__(self) -> str:
        return f"<{type(self).__name__} state>"


S = TypeVar("S", bound=State)


@dataclass(frozen=True)
class _Reaction:
    fn: Callable[[State, Event], Result]
    targets: frozenset[type[State]]
    ordered: tuple[tuple[type[State], str], ...]  # (target, guard label) in declaration order


@dataclass(frozen=True)
class StateInfo:
    """The precomputed structure of one state."""

    cls: type[State]
    name: str
    parent: type[State] | None
    region: int
    path: tuple[type[State], ...]  # root .. this state
    children: tuple[tuple[type[State], ...], ...]  # per region, in declaration order
    initials: tuple[type[State], ...]  # per region
    history: bool

    @property
    def is_composite(self) -> bool:
        return bool(self.initials)

    @property
    def is_orthogonal(self) -> bool:
        return len(self.initials) > 1


@dataclass(frozen=True)
class DeclaredTransition:
    """An edge declared by ``@reacts(targets=...)``: what diagrams draw and coverage counts."""

    source: str
    event: str
    target: str
    guard: str = ""
    order: int = 0  # position among the reaction's targets (guards are tried in this order)


# ---------------------------------------------------------------------------------------------
# Chart: the precomputed, immutable definition
# ---------------------------------------------------------------------------------------------


def _source_key(cls: type) -> tuple[str, int]:
    """Where a class is defined (module, line): an order that does not depend on import order."""
    try:
        line = inspect.getsourcelines(cls)[1]
    except (OSError, TypeError):  # defined where no source is available (e.g. interactively)
        line = 0
    return (cls.__module__, line)


def _in_source_order(classes: list[type[State]]) -> list[type[State]]:
    """Substates in definition order, so charts (and their diagrams) are the same however the
    state modules happened to be imported."""
    return sorted(classes, key=_source_key)


class Chart:
    """The machine definition rooted at ``root``; built once, shared by any number of machines.

    ``root`` is the outermost state (Boost's state machine itself): entered on ``initiate`` and
    never exited. ``error_state`` is where exceptions send the machine; its ancestors must be
    single-region composites. ``strict`` makes a transit to an undeclared target an error.
    """

    def __init__(self, root: type[State], *, error_state: type[State] | str, strict: bool = True,
                 name: str | None = None) -> None:
        self.root = root
        self.name = name or root.__name__
        self.strict = strict
        self.info: dict[type[State], StateInfo] = {}
        self.by_name: dict[str, type[State]] = {}
        self._collect(root)
        self._build_info(root, None, (), 0)
        self.error_state = self.resolve(error_state)
        for anc in self.info[self.error_state].path[:-1]:
            if self.info[anc].is_orthogonal:
                raise ChartError(f"the error state {self.error_state.__name__} lies in an orthogonal region "
                                 f"of {anc.__name__}; put it under single-region composites")
        if self.error_state is root:
            raise ChartError("the error state cannot be the root")
        self.transitions: tuple[DeclaredTransition, ...] = self._build_reactions()
        self._contexts: dict[tuple[type[State], type[State]], tuple[type[State], int | None,
                                                                      tuple[type[State], ...]]] = {}
        for cls in self.info:  # warm the context cache for every declared edge
            for rx in {id(r): r for r in cls._hsm_rx.values() if r is not None}.values():
                for tgt in rx.targets:
                    self.context_of(cls, tgt)

    # -- construction ---------------------------------------------------------------------------
    def _collect(self, cls: type[State]) -> None:
        name = cls.__name__
        if name in self.by_name:
            raise ChartError(f"two states are named {name}; state names must be unique in a chart")
        self.by_name[name] = cls
        for child in _in_source_order(cls._hsm_children):
            self._collect(child)

    def resolve(self, ref: type[State] | str) -> type[State]:
        """The state class for a class or a name; ChartError if it is not in this chart."""
        if isinstance(ref, str):
            try:
                return self.by_name[ref]
            except KeyError:
                raise ChartError(f"no state named {ref!r} in chart {self.name}") from None
        if ref not in self.by_name.values() or self.by_name.get(ref.__name__) is not ref:
            raise ChartError(f"{getattr(ref, '__name__', ref)!r} is not a state of chart {self.name}")
        return ref

    def _build_info(self, cls: type[State], parent: type[State] | None, path: tuple[type[State], ...],
                    region: int) -> None:
        own = cls.__dict__
        path = (*path, cls)
        initial, regions = own.get("initial"), tuple(own.get("regions", ()))
        if initial is not None and regions:
            raise ChartError(f"{cls.__name__} declares both initial and regions")
        inits = tuple(self.resolve(r) for r in (regions or ((initial,) if initial is not None else ())))
        n = len(inits)
        kids = _in_source_order(cls._hsm_children)
        if kids and not n:
            raise ChartError(f"{cls.__name__} has substates but no initial (or regions)")
        by_region: list[list[type[State]]] = [[] for _ in range(n)]
        for kid in kids:
            r = kid.__dict__.get("region", 0)
            if not isinstance(r, int) or not 0 <= r < n:
                raise ChartError(f"{kid.__name__}.region={r!r} but {cls.__name__} has {n} region(s)")
            by_region[r].append(kid)
        for r, init in enumerate(inits):
            if init not in by_region[r]:
                raise ChartError(f"initial {init.__name__} of {cls.__name__} (region {r}) is not its substate there")
        hist = own.get("history")
        if hist not in (None, "deep"):
            raise ChartError(f"{cls.__name__}.history must be 'deep' or None, got {hist!r}")
        if hist and not n:
            raise ChartError(f"{cls.__name__} has history but no substates")
        self.info[cls] = StateInfo(cls, cls.__name__, parent, region, path, tuple(tuple(b) for b in by_region),
                                   inits, hist == "deep")
        for kid in kids:
            self._build_info(kid, cls, path, kid.__dict__.get("region", 0))

    def _build_reactions(self) -> tuple[DeclaredTransition, ...]:
        edges: list[DeclaredTransition] = []
        for cls in self.info:
            table: dict[type, _Reaction | None] = {}
            seen: dict[int, _Reaction] = {}
            for klass in reversed(cls.__mro__):  # base classes first, subclasses override
                for value in klass.__dict__.values():
                    mark = getattr(value, "_hsm_reacts", None)
                    if mark is None:
                        continue
                    events, specs = mark
                    if id(value) not in seen:
                        targets, guards = [], []
                        for spec in specs:
                            ref, guard = spec if isinstance(spec, tuple) else (spec, "")
                            tgt = self.resolve(ref)
                            if tgt is self.root:
                                raise ChartError(f"{cls.__name__}: the root cannot be a transition target")
                            targets.append(tgt)
                            guards.append(guard)
                        seen[id(value)] = _Reaction(value, frozenset(targets), tuple(zip(targets, guards, strict=True)))
                    for ev in events:
                        table[ev] = seen[id(value)]
            cls._hsm_rx = table
            for ev, rx in table.items():
                if rx is None:
                    continue
                for i, (tgt, guard) in enumerate(rx.ordered):
                    edges.append(DeclaredTransition(cls.__name__, ev.__name__, tgt.__name__, guard, i))
        return tuple(edges)

    # -- queries ----------------------------------------------------------------------------
    def context_of(self, source: type[State], target: type[State]) -> tuple[type[State], int | None,
                                                                           tuple[type[State], ...]]:
        """(common ancestor, region or None for all regions, entry path) of an external transition."""
        key = (source, target)
        hit = self._contexts.get(key)
        if hit is not None:
            return hit
        ps, pt = self.info[source].path, self.info[target].path
        if source is self.root:
            out: tuple[type[State], int | None, tuple[type[State], ...]] = (self.root, None, pt[1:])
        else:
            k, m = 0, min(len(ps), len(pt)) - 1
            while k + 1 < m and ps[k + 1] is pt[k + 1]:
                k += 1
            rs, rt = self.info[ps[k + 1]].region, self.info[pt[k + 1]].region
            out = (ps[k], rs if rs == rt else None, pt[k + 1:])
        self._contexts[key] = out
        return out

    def reaction(self, cls: type[State], event_type: type) -> _Reaction | None:
        """The reaction of ``cls`` to ``event_type`` (an event's base classes match too); cached."""
        table = cls._hsm_rx
        if event_type in table:
            return table[event_type]
        found = None
        for base in event_type.__mro__[1:]:
            if base in table and table[base] is not None:
                found = table[base]
                break
        table[event_type] = found
        return found

    @property
    def states(self) -> tuple[str, ...]:
        """All state names, root first, in declaration (document) order."""
        return tuple(info.name for info in self.info.values())

    def subtree(self, root: type[State] | str) -> tuple[str, ...]:
        """Names of ``root`` and every state inside it."""
        cls = self.resolve(root)
        return tuple(i.name for i in self.info.values() if cls in i.path)


# ---------------------------------------------------------------------------------------------
# Records: trace, errors, coverage
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ErrorRecord:
    """An exception the machine caught: where (state, phase), during which event, and the cause."""

    time_s: float
    event: str
    state: str
    phase: str  # "reaction", "entry", "exit" or "dispatch"
    exception: BaseException
    traceback: str

    @property
    def message(self) -> str:
        return f"{type(self.exception).__name__}: {self.exception}"


@dataclass(frozen=True)
class TransitionRecord:
    """One executed transition: why (event, reason) and what changed (exited, entered, in order)."""

    time_s: float
    event: str
    source: str
    target: str
    exited: tuple[str, ...]
    entered: tuple[str, ...]
    reason: str
    kind: str = "transition"  # "initiate", "transition" or "error"


@dataclass
class Coverage:
    """States entered and declared transitions taken over a run (merge across runs with ``update``)."""

    declared_states: tuple[str, ...]
    declared_transitions: frozenset[tuple[str, str, str]]
    state_entries: Counter[str] = field(default_factory=Counter)
    transitions: Counter[tuple[str, str, str]] = field(default_factory=Counter)  # (source, event, target)
    error_transitions: Counter[tuple[str, str]] = field(default_factory=Counter)  # (failing state, phase)

    @classmethod
    def for_chart(cls, chart: Chart) -> Coverage:
        return cls(chart.states, frozenset((t.source, t.event, t.target) for t in chart.transitions))

    def update(self, other: Coverage) -> None:
        self.state_entries.update(other.state_entries)
        self.transitions.update(other.transitions)
        self.error_transitions.update(other.error_transitions)

    @property
    def states_entered(self) -> frozenset[str]:
        return frozenset(s for s, n in self.state_entries.items() if n)

    @property
    def state_ratio(self) -> float:
        return len(self.states_entered & set(self.declared_states)) / max(1, len(self.declared_states))

    @property
    def transition_ratio(self) -> float:
        taken = {t for t, n in self.transitions.items() if n} & self.declared_transitions
        return len(taken) / max(1, len(self.declared_transitions))

    def unentered_states(self) -> tuple[str, ...]:
        return tuple(s for s in self.declared_states if not self.state_entries[s])

    def untaken_transitions(self) -> tuple[tuple[str, str, str], ...]:
        return tuple(sorted(t for t in self.declared_transitions if not self.transitions[t]))

    def undeclared_transitions(self) -> tuple[tuple[str, str, str], ...]:
        return tuple(sorted(t for t, n in self.transitions.items() if n and t not in self.declared_transitions))

    def summary(self) -> str:
        n_t = len(self.declared_transitions)
        taken = round(self.transition_ratio * n_t)
        return (f"states {len(self.states_entered & set(self.declared_states))}/{len(self.declared_states)}, "
                f"transitions {taken}/{n_t}, error transitions {sum(self.error_transitions.values())}")


class _Failure(Exception):
    """Internal: carries an ErrorRecord out of an entry action."""

    def __init__(self, record: ErrorRecord) -> None:
        super().__init__(record.message)
        self.record = record


# ---------------------------------------------------------------------------------------------
# Machine: one running instance of a chart
# ---------------------------------------------------------------------------------------------


class Machine:
    """A running chart. ``context`` is the shared data every state reaches as ``self.context``.

    ``process_event`` dispatches one event, then drains events posted meanwhile, and returns the
    transition records of that call. Exceptions from user code never escape it.
    """

    def __init__(self, chart: Chart, context: Any = None, *, trace_maxlen: int | None = 10_000,
                 error_maxlen: int = 100, max_posted_per_call: int = 1_000,
                 on_record: Callable[[TransitionRecord], None] | None = None) -> None:
        self.chart = chart
        self.context = context
        self.now_s = math.nan
        self.trace: deque[TransitionRecord] = deque(maxlen=trace_maxlen)
        self.errors: deque[ErrorRecord] = deque(maxlen=error_maxlen)
        self.coverage = Coverage.for_chart(chart)
        self.unhandled: Counter[str] = Counter()
        self.on_record = on_record
        self.max_posted_per_call = max_posted_per_call
        self._info = chart.info
        self._history: dict[type[State], frozenset[type[State]]] = {}
        self._queue: deque[Event] = deque()
        self._records: list[TransitionRecord] = []
        self._busy = False
        self._root: State | None = None
        self._chain: list[tuple[State, dict[type, _Reaction | None]]] | None = None

    # -- public API -------------------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return self._root is not None

    @property
    def last_error(self) -> ErrorRecord | None:
        return self.errors[-1] if self.errors else None

    def initiate(self, time_s: float = 0.0) -> tuple[TransitionRecord, ...]:
        """Enter the root and its initial configuration (Boost's ``initiate``); idempotent."""
        if self._root is not None:
            return ()
        if self._busy:
            raise ReentrantDispatchError("initiate() called from a reaction")
        self.now_s = time_s
        self._busy = True
        self._records = []
        try:
            entered: list[str] = []
            failure: ErrorRecord | None = None
            root = self._new(self.chart.root, None)
            self._root = root
            try:
                self._entry(root, "initiate", entered)
                self._enter_default(root, None, "initiate", entered)
            except _Failure as exc:
                failure = exc.record
            self._record(TransitionRecord(time_s, "initiate", "", self.chart.root.__name__, (), tuple(entered),
                                          "initiate", "initiate"))
            if failure is not None:
                self._to_error(failure)
            self._rebuild_chain()
            self._drain()
        finally:
            self._busy = False
        return tuple(self._records)

    def post_event(self, event: Event) -> None:
        """Queue ``event``; processed after the event being dispatched (or by the next call)."""
        self._queue.append(event)

    def process_event(self, event: Event) -> tuple[TransitionRecord, ...]:
        """Dispatch ``event`` (then the posted ones) and return this call's transition records."""
        if self._busy:
            raise ReentrantDispatchError("process_event() called from a reaction; use post_event()")
        if self._root is None:
            self.initiate(0.0 if event.time_s != event.time_s else event.time_s)
        self._busy = True
        if event.time_s == event.time_s:  # not NaN
            self.now_s = event.time_s
        if self._records:
            self._records = []
        try:
            chain = self._chain
            if chain is None:
                self._dispatch(event)
            else:  # the common case, inlined: a single chain of active states, leaf first
                evt = type(event)
                for inst, table in chain:
                    rx = table.get(evt, _MISS)
                    if rx is _MISS:
                        rx = self.chart.reaction(type(inst), evt)
                    if rx is None:
                        continue
                    try:
                        res = rx.fn(inst, event)
                    except Exception as exc:
                        self._fail(inst, "reaction", exc, event)
                        break
                    if res is None or res is DISCARD:
                        break
                    if res is FORWARD:
                        continue
                    self._result(inst, rx, res, event)
                    break
                else:
                    self.unhandled[evt.__name__] += 1
            if self._queue:
                self._drain()
        finally:
            self._busy = False
        return tuple(self._records) if self._records else ()

    def active_configuration(self) -> tuple[str, ...]:
        """Names of the active states (root excluded), outer before inner, regions in order."""
        return tuple(type(s).__name__ for s in self._walk() if s is not self._root)

    def active_leaves(self) -> tuple[str, ...]:
        """Names of the active innermost states, one per active region, in region order."""
        return tuple(type(s).__name__ for s in self._walk() if not s._hsm_sub)

    def is_in(self, state: type[State] | str) -> bool:
        cls = self.chart.resolve(state)
        return any(type(s) is cls for s in self._walk())

    def state(self, cls: type[S]) -> S:
        """The active instance of ``cls`` (Boost's ``state_cast``); LookupError if inactive."""
        for s in self._walk():
            if type(s) is cls:
                return s
        raise LookupError(f"{cls.__name__} is not active")

    def history_of(self, state: type[State] | str) -> tuple[str, ...] | None:
        """The remembered configuration of a deep-history composite (names), or None."""
        rec = self._history.get(self.chart.resolve(state))
        return None if rec is None else tuple(i.name for i in self._info.values() if i.cls in rec)

    def clear_history(self, state: type[State] | str) -> None:
        """Forget the history of ``state`` and of every composite inside it (Boost's clear_deep_history)."""
        cls = self.chart.resolve(state)
        for c in [c for c in self._history if cls in self._info[c].path]:
            del self._history[c]

    @property
    def cycle_trace(self) -> tuple[TransitionRecord, ...]:
        """The records of the last ``process_event``/``initiate`` call."""
        return tuple(self._records)

    # -- dispatch ------------------------------------------------------------------------------------
    def _drain(self) -> None:
        n = 0
        while self._queue:
            n += 1
            if n > self.max_posted_per_call:
                dropped = len(self._queue)
                self._queue.clear()
                leaf = self._deepest()
                self._fail(leaf, "dispatch", RuntimeError(
                    f"more than {self.max_posted_per_call} posted events in one call; {dropped} dropped"), None)
                return
            ev = self._queue.popleft()
            if ev.time_s == ev.time_s:
                self.now_s = ev.time_s
            self._dispatch(ev)

    def _dispatch(self, event: Event) -> None:
        assert self._root is not None
        if not self._offer(self._root, event, type(event)):
            self.unhandled[type(event).__name__] += 1

    def _offer(self, inst: State, event: Event, evt: type) -> bool:
        """Offer ``event`` to the subtree under ``inst``; True once consumed."""
        subs = inst._hsm_sub
        if subs:
            consumed = False
            for child in tuple(subs):
                if not inst._hsm_active:
                    return True
                if child is None or not child._hsm_active:
                    continue
                if self._offer(child, event, evt):
                    consumed = True
            if consumed or not inst._hsm_active:
                return True
        rx = self.chart.reaction(type(inst), evt)
        if rx is None:
            return False
        try:
            res = rx.fn(inst, event)
        except Exception as exc:
            self._fail(inst, "reaction", exc, event)
            return True
        if res is None or res is DISCARD:
            return True
        if res is FORWARD:
            return False
        self._result(inst, rx, res, event)
        return True

    def _result(self, inst: State, rx: _Reaction, res: object, event: Event) -> None:
        if type(res) is not Transit:
            self._fail(inst, "reaction", TypeError(
                f"{rx.fn.__qualname__} returned {res!r}; expected transit(), forward(), discard() or None"), event)
            return
        try:
            target = self.chart.resolve(res.target)
        except ChartError as exc:
            self._fail(inst, "reaction", exc, event)
            return
        if target is self.chart.root:
            self._fail(inst, "reaction", ChartError("the root cannot be a transition target"), event)
            return
        if self.chart.strict and target not in rx.targets:
            self._fail(inst, "reaction", UndeclaredTransitionError(
                f"{rx.fn.__qualname__} transited to {target.__name__}, which its @reacts(targets=...) "
                f"does not declare"), event)
            return
        self._execute(inst, target, event, res.reason)

    # -- transitions ---------------------------------------------------------------------------------
    def _execute(self, source: State, target: type[State], event: Event, reason: str) -> None:
        anc_cls, region, path = self.chart.context_of(type(source), target)
        anc: State = source
        while type(anc) is not anc_cls:
            anc = anc._hsm_parent  # type: ignore[assignment]
        ev_name = type(event).__name__
        exited: list[str] = []
        entered: list[str] = []
        subs = anc._hsm_sub
        failure: ErrorRecord | None = None
        for r in ((region,) if region is not None else reversed(range(len(subs)))):
            child = subs[r]
            if child is not None:
                failure = self._exit_tree(child, ev_name, exited, failure)
                subs[r] = None
        if failure is None:
            try:
                if region is None:  # every region of the context was exited: refill them in order
                    rp = self._info[path[0]].region
                    for r in range(len(subs)):
                        if r == rp:
                            self._enter_path(anc, path, ev_name, entered)
                        else:
                            self._enter_region(anc, r, None, ev_name, entered)
                else:
                    self._enter_path(anc, path, ev_name, entered)
            except _Failure as exc:
                failure = exc.record
        src, tgt = type(source).__name__, target.__name__
        self.coverage.transitions[(src, ev_name, tgt)] += 1
        self._record(TransitionRecord(self.now_s, ev_name, src, tgt, tuple(exited), tuple(entered), reason))
        if failure is not None:
            self._to_error(failure)
        self._rebuild_chain()

    def _fail(self, inst: State, phase: str, exc: BaseException, event: Event | None) -> None:
        rec = ErrorRecord(self.now_s, type(event).__name__ if event is not None else "", type(inst).__name__, phase,
                          exc, "".join(traceback.format_exception(exc)))
        self._to_error(rec)
        self._rebuild_chain()

    def _to_error(self, failure: ErrorRecord) -> None:
        """Exit every active state that does not enclose the error state, then enter it."""
        self.errors.append(failure)
        self.coverage.error_transitions[(failure.state, failure.phase)] += 1
        err_path = self._info[self.chart.error_state].path
        node = self._root
        assert node is not None
        depth = 1
        while depth < len(err_path) - 1:
            sub = node._hsm_sub[0] if node._hsm_sub else None
            if sub is None or type(sub) is not err_path[depth] or getattr(sub, "_hsm_skip_exit", False):
                break
            node = sub
            depth += 1
        exited: list[str] = []
        entered: list[str] = []
        subs = node._hsm_sub
        for r in reversed(range(len(subs))):
            child = subs[r]
            if child is not None:
                self._exit_tree(child, failure.event, exited, None, errors_ok=True)
                subs[r] = None
        try:
            self._enter_path(node, err_path[depth:], failure.event, entered)
        except _Failure as exc:  # the error state's own entry failed: keep it, record the cause
            self.errors.append(exc.record)
        self._record(TransitionRecord(self.now_s, failure.event, failure.state, self.chart.error_state.__name__,
                                      tuple(exited), tuple(entered), f"{failure.phase} failed: {failure.message}",
                                      "error"))

    def _exit_tree(self, inst: State, ev_name: str, exited: list[str], failure: ErrorRecord | None,
                   errors_ok: bool = False) -> ErrorRecord | None:
        """Exit ``inst`` and everything in it, innermost first, regions in reverse; remember history."""
        classes: list[type[State]] = []
        return self._exit_rec(inst, ev_name, exited, failure, classes, errors_ok)

    def _exit_rec(self, inst: State, ev_name: str, exited: list[str], failure: ErrorRecord | None,
                  classes: list[type[State]], errors_ok: bool) -> ErrorRecord | None:
        start = len(classes)
        subs = inst._hsm_sub
        for r in reversed(range(len(subs))):
            child = subs[r]
            if child is not None:
                failure = self._exit_rec(child, ev_name, exited, failure, classes, errors_ok)
        cls = type(inst)
        if self._info[cls].history:
            self._history[cls] = frozenset(classes[start:])
        if not inst._hsm_skip_exit:
            try:
                inst.on_exit()
            except Exception as exc:
                rec = ErrorRecord(self.now_s, ev_name, cls.__name__, "exit", exc,
                                  "".join(traceback.format_exception(exc)))
                if errors_ok:
                    self.errors.append(rec)
                elif failure is None:
                    failure = rec
                else:
                    self.errors.append(rec)
        inst._hsm_active = False
        inst._hsm_sub = []
        exited.append(cls.__name__)
        classes.append(cls)
        return failure

    def _new(self, cls: type[State], parent: State | None) -> State:
        inst = cls.__new__(cls)
        inst.machine = self
        inst.context = self.context
        inst._hsm_parent = parent
        n = len(self._info[cls].initials)
        inst._hsm_sub = [None] * n if n else []
        inst._hsm_active = True
        inst._hsm_skip_exit = False
        return inst

    def _entry(self, inst: State, ev_name: str, entered: list[str]) -> None:
        name = type(inst).__name__
        entered.append(name)
        self.coverage.state_entries[name] += 1
        try:
            inst.on_entry()
        except Exception as exc:
            inst._hsm_skip_exit = True  # like a constructor that threw: no destructor
            raise _Failure(ErrorRecord(self.now_s, ev_name, name, "entry", exc,
                                       "".join(traceback.format_exception(exc)))) from None

    def _enter_path(self, parent: State, path: tuple[type[State], ...], ev_name: str, entered: list[str]) -> None:
        """Enter ``path[0]`` under ``parent`` and on down to ``path[-1]``, then its default substates.

        Orthogonal states on the way enter their other regions by their initial substates, in region order.
        """
        cls = path[0]
        info = self._info[cls]
        inst = self._new(cls, parent)
        parent._hsm_sub[info.region] = inst
        self._entry(inst, ev_name, entered)
        if len(path) == 1:
            if info.initials:
                self._enter_default(inst, None, ev_name, entered)
            return
        nxt = self._info[path[1]].region
        for r in range(len(info.initials)):
            if r == nxt:
                self._enter_path(inst, path[1:], ev_name, entered)
            else:
                self._enter_region(inst, r, None, ev_name, entered)

    def _enter_default(self, inst: State, record: frozenset[type[State]] | None, ev_name: str,
                       entered: list[str]) -> None:
        cls = type(inst)
        if record is None and self._info[cls].history:
            record = self._history.get(cls)
        for r in range(len(self._info[cls].initials)):
            self._enter_region(inst, r, record, ev_name, entered)

    def _enter_region(self, parent: State, r: int, record: frozenset[type[State]] | None, ev_name: str,
                      entered: list[str]) -> None:
        info = self._info[type(parent)]
        child_cls = info.initials[r]
        if record is not None:
            for c in info.children[r]:
                if c in record:
                    child_cls = c
                    break
        inst = self._new(child_cls, parent)
        parent._hsm_sub[r] = inst
        self._entry(inst, ev_name, entered)
        if self._info[child_cls].initials:
            self._enter_default(inst, record, ev_name, entered)

    # -- helpers ---------------------------------------------------------------------------------------
    def _record(self, rec: TransitionRecord) -> None:
        self._records.append(rec)
        self.trace.append(rec)
        if self.on_record is not None:
            try:
                self.on_record(rec)
            except Exception as exc:  # a broken listener must not break the machine
                self.errors.append(ErrorRecord(rec.time_s, rec.event, rec.target, "listener", exc,
                                               "".join(traceback.format_exception(exc))))

    def _rebuild_chain(self) -> None:
        node = self._root
        chain: list[tuple[State, dict[type, _Reaction | None]]] = []
        while node is not None:
            chain.append((node, type(node)._hsm_rx))
            subs = node._hsm_sub
            if len(subs) > 1:
                self._chain = None
                return
            node = subs[0] if subs else None
        chain.reverse()
        self._chain = chain

    def _walk(self) -> Iterator[State]:
        """Active instances, pre-order (outer first, regions in order)."""
        stack: list[State | None] = [self._root]
        while stack:
            node = stack.pop()
            if node is None:
                continue
            yield node
            stack.extend(reversed(node._hsm_sub))

    def _deepest(self) -> State:
        node = self._root
        assert node is not None
        while node._hsm_sub and node._hsm_sub[0] is not None:
            node = node._hsm_sub[0]
        return node


_MISS: Any = object()
