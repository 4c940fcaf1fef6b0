"""The ``annieway`` command line: help, route, map, demo and the user-error path."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.cli import main
from tests.conftest import NQE_MDFS, NQE_RNDF, RNDF_MDF_PAIRS, SAMPLE_MDF, SAMPLE_RNDF


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_help_lists_the_subcommands() -> None:
    done = subprocess.run([sys.executable, "-m", "experiments.cli", "--help"], capture_output=True, text=True,
                          check=True)
    for name in ("demo", "map", "route"):
        assert name in done.stdout


@pytest.mark.parametrize(("rndf", "mdf"), RNDF_MDF_PAIRS, ids=lambda p: p.name)
def test_route_json_on_every_shipped_pair(capsys: pytest.CaptureFixture[str], rndf: Path, mdf: Path) -> None:
    code, out, err = run(capsys, "route", str(rndf), str(mdf), "--json")
    if "estop" in rndf.name:  # three unconnected lanes: a clear error, no traceback
        assert code == 2 and "unreachable" in err and "Traceback" not in err
        return
    assert code == 0, err
    data = json.loads(out)
    assert set(data) == {"checkpoints", "edges", "expected_time_s", "maneuvers"}
    assert len(data["maneuvers"]) == len(data["edges"]) > 0
    assert all(set(m) == {"edge", "maneuver"} for m in data["maneuvers"])
    assert data["expected_time_s"] > 0


def test_route_text_and_block(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "route", "nqe", "nqe-c")
    assert code == 0
    assert out.startswith("9 checkpoints, ") and "expected time" in out and "maneuvers:" in out
    code, plain, _ = run(capsys, "route", str(SAMPLE_RNDF), str(SAMPLE_MDF), "--json")
    first = json.loads(plain)["edges"][5]
    code, blocked, err = run(capsys, "route", str(SAMPLE_RNDF), str(SAMPLE_MDF), "--json", "--block", first)
    assert code in (0, 2)
    if code == 0:
        assert first not in json.loads(blocked)["edges"]
    code, _, err = run(capsys, "route", "sample", "sample-mdf", "--block", "9.9.9->1.1.1")
    assert code == 2 and "--block 9.9.9->1.1.1" in err


def test_map_writes_an_image(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "nqe.png"
    code, text, err = run(capsys, "map", str(NQE_RNDF), "--mdf", str(NQE_MDFS["b1"]), "--out", str(out))
    assert code == 0, err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert "route of" in text


def test_demo_prints_the_table(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, err = run(capsys, "demo", "--out", str(tmp_path), "--episodes", "0")  # the evaluation: slow test
    assert code == 0, err
    assert "NQE area A" in out and "NQE area C" in out
    assert (tmp_path / "nqe_area_a_route.png").exists()


def test_missing_file_is_one_error_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "route", str(tmp_path / "none.rndf"), str(SAMPLE_MDF))
    assert code == 2 and "none.rndf" in err and "does not exist" in err and "Traceback" not in err


def test_bad_rndf_names_file_and_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.rndf"
    text = SAMPLE_RNDF.read_text().replace("lane_width  12", "lane_width  twelve", 1)
    bad.write_text(text)
    code, _, err = run(capsys, "map", str(bad), "--out", str(tmp_path / "x.png"))
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if "twelve" in ln)
    assert code == 2 and f"bad.rndf:{line}:" in err and "lane_width" in err
    assert err.count("\n") == 1
