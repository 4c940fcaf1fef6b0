"""Shared fixtures: the DARPA files shipped as package data."""

from __future__ import annotations

from pathlib import Path

import pytest

from annieway_gym import DARPA_DIR

SAMPLE_RNDF = DARPA_DIR / "darpa_sample_rndf_rev1.5_gz.txt"
SAMPLE_RNDF_TABS = DARPA_DIR / "darpa_sample_rndf_stanford_copy.txt"
SAMPLE_MDF = DARPA_DIR / "darpa_sample_mdf_rev1.4.txt"
NQE_RNDF = DARPA_DIR / "nqe_rndf_2007-10-15.txt"
NQE_MDFS = {area: DARPA_DIR / f"nqe_area_{area}_mdf.txt" for area in ("a", "b1", "b2", "c")}

# Every RNDF/MDF pair in the shipped data (an MDF names its RNDF only loosely, so pairs are listed).
RNDF_MDF_PAIRS: list[tuple[Path, Path]] = [
    (SAMPLE_RNDF, SAMPLE_MDF),
    (SAMPLE_RNDF_TABS, SAMPLE_MDF),
    *[(NQE_RNDF, mdf) for mdf in NQE_MDFS.values()],
    (DARPA_DIR / "nqe_estop_rndf.txt", DARPA_DIR / "nqe_estop_30mph_mdf.txt"),
    (DARPA_DIR / "nqe_practice_area1_parking_rndf.txt", DARPA_DIR / "nqe_practice_area1_parking_mdf.txt"),
]


@pytest.fixture(scope="session")
def darpa_dir() -> Path:
    return DARPA_DIR
