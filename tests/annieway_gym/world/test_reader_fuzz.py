"""Property tests of the RNDF/MDF readers on mutated real files.

Whatever is done to a shipped file (lines deleted, duplicated, swapped or cut, tokens replaced by
random text, numbers, ids, 'nan', 'inf', huge or negative values, stray comment markers, random
bytes), the readers return a model or raise their own error naming the file and a line of it:
never another exception, never a hang. Strict and lenient agree: lenient fails only where strict
does, and where strict accepts a file lenient returns the same model with no problems. A model
that comes back is consistent: every exit and checkpoint names a waypoint of the model.
"""

from __future__ import annotations

import tempfile
import warnings
from datetime import timedelta
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from annieway_gym import DARPA_DIR
from annieway_gym.world._lines import FormatError, count_lines
from annieway_gym.world.mdf import Mdf, MdfError, parse_mdf, read_mdf
from annieway_gym.world.rndf import Rndf, RndfError, parse_rndf, read_rndf
from tests.conftest import RNDF_MDF_PAIRS, SAMPLE_RNDF

RNDF_TEXTS = {p.name: p.read_text() for p in sorted(DARPA_DIR.glob("*rndf*.txt"))}
MDF_TEXTS = {m.name: m.read_text() for _, m in RNDF_MDF_PAIRS}
RNDF_OF_MDF = {m.name: read_rndf(r) for r, m in RNDF_MDF_PAIRS}

KEYWORDS = ["RNDF_name", "num_segments", "num_zones", "format_version", "creation_date", "segment",
            "num_lanes", "segment_name", "lane", "num_waypoints", "lane_width", "left_boundary",
            "right_boundary", "checkpoint", "stop", "exit", "end_lane", "end_segment", "zone", "num_spots",
            "zone_name", "perimeter", "num_perimeterpoints", "end_perimeter", "spot", "spot_width",
            "end_spot", "end_zone", "end_file", "MDF_name", "RNDF", "checkpoints", "num_checkpoints",
            "end_checkpoints", "speed_limits", "num_speed_limits", "end_speed_limits", "double_yellow"]
ODD_NUMBERS = ["nan", "NaN", "inf", "-inf", "Infinity", "1e309", "-1e309", "1e-400", "0", "-0", "-1", "+5",
               "9" * 30, "9" * 5000, "1_000", "0x10", "1.", ".5", "1e", "--1", "١٢", "²", "\u00a0", "38.8", "-77.2"]

_number = st.one_of(
    st.integers(min_value=-(10**40), max_value=10**40).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(ODD_NUMBERS),
)
ODD_DIGITS = ["²", "¹", "١", "٣", "𝟙", "Ⅻ", "½", "0", "-", "+", " ", "."]
_id_part = st.one_of(st.integers(min_value=-3, max_value=60).map(str),
                     st.sampled_from(["9" * 5000, "10" * 20, "01", "", "-0", "+1", "²", "1²", "١"]))
_id = st.lists(_id_part, min_size=1, max_size=4).map(".".join)
_token = st.one_of(
    _number,
    _id,
    st.sampled_from(KEYWORDS),
    st.text(min_size=0, max_size=12),
    st.sampled_from(["/*", "*/", "/*/", "/**/", "*", "/", "\t", "\r", "\x00", "\x0c", "\ufeff"]),
)


