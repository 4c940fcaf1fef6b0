"""The AnnieWAY state chart: every state of the paper (Figs. 4-9), assembled from the group modules."""

from __future__ import annotations

from functools import lru_cache

from fsm_baseline.hsm.engine import Chart


@lru_cache(maxsize=1)
def build_chart() -> Chart:
    """The chart (built once; machines share it)."""
    from fsm_baseline.states import drive, intersection, lane_change, recover, replan, top, zone  # noqa: F401

    return Chart(top.AnnieWay, error_state=top.Error, name="AnnieWAY")
