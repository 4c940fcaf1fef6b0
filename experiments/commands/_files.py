"""Resolving the map and mission files a command names."""

from __future__ import annotations

from pathlib import Path

from annieway_gym import DARPA_DIR
from experiments.cli import UserError

# Short names for the DARPA files shipped as package data.
SHIPPED = {
    "sample": "darpa_sample_rndf_rev1.5_gz.txt",
    "sample-mdf": "darpa_sample_mdf_rev1.4.txt",
    "nqe": "nqe_rndf_2007-10-15.txt",
    **{f"nqe-{a}": f"nqe_area_{a}_mdf.txt" for a in ("a", "b1", "b2", "c")},
}


def resolve(name: str, what: str) -> Path:
    """A path as given, or a shipped DARPA file by short name (``nqe``, ``nqe-a``, ``sample``...)."""
    path = Path(name)
    if path.exists():
        return path
    if name in SHIPPED:
        return DARPA_DIR / SHIPPED[name]
    if (DARPA_DIR / name).exists():
        return DARPA_DIR / name
    known = ", ".join(sorted(SHIPPED))
    raise UserError(f"{what} file '{name}' does not exist (shipped files by short name: {known})")
