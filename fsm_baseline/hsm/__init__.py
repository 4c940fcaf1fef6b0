"""A domain-free hierarchical state machine engine with Boost.Statechart semantics, and its diagrams.

Declare states as classes (``engine.State``), their reactions with ``@reacts``, build a ``Chart``
once and run it in a ``Machine``; ``render`` draws any chart as mermaid, PlantUML or dot.
"""

from fsm_baseline.hsm.engine import (
    DISCARD,
    FORWARD,
    Chart,
    ChartError,
    Coverage,
    DeclaredTransition,
    ErrorRecord,
    Event,
    Machine,
    Outcome,
    ReentrantDispatchError,
    Result,
    State,
    Transit,
    TransitionRecord,
    UndeclaredTransitionError,
    reacts,
)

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
    "Transit",
    "TransitionRecord",
    "UndeclaredTransitionError",
    "reacts",
]
