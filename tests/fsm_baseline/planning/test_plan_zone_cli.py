from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.cli import main


def test_plan_zone_json_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "zone.png"
    assert main(["plan-zone", "sample", "14", "--spot", "14.2", "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["found"] is True
    assert data["length_m"] > 10.0
    assert data["direction_changes"] >= 1  # leaving the spot in reverse
    assert set(data) >= {"found", "length_m", "planning_time_s", "direction_changes"}
    assert out.stat().st_size > 1000


def test_plan_zone_unknown_ids_are_user_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan-zone", "sample", "14", "--spot", "14.9", "--out", str(tmp_path / "a.png")]) == 2
    assert "no spot 14.9" in capsys.readouterr().err
    assert main(["plan-zone", "sample", "99", "--spot", "99.1", "--out", str(tmp_path / "b.png")]) == 2
    assert "no zone 99" in capsys.readouterr().err
