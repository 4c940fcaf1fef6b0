"""Tests of the MDF reader: the shipped missions against their RNDFs, speed limits, bad input.

Expected checkpoint lists and speed limits were read off the files with
``tr -d '\\r' < FILE | sed 's#/\\*[^*]*\\*/##g' | awk ...`` (lines between ``checkpoints`` and
``end_checkpoints`` with one token; lines between ``speed_limits`` and ``end_speed_limits`` with
three), never from the reader.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from annieway_gym.types import Mission, SpeedLimit
from annieway_gym.world.mdf import (
    MPH_TO_MPS,
    Mdf,
    MdfError,
    MdfSpeedLimit,
    MdfWarning,
    check_mission,
    parse_mdf,
    read_mdf,
)
from annieway_gym.world.rndf import Rndf, read_rndf
from tests.conftest import NQE_MDFS, NQE_RNDF, RNDF_MDF_PAIRS, SAMPLE_MDF, SAMPLE_RNDF

MPH = 0.44704  # 1 mph in m/s (exact: 1609.344 m / 3600 s)


@pytest.fixture(scope="module")
def sample_rndf() -> Rndf:
    return read_rndf(SAMPLE_RNDF)


# --- every shipped pair ----------------------------------------------------------------------------
@pytest.mark.parametrize(("rndf_path", "mdf_path"), RNDF_MDF_PAIRS,
                         ids=[f"{r.stem}+{m.stem}" for r, m in RNDF_MDF_PAIRS])
def test_shipped_mdf_checks_against_its_rndf(rndf_path: Path, mdf_path: Path) -> None:
    rndf = read_rndf(rndf_path)
    mdf = read_mdf(mdf_path, rndf, strict=True)
    assert mdf.problems == []
    assert mdf.source == str(mdf_path)
    assert mdf.checkpoints and all(c in rndf.checkpoints for c in mdf.checkpoints)
    assert len(mdf.checkpoint_lines) == len(mdf.checkpoints)
    # the format gives every segment and zone a speed limit, and the shipped files do
    assert set(mdf.speed_limits) == set(rndf.segments) | set(rndf.zones)
    for sid, limit in mdf.speed_limits.items():
        assert limit.area_id == sid and 0 <= limit.min_mph <= 200 and 0 <= limit.max_mph <= 200


# (checkpoints as listed, number of speed limits), counted in the files with awk
EXPECTED: dict[str, tuple[list[int], int]] = {
    "darpa_sample_mdf_rev1.4.txt": ([1, 2, 3, 2, 3, 2, 3, 4, 2, 4, 2, 14, 5, 10, 17, 6, 7, 8], 14),
    "nqe_area_b1_mdf.txt": ([34, 3, 6, 14, 22, 42, 21, 8, 16, 23, 9, 19, 20, 5, 4], 44),
    "nqe_area_b2_mdf.txt": ([34, 3, 6, 14, 22, 44, 21, 8, 16, 23, 9, 19, 20, 5, 4], 44),
    "nqe_area_c_mdf.txt": ([32, 30, 32, 30, 32, 30, 32, 30, 31], 44),
    "nqe_estop_30mph_mdf.txt": ([1, 2, 3], 3),
    "nqe_practice_area1_parking_mdf.txt": ([3, 1], 3),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_known_checkpoints_and_limit_counts(name: str) -> None:
    mdf = read_mdf(SAMPLE_MDF.parent / name)
    checkpoints, n_limits = EXPECTED[name]
    assert mdf.checkpoints == checkpoints
    assert len(mdf.speed_limits) == n_limits


def test_nqe_area_a() -> None:
    mdf = read_mdf(NQE_MDFS["a"], read_rndf(NQE_RNDF))
    assert (mdf.name, mdf.rndf_name, mdf.format_version, mdf.creation_date) == (
        "nqe_a_mdf.txt", "nqe_rndf.txt", "1.0", "15-Oct-07")
    assert len(mdf.checkpoints) == 81
    assert sum(mdf.checkpoints) == 122  # awk: sum of the 81 listed ids
    assert mdf.checkpoints[:4] == [2, 1, 2, 1] and mdf.checkpoints[-1] == 2
    assert mdf.checkpoint_lines[0] == 7  # first id after 'num_checkpoints 81' on line 6
    assert sorted(mdf.speed_limits) == list(range(1, 45))
    assert mdf.speed_limits[3] == MdfSpeedLimit(3, 5.0, 5.0, mdf.speed_limits[3].line)
    assert mdf.speed_limits[5].min_mph == 10.0 and mdf.speed_limits[5].max_mph == 20.0


def test_sample_mdf_header_and_lines() -> None:
    mdf = read_mdf(SAMPLE_MDF)
    assert (mdf.name, mdf.rndf_name, mdf.format_version, mdf.creation_date) == (
        "Sample_MDF_Rev_1.4", "Sample_RNDF_Rev_1.4", "1.0", "30-Jan-07")
    assert mdf.checkpoint_lines[0] == 13 and mdf.checkpoint_lines[-1] == 30  # grep -n, CRLF file
    assert mdf.speed_limits[1] == MdfSpeedLimit(1, 10.0, 25.0, 34)
    assert mdf.speed_limits[2] == MdfSpeedLimit(2, 0.0, 20.0, 35)  # '/*undefined minimum speed*/'
    assert mdf.speed_limits[14] == MdfSpeedLimit(14, 5.0, 10.0, 47)


def test_team_generated_mdf_with_empty_names() -> None:
    mdf = read_mdf(NQE_MDFS["a"].parent / "nqe_estop_30mph_mdf.txt")
    assert (mdf.name, mdf.rndf_name, mdf.format_version) == ("", "", None)
    assert mdf.creation_date == "10/25/2007 6:30:28 PM"
    assert all((lim.min_mph, lim.max_mph) == (30.0, 30.0) for lim in mdf.speed_limits.values())


# --- speed limits: mph, 0 = undefined --------------------------------------------------------
def test_mph_to_mps_constant() -> None:
    assert MPH_TO_MPS == pytest.approx(1609.344 / 3600, abs=1e-12)


def test_sample_to_mission_converts_and_keeps_undefined() -> None:
    mission = read_mdf(SAMPLE_MDF).to_mission()
    assert isinstance(mission, Mission)
    assert mission.name == "Sample_MDF_Rev_1.4"
    assert mission.checkpoints == (1, 2, 3, 2, 3, 2, 3, 4, 2, 4, 2, 14, 5, 10, 17, 6, 7, 8)
    assert mission.speed_limits[2] == SpeedLimit(None, pytest.approx(20 * MPH))
    assert mission.speed_limits[2].min_mps is None
    assert mission.speed_limits[1] == SpeedLimit(pytest.approx(10 * MPH), pytest.approx(25 * MPH))
    assert mission.speed_limits[11].min_mps == mission.speed_limits[11].max_mps == pytest.approx(4.4704)
    assert len(mission.speed_limits) == 14


@pytest.mark.parametrize(("lo", "hi", "expected"), [
    (0, 0, SpeedLimit(None, None)),
    (0, 30, SpeedLimit(None, 30 * MPH)),
    (5, 0, SpeedLimit(5 * MPH, None)),
    (30, 30, SpeedLimit(30 * MPH, 30 * MPH)),
    (2.5, 7.5, SpeedLimit(2.5 * MPH, 7.5 * MPH)),
])
def test_speed_limit_to_mps(lo: float, hi: float, expected: SpeedLimit) -> None:
    got = MdfSpeedLimit(1, lo, hi).to_mps()
    for value, want in ((got.min_mps, expected.min_mps), (got.max_mps, expected.max_mps)):
        assert (value is None) == (want is None)
        if want is not None:
            assert value == pytest.approx(want)


# --- a small MDF for the sample RNDF, to mutate -------------------------------------------------
MINI = """\
MDF_name mini_mdf
RNDF Sample_RNDF_Rev_1.5
format_version 1.0
creation_date 1-Jan-07
checkpoints
num_checkpoints 3
7
12
1
end_checkpoints
speed_limits
num_speed_limits 3
2 0 20
14 5 10
1 10 0
end_speed_limits
end_file
"""
MINI_LINES = MINI.splitlines()
SRC = "mini.mdf"


def mutate(replace: dict[int, str] | None = None, insert: dict[int, str] | None = None,
           delete: tuple[int, ...] = ()) -> str:
    """MINI with 1-based lines replaced, text inserted before a line, or lines deleted."""
    out = []
    for n, line in enumerate(MINI_LINES, start=1):
        if insert and n in insert:
            out.append(insert[n])
        if n not in delete:
            out.append((replace or {}).get(n, line))
    return "\n".join(out) + "\n"


def test_mini_parses_and_checks(sample_rndf: Rndf) -> None:
    mdf = parse_mdf(MINI, source=SRC, rndf=sample_rndf)
    assert mdf.checkpoints == [7, 12, 1] and mdf.checkpoint_lines == [7, 8, 9]
    assert mdf.speed_limits == {2: MdfSpeedLimit(2, 0, 20, 13), 14: MdfSpeedLimit(14, 5, 10, 14),
                                1: MdfSpeedLimit(1, 10, 0, 15)}
    assert mdf.to_mission().speed_limits[1] == SpeedLimit(pytest.approx(10 * MPH), None)


def test_optional_headers_and_comments() -> None:
    text = mutate(delete=(3, 4), replace={7: "7 /* first */", 13: "2\t0 /* undefined */\t20"},
                  insert={5: "/* a\nmulti-line\ncomment */"})
    mdf = parse_mdf(text.replace("\n", "\r\n"), source=SRC)
    assert mdf.format_version is None and mdf.creation_date is None
    assert mdf.checkpoints == [7, 12, 1]
    assert mdf.checkpoint_lines == [8, 9, 10]  # two header lines gone, the comment adds three
    assert mdf.speed_limits[2] == MdfSpeedLimit(2, 0, 20, 14)


def test_rndf_name_keyword_variant() -> None:
    assert parse_mdf(mutate(replace={2: "RNDF_name x"})).rndf_name == "x"


ERRORS: list[tuple[str, str, int, str]] = [
    ("wrong_first_keyword", mutate(replace={1: "MDF mini"}), 1, "expected 'MDF_name', found 'MDF'"),
    ("missing_rndf", mutate(delete=(2,)), 2, "expected 'RNDF', found 'format_version'"),
    ("checkpoint_keyword", mutate(replace={5: "checkpoint"}), 5, "expected 'checkpoints', found 'checkpoint'"),
    ("num_checkpoints_text", mutate(replace={6: "num_checkpoints many"}), 6,
     "num_checkpoints must be a whole number, found 'many'"),
    ("checkpoint_text", mutate(replace={8: "twelve"}), 8, "checkpoint id must be a whole number, found 'twelve'"),
    ("checkpoint_zero", mutate(replace={8: "0"}), 8, "checkpoint id must be >= 1, found 0"),
    ("checkpoint_negative", mutate(replace={8: "-12"}), 8, "checkpoint id must be >= 1, found -12"),
    ("checkpoint_float", mutate(replace={8: "12.0"}), 8, "checkpoint id must be a whole number, found '12.0'"),
    ("two_checkpoints_one_line", mutate(replace={8: "12 1"}), 8, "a checkpoint line holds one checkpoint id"),
    ("limit_two_values", mutate(replace={13: "2 20"}), 13, "a speed limit is 'id min_mph max_mph', found 2 value(s)"),
    ("limit_bad_number", mutate(replace={13: "2 zero 20"}), 13, "minimum speed (mph) must be a number, found 'zero'"),
    ("limit_nan", mutate(replace={13: "2 0 nan"}), 13, "maximum speed (mph) must be a number, found 'nan'"),
    ("limit_negative", mutate(replace={13: "2 -5 20"}), 13, "minimum speed (mph) must be within [0.0, 200.0]"),
    ("limit_huge", mutate(replace={13: "2 0 1e300"}), 13, "maximum speed (mph) must be within [0.0, 200.0]"),
    ("limit_bad_id", mutate(replace={13: "2.1 0 20"}), 13,
     "speed limit segment/zone id must be a whole number, found '2.1'"),
    ("limit_min_above_max", mutate(replace={13: "2 30 20"}), 13, "minimum speed 30.0 mph exceeds maximum 20.0 mph"),
    ("num_checkpoints_mismatch", mutate(replace={6: "num_checkpoints 4"}), 6,
     "num_checkpoints says 4, the file lists 3"),
    ("num_limits_mismatch", mutate(replace={12: "num_speed_limits 2"}), 12,
     "num_speed_limits says 2, the file lists 3"),
    ("duplicate_limit", mutate(replace={15: "2 10 30"}), 15, "duplicate speed limit for id 2 (first on line 13)"),
    ("missing_end_checkpoints", mutate(delete=(10,)), 10, "checkpoint id must be a whole number, found 'speed_limits'"),
    ("missing_end_file", mutate(delete=(17,)), 16, "unexpected end of file, expected 'end_file'"),
    ("text_after_end_file", MINI + "1\n", 18, "unexpected '1' after 'end_file' (line 17)"),
    ("empty_file", "", 1, "unexpected end of file, expected 'MDF_name'"),
    ("unicode_digits", mutate(replace={8: "١٢"}), 8, "checkpoint id must be a whole number"),
]


@pytest.mark.parametrize(("text", "line", "message"), [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_error_names_file_line_and_expectation(text: str, line: int, message: str) -> None:
    with pytest.raises(MdfError) as info:
        parse_mdf(text, source=SRC)
    err = info.value
    assert type(err) is MdfError
    assert (err.source, err.line) == (SRC, line), str(err)
    assert message in err.message
    assert str(err).startswith(f"{SRC}:{line}: ")


def test_unknown_checkpoint_names_mdf_file_and_line(tmp_path: Path, sample_rndf: Rndf) -> None:
    path = tmp_path / "bad.mdf"
    path.write_text(mutate(replace={8: "99"}))
    for strict in (True, False):  # a mission never silently loses a checkpoint
        with pytest.raises(MdfError) as info:
            read_mdf(path, sample_rndf, strict=strict)
        assert (info.value.source, info.value.line) == (str(path), 8)
        assert f"checkpoint 99 is not defined in RNDF {SAMPLE_RNDF}" in info.value.message


def test_unknown_speed_limit_id_strict(sample_rndf: Rndf) -> None:
    with pytest.raises(MdfError) as info:
        parse_mdf(mutate(replace={14: "15 5 10"}), source=SRC, rndf=sample_rndf)
    assert info.value.line == 14
    assert "speed limit for id 15, which is no segment or zone of RNDF" in info.value.message


def test_unknown_speed_limit_id_lenient_dropped(sample_rndf: Rndf) -> None:
    with pytest.warns(MdfWarning, match=r"mini\.mdf:14: speed limit for id 15") as record:
        mdf = parse_mdf(mutate(replace={14: "15 5 10"}), source=SRC, rndf=sample_rndf, strict=False)
    assert sorted(mdf.speed_limits) == [1, 2]
    assert mdf.problems == [str(w.message) for w in record]


def test_missing_file_is_mdf_error(tmp_path: Path) -> None:
    path = tmp_path / "absent.mdf"
    with pytest.raises(MdfError) as info:
        read_mdf(path)
    assert type(info.value) is MdfError and not isinstance(info.value, OSError)
    assert info.value.source == str(path) and "cannot read file" in info.value.message


# --- lenient mode ---------------------------------------------------------------------------------
def test_lenient_counts_and_duplicates_warn_and_continue(sample_rndf: Rndf) -> None:
    text = mutate(replace={6: "num_checkpoints 9", 12: "num_speed_limits 7", 15: "2 10 30"})
    with pytest.warns(MdfWarning) as record:
        mdf = parse_mdf(text, source=SRC, rndf=sample_rndf, strict=False)
    assert [str(w.message) for w in record] == mdf.problems == [
        "mini.mdf:6: num_checkpoints says 9, the file lists 3",
        "mini.mdf:15: duplicate speed limit for id 2 (first on line 13)",
        "mini.mdf:12: num_speed_limits says 7, the file lists 3",
    ]
    assert mdf.checkpoints == [7, 12, 1]
    assert mdf.speed_limits == {2: MdfSpeedLimit(2, 0, 20, 13), 14: MdfSpeedLimit(14, 5, 10, 14)}


def test_lenient_min_above_max_kept() -> None:
    with pytest.warns(MdfWarning, match="exceeds maximum"):
        mdf = parse_mdf(mutate(replace={13: "2 30 20"}), strict=False)
    assert mdf.speed_limits[2].min_mph == 30.0


def test_lenient_still_raises_on_syntax() -> None:
    with pytest.raises(MdfError, match=r"mini\.mdf:13: minimum speed"):
        parse_mdf(mutate(replace={13: "2 fast 20"}), source=SRC, strict=False)


def test_lenient_clean_file_has_no_problems(sample_rndf: Rndf) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mdf = parse_mdf(MINI, rndf=sample_rndf, strict=False)
    assert mdf.problems == []


# --- check_mission on its own -------------------------------------------------------------------------
def test_check_mission_on_a_built_mdf(sample_rndf: Rndf) -> None:
    mdf = Mdf(name="m", rndf_name="r", source="built", checkpoints=[7, 17], speed_limits={})
    check_mission(mdf, sample_rndf)  # no line numbers: still checks
    mdf.checkpoints.append(18)
    with pytest.raises(MdfError, match=r"^built:0: checkpoint 18 is not defined"):
        check_mission(mdf, sample_rndf)


def test_check_mission_against_the_wrong_rndf() -> None:
    # NQE area B1 visits checkpoint 34, which the sample RNDF (checkpoints 1..17) lacks
    with pytest.raises(MdfError) as info:
        check_mission(read_mdf(NQE_MDFS["b1"]), read_rndf(SAMPLE_RNDF))
    assert (info.value.source, info.value.line) == (str(NQE_MDFS["b1"]), 7)
    assert "checkpoint 34 is not defined in RNDF" in info.value.message
    # area A only visits checkpoints 1 and 2, which exist there; its speed limits for 15..44 do not fit
    with pytest.raises(MdfError, match=r"nqe_area_a_mdf\.txt:105: speed limit for id 15, which is no segment"):
        check_mission(read_mdf(NQE_MDFS["a"]), read_rndf(SAMPLE_RNDF))