@st.composite
def mutated(draw: st.DrawFn, texts: dict[str, str]) -> tuple[str, str]:
    """(file name, its text after 1 to 4 random edits)."""
    name = draw(st.sampled_from(sorted(texts)))
    lines = texts[name].split("\n")
    for _ in range(draw(st.integers(min_value=1, max_value=4))):
        if not lines:
            lines = [""]
        # mostly a line with numbers or ids in it (most lines are), sometimes any line
        with_digits = [n for n, ln in enumerate(lines) if any(c.isdigit() for c in ln)]
        if with_digits and draw(st.booleans()):
            i = with_digits[draw(st.integers(min_value=0, max_value=len(with_digits) - 1))]
        else:
            i = draw(st.integers(min_value=0, max_value=len(lines) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "swap", "token", "insert_token", "new_line",
                                   "truncate", "comment", "bytes", "digit"]))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(min_value=0, max_value=len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op in ("token", "insert_token"):
            tokens = lines[i].split() or [""]
            k = draw(st.integers(min_value=0, max_value=len(tokens) - 1))
            new = draw(_token)
            if op == "token":
                tokens[k] = new
            else:
                tokens.insert(k, new)
            lines[i] = draw(st.sampled_from([" ", "\t", "  \t"])).join(tokens)
        elif op == "new_line":
            lines.insert(i, " ".join(draw(st.lists(_token, min_size=1, max_size=4))))
        elif op == "truncate":
            text = "\n".join(lines)
            lines = text[: draw(st.integers(min_value=0, max_value=len(text)))].split("\n")
        elif op == "comment":
            col = draw(st.integers(min_value=0, max_value=len(lines[i])))
            lines[i] = lines[i][:col] + draw(st.sampled_from(["/*", "*/", " /* x */ ", "/*/"])) + lines[i][col:]
        elif op == "bytes":
            col = draw(st.integers(min_value=0, max_value=len(lines[i])))
            junk = draw(st.binary(min_size=1, max_size=8)).decode("latin-1")
            lines[i] = lines[i][:col] + junk + lines[i][col:]
        else:  # one digit of the line becomes an odd digit, sign or separator
            digits = [c for c, ch in enumerate(lines[i]) if ch.isdigit()] or [0]
            col = digits[draw(st.integers(min_value=0, max_value=len(digits) - 1))]
            lines[i] = lines[i][:col] + draw(st.sampled_from(ODD_DIGITS)) + lines[i][col + 1:]
    return name, "\n".join(lines)


def _check_error(err: FormatError, source: str, text: str) -> None:
    assert err.source == source
    assert 0 <= err.line <= count_lines(text)
    assert str(err).startswith(f"{source}:{err.line}: ") and err.message


def _check_rndf_model(r: Rndf) -> None:
    for sid, seg in r.segments.items():
        assert seg.id == sid
        for lid, lane in seg.lanes.items():
            assert lane.id == (sid, lid) and lid > 0
            assert all(w.id[:2] == lane.id and r.waypoints[w.id] == w for w in lane.waypoints)
            assert lane.stops <= {w.id for w in lane.waypoints}
    for zid, zone in r.zones.items():
        assert zid not in r.segments
        assert all(p.id[:2] == (zid, 0) and r.waypoints[p.id] == p for p in zone.perimeter.points)
        for spot in zone.spots.values():
            assert len(spot.waypoints) == 2 and all(r.waypoints[w.id] == w for w in spot.waypoints)
    for e in r.exits:
        assert e.exit_id in r.waypoints and e.entry_id in r.waypoints
    assert all(w in r.waypoints for w in r.checkpoints.values())
    assert all(-90 <= w.lat_deg <= 90 and -180 <= w.lon_deg <= 180 for w in r.waypoints.values())


def _parse_rndf_both(text: str) -> None:
    source = "fuzz.rndf"
    strict_model: Rndf | None = None
    try:
        strict_model = parse_rndf(text, source=source, strict=True)
    except RndfError as err:
        _check_error(err, source, text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            lenient_model = parse_rndf(text, source=source, strict=False)
        except RndfError as err:
            _check_error(err, source, text)
            assert strict_model is None, "lenient mode failed where strict mode passed"
            return
    _check_rndf_model(lenient_model)
    if strict_model is not None:
        assert strict_model.problems == [] and lenient_model == strict_model
    else:
        assert lenient_model.problems  # strict raised for something lenient must have warned about


def _parse_mdf_both(name: str, text: str) -> None:
    source = "fuzz.mdf"
    for rndf in (None, RNDF_OF_MDF[name]):
        strict_model: Mdf | None = None
        try:
            strict_model = parse_mdf(text, source=source, rndf=rndf, strict=True)
        except MdfError as err:
            _check_error(err, source, text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                lenient_model = parse_mdf(text, source=source, rndf=rndf, strict=False)
            except MdfError as err:
                _check_error(err, source, text)
                assert strict_model is None, "lenient mode failed where strict mode passed"
                continue
        assert all(c >= 1 for c in lenient_model.checkpoints)
        assert len(lenient_model.checkpoint_lines) == len(lenient_model.checkpoints)
        if rndf is not None:
            assert all(c in rndf.checkpoints for c in lenient_model.checkpoints)
            assert set(lenient_model.speed_limits) <= set(rndf.segments) | set(rndf.zones)
        lenient_model.to_mission()
        if strict_model is not None:
            assert strict_model.problems == [] and lenient_model == strict_model
        else:
            assert lenient_model.problems


FUZZ = settings(max_examples=500, deadline=timedelta(seconds=5), suppress_health_check=[HealthCheck.too_slow],
                derandomize=True)
FUZZ_SLOW = settings(max_examples=20000, deadline=timedelta(seconds=5), suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.timeout(120)
@FUZZ
@given(mutated(RNDF_TEXTS))
def test_mutated_rndf_gives_model_or_rndf_error(case: tuple[str, str]) -> None:
    _parse_rndf_both(case[1])


@pytest.mark.timeout(120)
@FUZZ
@given(mutated(MDF_TEXTS))
def test_mutated_mdf_gives_model_or_mdf_error(case: tuple[str, str]) -> None:
    _parse_mdf_both(*case)


@pytest.mark.timeout(120)
@settings(FUZZ, max_examples=100)
@given(st.binary(max_size=64), st.integers(min_value=0, max_value=3000), st.booleans())
def test_random_bytes_in_a_file_on_disk(junk: bytes, where: int, strict: bool) -> None:
    data = SAMPLE_RNDF.read_bytes()
    where = min(where, len(data))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "junk.rndf"
        path.write_bytes(data[:where] + junk + data[where:])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                _check_rndf_model(read_rndf(path, strict=strict))
            except RndfError as err:
                assert err.source == str(path) and err.line >= 1
            try:
                read_mdf(path, strict=strict)  # an RNDF is no MDF: a clean MdfError at line 1
            except MdfError as err:
                assert err.source == str(path) and err.line >= 1


@pytest.mark.timeout(120)
@settings(FUZZ, max_examples=100)
@given(st.text(max_size=300))
def test_arbitrary_text(text: str) -> None:
    _parse_rndf_both(text)
    _parse_mdf_both(sorted(MDF_TEXTS)[0], text)


@pytest.mark.timeout(60)
def test_many_unclosed_comment_markers_are_linear() -> None:
    # 20 000 '/*' with no '*/': a comment regex that rescans to the end from each would be quadratic
    markers = " /*" * 20000
    text = RNDF_TEXTS[SAMPLE_RNDF.name]
    assert parse_rndf(text + markers) == parse_rndf(text)
    with pytest.raises(RndfError, match=r"^<rndf>:1: unexpected end of file, expected 'RNDF_name'"):
        parse_rndf(markers)
    with pytest.raises(MdfError, match=r"^<mdf>:3: unexpected end of file"):
        parse_mdf("\n\n" + markers)


@pytest.mark.slow
@pytest.mark.timeout(1800)
@FUZZ_SLOW
@given(mutated(RNDF_TEXTS))
def test_mutated_rndf_slow(case: tuple[str, str]) -> None:
    _parse_rndf_both(case[1])


@pytest.mark.slow
@pytest.mark.timeout(1800)
@FUZZ_SLOW
@given(mutated(MDF_TEXTS))
def test_mutated_mdf_slow(case: tuple[str, str]) -> None:
    _parse_mdf_both(*case)
