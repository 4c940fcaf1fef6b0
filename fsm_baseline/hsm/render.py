"""Diagrams of a chart drawn from its code: the declared states and ``@reacts(targets=...)`` edges.

Three formats (mermaid ``stateDiagram-v2``, PlantUML, Graphviz dot), for the whole chart or the
subtree under one composite (the paper's Figs. 4-9). The root's own reactions are drawn from each
top-level state (the root is never exited). A composite's diagram shows the transitions
that start inside it; targets outside it appear as dashed stubs. ``depth`` collapses deeper
composites into single boxes (their edges are lifted to the box). A transition into a composite
with deep history is drawn to its ``H*`` pseudo-state, because that is how the engine enters it.
Because diagrams come from the declarations, they cannot drift from the code.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from fsm_baseline.hsm.engine import Chart, DeclaredTransition, State

__all__ = ["DOC_CAPTIONS", "DOC_ROOTS", "FORMATS", "render", "render_docs_page", "to_dot", "to_mermaid", "to_plantuml"]

# The composites of the paper's figures, in figure order; "top" is the main states (Fig. 4).
DOC_ROOTS: tuple[str, ...] = ("top", "Drive", "LaneChange", "Replan", "Intersection", "Zone")

# One line per diagram of the docs page: the paper's figure and what the composite does.
DOC_CAPTIONS: dict[str, str] = {
    "top": "Paper Fig. 4. The planner starts in `Pause` (brakes on); the run signal enters `Active`, "
           "whose deep history (`H*`) resumes a paused mission where it stopped, unless the car was moved "
           "while paused; `Error` stops the car in a controlled way until a new mission is loaded. "
           "`Active`'s composites are collapsed here and drawn below.",
    "Drive": "Paper Fig. 5. Driving on lanes: `DriveStart` branches, `DriveOnLane` follows the lane with car "
             "following and watches the route ahead, `DriveStop` handles a stop line outside an intersection, "
             "`DriveKTurn` a scheduled K-turn, `DriveRecover` a lack of progress; off the route, `Drive` replans.",
    "LaneChange": "Paper Fig. 6. Changes to the left or right lane and overtaking on the oncoming lane (a change "
                  "there and back): `LaneChangePrepare` picks the lane and waits at the change point until the "
                  "check passes; acute danger aborts to a retreat onto the original lane and a retry.",
    "Replan": "Paper Fig. 7. `Reroute` marks the blocked edge and plans a new route from the current pose; "
              "`GetBackOnTrack` drives onto the new route with free navigation.",
    "Intersection": "Paper Fig. 8. Approach (queueing behind a vehicle), then by road type: on a yield road stop at "
                    "the line and wait for precedence (4-way stop) and the moving traffic check; on the priority "
                    "road drive through, or stop at the line of sight and wait for a gap; no progress: retry, "
                    "then replan around the blocked intersection.",
    "Zone": "Paper Fig. 9. Parking lots and obstacle fields: the states control the zone planner and watch its "
            "progress: enter, park in each spot and stand, drive to the exit; a checkpoint the planner cannot "
            "reach is skipped.",
}


@dataclass
class _Edge:
    source: str
    target: str
    label: str
    to_history: bool


@dataclass
class _View:
    """What one diagram shows: visible states, the expanded composites, stubs and edges."""

    chart: Chart
    root: type[State]
    tops: list[type[State]]
    expanded: set[type[State]] = field(default_factory=set)
    visible: set[type[State]] = field(default_factory=set)
    externals: list[str] = field(default_factory=list)
    edges: list[_Edge] = field(default_factory=list)

    def children(self, cls: type[State]) -> tuple[tuple[type[State], ...], ...]:
        return self.chart.info[cls].children

    def has_history(self, cls: type[State]) -> bool:
        return self.chart.info[cls].history and cls in self.expanded


def _view(chart: Chart, root: str | None, depth: int | None) -> _View:
    whole = root is None or root == chart.root.__name__ or root.lower() == "top"
    rcls = chart.root if whole else chart.resolve(root)  # type: ignore[arg-type]
    if not whole and not chart.info[rcls].is_composite:
        raise ValueError(f"{root} is not a composite state; diagrams are drawn for composites")
    base = len(chart.info[rcls].path)  # level of rcls's children is 1
    view = _View(chart, rcls, [])
    view.tops = [c for region in chart.info[rcls].children for c in region] if whole else [rcls]

    def visit(cls: type[State]) -> None:
        view.visible.add(cls)
        level = len(chart.info[cls].path) - base
        if chart.info[cls].is_composite and (depth is None or level < depth):
            view.expanded.add(cls)
            for region in chart.info[cls].children:
                for c in region:
                    visit(c)

    for top in view.tops:
        visit(top)

    def rep(cls: type[State]) -> type[State] | None:
        for anc in chart.info[cls].path:
            if anc in view.visible and anc not in view.expanded:
                return anc
        return cls if cls in view.visible else None

    _add_edges(view, rep)
    return view


def _add_edges(view: _View, rep: Callable[[type[State]], type[State] | None]) -> None:
    """The declared transitions as this view shows them: lifted to collapsed boxes, deduplicated."""
    chart = view.chart
    seen: set[tuple[str, str, str]] = set()
    events_seen: set[tuple[str, str, str]] = set()
    flat: list[tuple[DeclaredTransition, type[State]]] = []
    for t in chart.transitions:
        src_cls = chart.by_name[t.source]
        if src_cls is chart.root:  # the root never exits: its reactions apply from every top state
            flat.extend((t, top) for region in chart.info[src_cls].children for top in region)
        else:
            flat.append((t, src_cls))
    for t, src_cls in flat:
        tgt_cls = chart.by_name[t.target]
        src = rep(src_cls)
        if src is None:
            continue  # starts outside this diagram
        tgt = rep(tgt_cls)
        lifted = src is not src_cls or (tgt is not None and tgt is not tgt_cls)
        if tgt is None:
            tgt_name = t.target
            if tgt_name not in view.externals:
                view.externals.append(tgt_name)
        else:
            tgt_name = tgt.__name__
        if lifted and src.__name__ == tgt_name:
            continue  # internal to a collapsed composite
        label = t.event if lifted or not t.guard else f"{t.event} [{t.guard}]"
        key = (src.__name__, tgt_name, label)
        if key in seen or (lifted and (src.__name__, tgt_name, t.event) in events_seen):
            continue
        seen.add(key)
        events_seen.add((src.__name__, tgt_name, t.event))
        to_hist = tgt is tgt_cls and tgt is not None and view.has_history(tgt)
        view.edges.append(_Edge(src.__name__, tgt_name, label, to_hist))


# -- mermaid ---------------------------------------------------------------------------------------------


def _mermaid_label(text: str) -> str:
    return text.replace(":", " ").replace(";", ",").replace("#", "")


def to_mermaid(chart: Chart, root: str | None = None, depth: int | None = None) -> str:
    """A mermaid ``stateDiagram-v2`` of the chart or of the composite ``root``."""
    view = _view(chart, root, depth)
    out = ["stateDiagram-v2"]

    def block(cls: type[State], ind: str) -> None:
        name = cls.__name__
        if cls not in view.expanded:
            out.append(f"{ind}{name}")
            return
        out.append(f"{ind}state {name} {{")
        regions = view.children(cls)
        for r, region in enumerate(regions):
            if r:
                out.append(f"{ind}    --")
            if view.has_history(cls) and r == 0:
                out.append(f'{ind}    state "H*" as {name}_H')
            out.append(f"{ind}    [*] --> {chart.info[cls].initials[r].__name__}")
            for c in region:
                block(c, ind + "    ")
        out.append(f"{ind}}}")

    if view.root is chart.root:
        out.append(f"    [*] --> {chart.info[chart.root].initials[0].__name__}")
    for t in view.tops:
        block(t, "    ")
    for e in view.edges:
        tgt = f"{e.target}_H" if e.to_history else e.target
        out.append(f"    {e.source} --> {tgt} : {_mermaid_label(e.label)}")
    if view.externals:
        out.append("    classDef external stroke-dasharray: 5 5")
        out.extend(f"    class {name} external" for name in view.externals)
    return "\n".join(out) + "\n"


# -- PlantUML ---------------------------------------------------------------------------------------------


def to_plantuml(chart: Chart, root: str | None = None, depth: int | None = None) -> str:
    """A PlantUML state diagram of the chart or of the composite ``root``."""
    view = _view(chart, root, depth)
    out = ["@startuml", "hide empty description"]

    def block(cls: type[State], ind: str) -> None:
        name = cls.__name__
        if cls not in view.expanded:
            out.append(f"{ind}state {name}")
            return
        out.append(f"{ind}state {name} {{")
        for r, region in enumerate(view.children(cls)):
            if r:
                out.append(f"{ind}  --")
            out.append(f"{ind}  [*] --> {chart.info[cls].initials[r].__name__}")
            for c in region:
                block(c, ind + "  ")
        out.append(f"{ind}}}")

    if view.root is chart.root:
        out.append(f"[*] --> {chart.info[chart.root].initials[0].__name__}")
    for t in view.tops:
        block(t, "")
    out.extend(f"state {name} ##[dashed]" for name in view.externals)
    for e in view.edges:
        tgt = f"{e.target}[H*]" if e.to_history else e.target
        out.append(f"{e.source} --> {tgt} : {e.label}")
    out.append("@enduml")
    return "\n".join(out) + "\n"


# -- Graphviz dot ------------------------------------------------------------------------------------------


def _q(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def to_dot(chart: Chart, root: str | None = None, depth: int | None = None) -> str:
    """A Graphviz digraph: composites are clusters, each with an initial point (and H* if any).

    Every node is declared inside its cluster before any edge names it (dot puts a node in the
    first subgraph that mentions it); the initial and transition edges follow at the top level.
    """
    view = _view(chart, root, depth)
    out = [f"digraph {_q(view.root.__name__)} {{", "    compound=true;",
           '    node [shape=box, style="rounded", fontname="Helvetica"];',
           '    edge [fontname="Helvetica", fontsize=10];']
    initial_edges: list[str] = []

    def endpoint(cls: type[State]) -> str:
        return f"{cls.__name__}__init" if cls in view.expanded else cls.__name__

    def block(cls: type[State], ind: str) -> None:
        name = cls.__name__
        if cls not in view.expanded:
            out.append(f"{ind}{name};")
            return
        out.append(f"{ind}subgraph {_q('cluster_' + name)} {{")
        out.append(f"{ind}    label={_q(name)}; style=rounded;")
        if view.has_history(cls):
            out.append(f'{ind}    {name}__H [shape=circle, label="H*", width=0.3];')
        regions = view.children(cls)
        for r, region in enumerate(regions):
            sub = ind + "    "
            if len(regions) > 1:
                out.append(f"{sub}subgraph {_q(f'cluster_{name}_region{r}')} {{")
                out.append(f'{sub}    label=""; style=dashed;')
                sub += "    "
            init = f"{name}__init{r}" if r else f"{name}__init"
            out.append(f'{sub}{init} [shape=point, width=0.12, label=""];')
            initial_edges.append(f"    {init} -> {endpoint(chart.info[cls].initials[r])};")
            for c in region:
                block(c, sub)
            if len(regions) > 1:
                out.append(f"{sub[:-4]}}}")
        out.append(f"{ind}}}")

    if view.root is chart.root:
        out.append('    __start [shape=point, width=0.15, label=""];')
        initial_edges.append(f"    __start -> {endpoint(chart.info[chart.root].initials[0])};")
    for t in view.tops:
        block(t, "    ")
    out.extend(f'    {name} [style="rounded,dashed"];' for name in view.externals)
    out.extend(initial_edges)
    out.extend(_dot_edge(view, e) for e in view.edges)
    out.append("}")
    return "\n".join(out) + "\n"


def _dot_edge(view: _View, e: _Edge) -> str:
    """One edge; an end at a cluster goes to its initial point, clipped at the cluster (lhead/ltail).

    No clipping at a cluster that contains the other end (a composite's edge to its own substate
    or a substate's edge to its composite): dot cannot clip there.
    """
    chart = view.chart
    src_cls = chart.by_name[e.source]
    tgt_cls = chart.by_name.get(e.target)
    attrs = [f"label={_q(e.label)}"]

    def inside(inner: type[State] | None, outer: type[State]) -> bool:
        return inner is not None and inner in view.visible and outer in chart.info[inner].path

    src = e.source
    if src_cls in view.expanded:
        src = f"{e.source}__init"
        if not inside(tgt_cls, src_cls):
            attrs.append(f"ltail={_q('cluster_' + e.source)}")
    if e.to_history:
        tgt = f"{e.target}__H"
    elif tgt_cls in view.expanded:
        tgt = f"{e.target}__init"
        if not inside(src_cls, tgt_cls):
            attrs.append(f"lhead={_q('cluster_' + e.target)}")
    else:
        tgt = e.target
    return f"    {src} -> {tgt} [{', '.join(attrs)}];"


FORMATS: dict[str, Callable[[Chart, str | None, int | None], str]] = {
    "mermaid": to_mermaid,
    "plantuml": to_plantuml,
    "dot": to_dot,
}


def render(chart: Chart, fmt: str = "mermaid", root: str | None = None, depth: int | None = None) -> str:
    """The chart (or the composite ``root``) in ``fmt``: mermaid, plantuml or dot."""
    try:
        fn = FORMATS[fmt]
    except KeyError:
        raise ValueError(f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}") from None
    return fn(chart, root, depth)


def render_docs_page(chart: Chart, roots: Sequence[str] = DOC_ROOTS,
                     captions: Mapping[str, str] = DOC_CAPTIONS) -> str:
    """The markdown page of the chart's diagrams: the main states, then one per composite in ``roots``.

    Each diagram is preceded by its caption from ``captions`` (if any). Deterministic, so a test can
    compare it with the committed page and fail when it is stale.
    """
    lines = [
        f"# State chart: {chart.name}",
        "",
        "Generated from the code (`annieway statechart --docs-page`); do not edit by hand: regenerate it with "
        "`make statechart-docs`. `make test` fails while this page differs from the code.",
        "",
        f"{len(chart.states)} states, {len(chart.transitions)} declared transitions. A label `Event [guard]` is "
        "a declared reaction (`@reacts(Event, targets=((target, guard), ...))`); `EvProcess` is the 10 Hz "
        "cycle event. A composite's diagram shows the transitions that start inside it; dashed states lie "
        "outside it; `H*` marks deep history. What each state does: [planner.md](planner.md).",
        "",
    ]
    for root in roots:
        if root.lower() == "top":
            title, body = "Main states", to_mermaid(chart, None, depth=2)
        elif root in chart.by_name and chart.info[chart.by_name[root]].is_composite:
            title, body = root, to_mermaid(chart, root)
        else:
            continue
        lines += [f"## {title}", ""]
        if root in captions:
            lines += [captions[root], ""]
        lines += ["```mermaid", body.rstrip("\n"), "```", ""]
    return "\n".join(lines)
