"""Small planning problems shared by the planning tests."""

from __future__ import annotations

import pytest
from shapely.geometry import Polygon, box

from annieway_gym.world.rndf import read_rndf
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.zone_map import ZoneMap, build_zone_map
from tests.conftest import SAMPLE_RNDF
from tests.fsm_baseline.planning.budgets import expansion_budget


@pytest.fixture(scope="session")
def params() -> ZonePlannerParams:
    """Default parameters, the search bounded by expansions instead of the wall clock."""
    return expansion_budget(ZonePlannerParams(), 20_000)


@pytest.fixture(scope="session")
def sample_zone() -> ZoneMap:
    return build_zone_map(read_rndf(SAMPLE_RNDF), 14)


@pytest.fixture()
def open_lot() -> Polygon:
    """A 40 m x 24 m lot."""
    return box(0.0, 0.0, 40.0, 24.0)
