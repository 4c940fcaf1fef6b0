"""Diagrams drawn from the code, the skeleton chart, the CLI command and the benchmark's conformance."""

from __future__ import annotations

import difflib
import re
from pathlib import Path

import pytest

from experiments.cli import main
from fsm_baseline.hsm.engine import Machine
from fsm_baseline.hsm.events import CycleClock, EvMovedWhilePaused, EvPause, EvProcess, EvRun
from fsm_baseline.hsm.render import DOC_CAPTIONS, DOC_ROOTS, render, render_docs_page
from fsm_baseline.hsm.skeleton import CHART, SkeletonWorld

PAPER_STATES = {
    "Pause", "Active", "Error", "Drive", "Intersection", "Zone", "Replan", "GlobalRecover", "Goal",
    "DriveStart", "DriveOnLane", "LaneChange", "DriveKTurn", "DriveStop", "DriveRecover",
    "LaneChangePrepare", "ChangeToLeftLane", "ChangeToRightLane", "ChangeToLeftOppositeLane",
    "DriveOnOppositeLane", "ChangeBackFromOppositeLane", "LaneChangeAbort", "LaneChangeRecover",
    "Reroute", "GetBackOnTrack",
    "IntersectionApproach", "IntersectionQueue", "IntersectionStop", "IntersectionWait", "IntersectionDriveInside",
    "IntersectionPrioDriveInside", "IntersectionPrioStop", "IntersectionPrioWait", "IntersectionRecover",
    "ZoneApproach", "ZoneEntering", "ZoneParking", "ZoneParked", "ZoneDriveToExit", "ZoneRecover",
}

EDGE = {
    "mermaid": r"^\s*(\w+) --> (\w+?)(?:_H)? : ",
    "plantuml": r"^(\w+) --> (\w+?)(?:\[H\*\])? : ",
    "dot": r"^\s*(\w+?)(?:__init)? -> (\w+?)(?:__init|__H)? \[label",
}


def test_skeleton_has_the_paper_states() -> None:
    assert PAPER_STATES <= set(CHART.states)
    assert 40 <= len(CHART.states) <= 50


@pytest.mark.parametrize("fmt", ["mermaid", "plantuml", "dot"])
def test_every_state_and_declared_transition_is_drawn(fmt: str) -> None:
    text = render(CHART, fmt)
    for name in CHART.states[1:]:
        assert re.search(rf"\b{name}\b", text), name
    drawn = {m.groups() for m in re.finditer(EDGE[fmt], text, re.M)}
    declared = {(t.source, t.target) for t in CHART.transitions if t.source != "Top"}
    declared |= {(top, "Error") for top in ("Pause", "Active", "Error")}  # the root's EvError reaction
    missing = {e for e in declared if e not in drawn}
    assert not missing
    assert len(drawn) >= len(declared)


@pytest.mark.parametrize("fmt", ["mermaid", "plantuml", "dot"])
def test_root_restricts_to_a_subtree(fmt: str) -> None:
    text = render(CHART, fmt, root="LaneChange")
    for name in CHART.subtree("LaneChange"):
        assert re.search(rf"\b{name}\b", text)
    for absent in ("IntersectionQueue", "ZoneParked", "Pause", "GlobalRecover"):
        assert not re.search(rf"\b{absent}\b", text)
    assert re.search(r"\bReplan\b", text)  # a target outside, drawn as a stub


def test_history_is_drawn_and_depth_collapses() -> None:
    top = render(CHART, "mermaid", depth=2)
    assert 'state "H*" as Active_H' in top and "Pause --> Active_H : EvRun" in top
    assert "DriveOnLane" not in top
    assert "Drive --> Intersection : EvProcess" in top  # lifted from DriveOnLane
    assert "Pause --> Active[H*] : EvRun" in render(CHART, "plantuml")
    assert "Active__H" in render(CHART, "dot")


def test_unknown_root_or_format_is_refused() -> None:
    with pytest.raises(ValueError):
        render(CHART, "svg")
    with pytest.raises(ValueError):
        render(CHART, "mermaid", root="DriveOnLane")  # a leaf


def test_docs_page_has_one_diagram_per_composite_and_is_deterministic() -> None:
    page = render_docs_page(CHART)
    assert page == render_docs_page(CHART)
    assert page.count("```mermaid") == len(DOC_ROOTS)
    for title in ("Main states", "Drive", "LaneChange", "Intersection", "Zone", "Replan"):
        assert f"## {title}\n" in page


