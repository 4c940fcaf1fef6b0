"""``annieway statechart [--format mermaid|plantuml|dot] [--root NAME]``: draw the planner's state chart.

The diagram comes from the code (declared states and ``@reacts`` targets), so it is always current.
``--chart module:attr`` picks the chart (a Chart, or a function returning one); by default the
planner's chart (``fsm_baseline.chart:build_chart``). ``--docs-page`` writes ``docs/statechart.md``
(``make statechart-docs``); a test fails while the committed page differs from it.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from experiments.cli import UserError
from fsm_baseline.hsm.engine import Chart, ChartError
from fsm_baseline.hsm.render import FORMATS, render, render_docs_page

NAME = "statechart"
HELP = "draw the state chart (whole or one composite) as mermaid, PlantUML or dot"

# The planner's chart, drawn when --chart is not given.
DEFAULT_CHART = "fsm_baseline.chart:build_chart"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--format", choices=sorted(FORMATS), default="mermaid", help="diagram language")
    parser.add_argument("--root", metavar="NAME", help="draw only this composite and what is inside it (e.g. Drive)")
    parser.add_argument("--depth", type=int, metavar="N", help="collapse composites deeper than N levels")
    parser.add_argument("--chart", metavar="MODULE:ATTR",
                        help="the chart to draw: a Chart or a function returning one "
                             f"(default: {DEFAULT_CHART})")
    parser.add_argument("--docs-page", action="store_true",
                        help="write the markdown page of all composites' diagrams instead of one diagram")
    parser.add_argument("--out", type=Path, metavar="FILE", help="write to FILE instead of standard output")


def load_chart(ref: str) -> Chart:
    """The chart named by ``module:attr`` (attr may be a Chart or a callable returning one)."""
    module_name, sep, attr = ref.partition(":")
    if not sep or not module_name or not attr:
        raise UserError(f"--chart {ref!r}: expected MODULE:ATTR")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise UserError(f"--chart {ref!r}: cannot import {module_name} ({exc})") from None
    try:
        obj = getattr(module, attr)
    except AttributeError:
        raise UserError(f"--chart {ref!r}: {module_name} has no attribute {attr}") from None
    chart = obj() if callable(obj) and not isinstance(obj, Chart) else obj
    if not isinstance(chart, Chart):
        raise UserError(f"--chart {ref!r} is a {type(chart).__name__}, not a Chart")
    return chart


def default_chart() -> Chart:
    """The planner's chart (a broken import in its states is reported, not hidden)."""
    return load_chart(DEFAULT_CHART)


def run(args: argparse.Namespace) -> int:
    try:
        chart = load_chart(args.chart) if args.chart else default_chart()
        text = render_docs_page(chart) if args.docs_page else render(chart, args.format, args.root, args.depth)
    except (ChartError, ValueError) as exc:
        raise UserError(str(exc)) from None
    if args.out is None:
        print(text, end="")
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text, encoding="utf-8")
    return 0
