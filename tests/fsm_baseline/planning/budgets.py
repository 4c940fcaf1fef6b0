"""Search budgets for tests: expansions, never the wall clock.

The planner's search stops after ``SearchParams.timeout_s`` of wall-clock time (5 s), a guard
for live use. On a loaded test machine that guard can end a search that would have found its
path, so tests run with the wall-clock budget off and a fixed expansion budget instead: the
outcome no longer depends on how fast the machine is.
"""

from __future__ import annotations

import math
from dataclasses import replace

from fsm_baseline.planning.params import ZonePlannerParams


def expansion_budget(params: ZonePlannerParams, max_expansions: int | None = None) -> ZonePlannerParams:
    """``params`` with the search's wall-clock budget off (``max_expansions`` kept or replaced)."""
    search = replace(params.search, timeout_s=math.inf,
                     max_expansions=params.search.max_expansions if max_expansions is None else max_expansions)
    return replace(params, search=search)