def test_cli_statechart(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["statechart", "--chart", "fsm_baseline.hsm.skeleton:CHART", "--root", "Drive"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("stateDiagram-v2") and "DriveOnLane" in out and "ZoneParked" not in out
    target = tmp_path / "chart.dot"
    assert main(["statechart", "--format", "dot", "--chart", "fsm_baseline.hsm.skeleton:build_chart",
                 "--out", str(target)]) == 0
    assert target.read_text().startswith('digraph "Top"')
    assert main(["statechart", "--format", "plantuml"]) == 0  # default chart
    assert "@startuml" in capsys.readouterr().out
    assert main(["statechart", "--chart", "fsm_baseline.hsm.skeleton:CHART", "--docs-page"]) == 0
    assert "## Main states" in capsys.readouterr().out
    assert main(["statechart", "--chart", "fsm_baseline.hsm.skeleton:CHART", "--root", "Nowhere"]) == 2
    assert main(["statechart", "--chart", "no_such_module:CHART"]) == 2
    assert "error:" in capsys.readouterr().err


def test_skeleton_runs_the_paper_cycle_at_10_hz() -> None:
    w = SkeletonWorld()
    m = Machine(CHART, w)
    clock = CycleClock()
    m.initiate(clock.start_s)
    assert m.active_leaves() == ("PauseShortTerm",)
    m.process_event(EvRun(0.0))
    for ev in clock.until(1.0):
        m.process_event(ev)
    assert clock.cycle == 11 and m.now_s == pytest.approx(1.0)
    assert m.active_leaves() == ("DriveOnLane",)
    w.lane_change = True
    m.process_event(clock.tick())
    w.lane_change = False
    m.process_event(EvPause(1.2))
    m.process_event(EvRun(1.3))
    assert m.active_leaves() == ("LaneChangePrepare",)  # deep history
    m.process_event(EvPause(1.4))
    m.process_event(EvMovedWhilePaused(1.5, distance_m=3.0))
    m.process_event(EvRun(1.6))
    assert m.active_leaves() == ("DriveStart",)  # history discarded
    w.global_stuck = True
    m.process_event(EvProcess(1.7))  # DriveStart branches first (inner state wins)
    m.process_event(EvProcess(1.8))
    assert m.active_leaves() == ("GlobalRecover",)
    assert w.entries - w.exits == len(m.active_configuration())


def test_cycle_clock_rejects_bad_frequency() -> None:
    with pytest.raises(ValueError):
        CycleClock(0.0)
    assert CycleClock(20.0).period_s == pytest.approx(0.05)


def test_benchmark_peers_agree_with_the_engine() -> None:
    bench = pytest.importorskip("benchmarks.bench_hsm", reason="benchmark module not importable")
    pytest.importorskip("statemachine")
    pytest.importorskip("sismic")
    engines = [bench.Ours(), bench.PythonStatemachine(), bench.Sismic()]
    bench.check_conformance(engines)


def test_committed_statechart_page_is_current() -> None:
    """docs/statechart.md must be the page the code's chart gives (``make statechart-docs`` writes it)."""
    from experiments.commands.statechart import default_chart

    page = Path(__file__).resolve().parents[3] / "docs" / "statechart.md"
    assert page.exists(), "docs/statechart.md is missing: run `make statechart-docs` and commit it"
    committed = page.read_text(encoding="utf-8")
    current = render_docs_page(default_chart())
    if committed != current:
        diff = difflib.unified_diff(committed.splitlines(), current.splitlines(), "docs/statechart.md (committed)",
                                    "docs/statechart.md (from the code)", lineterm="", n=1)
        excerpt = "\n".join(list(diff)[:40])
        pytest.fail(f"docs/statechart.md is stale (it differs from the chart in the code): run `make statechart-docs`, "
                    f"then commit the page.\n{excerpt}", pytrace=False)


def test_docs_page_captions_every_figure() -> None:
    from experiments.commands.statechart import default_chart

    page = render_docs_page(default_chart())
    assert set(DOC_CAPTIONS) == set(DOC_ROOTS)
    for fig in range(4, 10):
        assert f"Paper Fig. {fig}." in page
    assert page.count("```mermaid") == len(DOC_ROOTS)


@pytest.mark.parametrize("root", [None, "Active", "Drive", "LaneChange", "Intersection", "Zone", "Replan"])
@pytest.mark.parametrize("fmt", ["mermaid", "plantuml", "dot"])
def test_real_chart_renders_every_composite(fmt: str, root: str | None) -> None:
    from fsm_baseline.chart import build_chart

    chart = build_chart()
    text = render(chart, fmt, root)
    for name in chart.subtree(root) if root else chart.states[1:]:
        assert re.search(rf"\b{name}\b", text), name
    if fmt == "mermaid":
        assert text.startswith("stateDiagram-v2\n") and "[*] --> " in text
        assert text.count("{") == text.count("}")
    elif fmt == "plantuml":
        assert text.startswith("@startuml\n") and text.endswith("@enduml\n")
    else:  # dot places a node in the first subgraph naming it: all are declared before any edge
        lines = text.splitlines()
        first_edge = next(i for i, line in enumerate(lines) if " -> " in line)
        declared = {m.group(1) for line in lines[:first_edge] if (m := re.match(r"\s*(\w+)( \[.*\])?;$", line))}
        used = {n for line in lines[first_edge:] if (m := re.match(r"\s*(\w+) -> (\w+)", line)) for n in m.groups()}
        assert used <= declared
        assert all(" -> " in line or line == "}" for line in lines[first_edge:])
