"""Tests of the RNDF reader: the shipped files, known places of the DARPA sample, bad input.

Expected counts are not taken from the reader: they were counted in the files themselves with
``tr -d '\\r' < FILE | sed 's#/\\*[^*]*\\*/##g' | awk ...`` (comments removed; none of the
shipped RNDFs has a comment spanning lines), counting lines whose first token is ``segment``,
``zone``, ``lane``, ``spot``, ``checkpoint``, ``stop``, ``exit`` (split by whether it lies between
``perimeter`` and ``end_perimeter``, and by whether its entry id has lane 0) and waypoint ids
``x.y.z`` (split into perimeter points ``x.0.z``, spot waypoints between ``spot``/``end_spot``
and lane waypoints).
"""

from __future__ import annotations

import dataclasses
import pickle
import warnings
from pathlib import Path

import pytest

from annieway_gym import DARPA_DIR
from annieway_gym.world.rndf import (
    BOUNDARY_TYPES,
    Rndf,
    RndfError,
    RndfWarning,
    Waypoint,
    format_id,
    parse_rndf,
    read_rndf,
)
from tests.conftest import NQE_RNDF, SAMPLE_RNDF, SAMPLE_RNDF_TABS

ALL_RNDFS = sorted(DARPA_DIR.glob("*rndf*.txt"))


# --- counting helpers (over the model) -------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Counts:
    segments: int
    zones: int
    lanes: int
    lane_waypoints: int
    perimeter_points: int
    spots: int
    spot_waypoints: int
    checkpoints: int
    stops: int
    lane_exits: int
    perimeter_exits: int
    exits_into_zones: int


def counts(r: Rndf) -> Counts:
    lanes = [ln for s in r.segments.values() for ln in s.lanes.values()]
    spots = [sp for z in r.zones.values() for sp in z.spots.values()]
    return Counts(
        segments=len(r.segments),
        zones=len(r.zones),
        lanes=len(lanes),
        lane_waypoints=sum(len(ln.waypoints) for ln in lanes),
        perimeter_points=sum(len(z.perimeter.points) for z in r.zones.values()),
        spots=len(spots),
        spot_waypoints=sum(len(sp.waypoints) for sp in spots),
        checkpoints=len(r.checkpoints),
        stops=len(r.stops()),
        lane_exits=sum(len(ln.exits) for ln in lanes),
        perimeter_exits=sum(len(z.perimeter.exits) for z in r.zones.values()),
        exits_into_zones=sum(1 for e in r.exits if e.entry_id[1] == 0),
    )


# Counted with grep/awk over each file (see the module docstring); never from the reader.
EXPECTED_COUNTS: dict[str, Counts] = {
    "darpa_sample_rndf_rev1.5_gz.txt": Counts(13, 1, 21, 146, 6, 6, 12, 17, 21, 48, 1, 1),
    # the tab-delimited copy: the same network plus 'stop 3.1.7' and 'stop 3.2.6'
    "darpa_sample_rndf_stanford_copy.txt": Counts(13, 1, 21, 146, 6, 6, 12, 17, 23, 48, 1, 1),
    "nqe_rndf_2007-10-15.txt": Counts(41, 3, 53, 337, 58, 5, 10, 39, 27, 93, 3, 22),
    "nqe_estop_rndf.txt": Counts(3, 0, 3, 6, 0, 0, 0, 3, 0, 0, 0, 0),
    "nqe_practice_area1_rndf.txt": Counts(2, 1, 2, 4, 6, 0, 0, 1, 0, 1, 1, 1),
    "nqe_practice_area1_parking_rndf.txt": Counts(2, 1, 2, 4, 6, 3, 6, 4, 0, 1, 1, 1),
}


@pytest.fixture(scope="module")
def sample() -> Rndf:
    return read_rndf(SAMPLE_RNDF)


# --- every shipped file ------------------------------------------------------------------------
def test_every_shipped_rndf_has_expected_counts() -> None:
    assert sorted(p.name for p in ALL_RNDFS) == sorted(EXPECTED_COUNTS)


@pytest.mark.parametrize("path", ALL_RNDFS, ids=lambda p: p.name)
def test_shipped_rndf_parses_strictly_with_known_counts(path: Path) -> None:
    r = read_rndf(path, strict=True)
    assert r.problems == []
    assert r.source == str(path)
    assert counts(r) == EXPECTED_COUNTS[path.name]
    c = EXPECTED_COUNTS[path.name]
    assert len(r.waypoints) == c.lane_waypoints + c.perimeter_points + c.spot_waypoints
    for exit_ in r.exits:  # every kept exit starts and ends at a waypoint of the model
        assert exit_.exit_id in r.waypoints
        assert exit_.entry_id in r.waypoints
    for cid, wid in r.checkpoints.items():
        assert cid >= 1 and wid in r.waypoints


def test_nqe_headers_and_zones() -> None:
    r = read_rndf(NQE_RNDF)
    assert (r.name, r.format_version, r.creation_date) == ("RNDF_NQE", "1.0", "October-15-2007")
    assert {z: (r.zones[z].name, len(r.zones[z].spots)) for z in r.zones} == {
        42: ("White_zone", 0), 43: ("Start_zone", 0), 44: ("Blue_zone", 5)}
    assert set(r.segments) == set(range(1, 42))


# --- known places of the DARPA sample -----------------------------------------------------------
def test_sample_header(sample: Rndf) -> None:
    assert sample.name == "Sample_RNDF_Rev_1.5"
    assert sample.format_version == "1.0"
    assert sample.creation_date == "29-Mar-07"
    assert sorted(sample.segments) == list(range(1, 14))
    assert sorted(sample.zones) == [14]


def test_sample_lane_1_1(sample: Rndf) -> None:
    seg = sample.segments[1]
    assert seg.name == "Michigan_Ave" and sorted(seg.lanes) == [1, 2]
    lane = sample.lane((1, 1))
    assert [w.id for w in lane.waypoints] == [(1, 1, 1), (1, 1, 2), (1, 1, 3), (1, 1, 4)]
    assert lane.waypoints[0] == Waypoint((1, 1, 1), 38.875413, -77.205045)
    assert lane.waypoints[3] == Waypoint((1, 1, 4), 38.875673, -77.201373)
    assert lane.width_ft == 12.0
    assert lane.width_m == pytest.approx(12 * 0.3048)
    assert lane.left_boundary == "double_yellow"
    assert lane.right_boundary == "broken_white"
    assert lane.exits == [] and lane.stops == set() and lane.checkpoints == {}


def test_sample_lane_1_2_exits(sample: Rndf) -> None:
    lane = sample.lane((1, 2))
    assert len(lane.waypoints) == 6
    assert lane.left_boundary == "broken_white" and lane.right_boundary is None
    assert [(e.exit_id, e.entry_id, e.line) for e in lane.exits] == [
        ((1, 2, 4), (3, 1, 1), 32), ((1, 2, 6), (4, 1, 1), 33)]  # grep -n


def test_sample_lane_2_1_stop_exit_checkpoint(sample: Rndf) -> None:
    lane = sample.lane((2, 1))
    assert sample.segments[2].name == "California_Drive"
    assert lane.width_ft is None and lane.left_boundary is None
    assert lane.stops == {(2, 1, 5)}
    assert [(e.exit_id, e.entry_id, e.line) for e in lane.exits] == [((2, 1, 5), (1, 2, 1), 49)]
    assert lane.checkpoints == {(2, 1, 2): 7}
    assert sample.checkpoints[7] == (2, 1, 2)


def test_sample_stops(sample: Rndf) -> None:
    # grep -n '^stop' darpa_sample_rndf_rev1.5_gz.txt
    expected = {"2.1.5", "3.1.3", "3.1.14", "3.2.10", "3.2.13", "4.1.4", "4.1.7", "4.2.4", "6.1.13",
                "8.1.2", "8.2.2", "9.1.2", "9.2.3", "10.1.5", "10.1.7", "10.2.2", "11.1.4", "12.1.2",
                "13.1.7", "13.1.9", "13.2.2"}
    assert {format_id(w) for w in sample.stops()} == expected


def test_sample_zone_14(sample: Rndf) -> None:
    zone = sample.zones[14]
    assert zone.name == "Central_Parking_Lot"
    assert [format_id(p.id) for p in zone.perimeter.points] == [f"14.0.{i}" for i in range(1, 7)]
    assert zone.perimeter.points[0] == Waypoint((14, 0, 1), 38.872271, -77.203339)
    assert [(e.exit_id, e.entry_id, e.line) for e in zone.perimeter.exits] == [((14, 0, 5), (11, 1, 1), 392)]
    assert sorted(zone.spots) == [1, 2, 3, 4, 5, 6]
    for k, spot in zone.spots.items():
        assert spot.id == (14, k)
        assert [w.id for w in spot.waypoints] == [(14, k, 1), (14, k, 2)]
        assert spot.width_ft == 16.0
        assert spot.checkpoint == ((14, k, 2), 11 + k)  # checkpoints 12..17 at the spot centres
        assert sample.checkpoints[11 + k] == (14, k, 2)
    assert zone.spots[1].waypoints[1] == Waypoint((14, 1, 2), 38.872103, -77.202971)


def test_sample_exit_into_zone_perimeter(sample: Rndf) -> None:
    lane = sample.lane((12, 1))
    assert [(e.exit_id, e.entry_id, e.line) for e in lane.exits] == [((12, 1, 2), (14, 0, 2), 335)]
    assert (12, 1, 2) in lane.stops
    into_zone = [e for e in sample.exits if e.entry_id[1] == 0]
    assert [(e.exit_id, e.entry_id) for e in into_zone] == [((12, 1, 2), (14, 0, 2))]
    assert sample.waypoints[(14, 0, 2)] == Waypoint((14, 0, 2), 38.872258, -77.202804)


def test_sample_checkpoint_ids(sample: Rndf) -> None:
    assert sorted(sample.checkpoints) == list(range(1, 18))


# --- whitespace and line-ending variants ---------------------------------------------------------
def _variants(text: str) -> dict[str, str]:
    lines = text.split("\n")
    return {
        "crlf": "\r\n".join(lines),
        "tabs": "\n".join("\t".join(ln.split(" ")) for ln in lines),
        "many_spaces": "\n".join("   ".join(ln.split()) for ln in lines),
        "trailing_tabs": "\n".join(ln + "\t\t" for ln in lines),
        "trailing_tabs_crlf": "\r\n".join(ln + "\t \t" for ln in lines),
        "leading_space": "\n".join(" \t" + ln for ln in lines),
        "no_final_newline": text.rstrip("\n"),
        "bom": "\ufeff" + text,
    }


@pytest.mark.parametrize("variant", list(_variants("")))
def test_whitespace_variants_give_identical_models(variant: str) -> None:
    text = SAMPLE_RNDF.read_text()
    expected = parse_rndf(text, source="s")
    got = parse_rndf(_variants(text)[variant], source="s")
    assert got == expected
    assert counts(got) == EXPECTED_COUNTS[SAMPLE_RNDF.name]


def test_crlf_file_equals_its_lf_copy() -> None:
    raw = NQE_RNDF.read_bytes()
    assert b"\r\n" in raw
    lf = raw.replace(b"\r\n", b"\n").decode()
    assert parse_rndf(raw.decode(), source="n") == parse_rndf(lf, source="n")


def test_bom_file_on_disk(tmp_path: Path) -> None:
    path = tmp_path / "bom.rndf"
    path.write_bytes(b"\xef\xbb\xbf" + SAMPLE_RNDF.read_bytes())
    assert counts(read_rndf(path)) == EXPECTED_COUNTS[SAMPLE_RNDF.name]


def test_stanford_copy_differs_only_by_two_stops() -> None:
    gz, tab = read_rndf(SAMPLE_RNDF), read_rndf(SAMPLE_RNDF_TABS)
    assert tab.stops() - gz.stops() == {(3, 1, 7), (3, 2, 6)}
    assert gz.stops() <= tab.stops()
    assert (tab.name, tab.creation_date) == ("Sample_RNDF.txt", "4/3/2007")
    assert tab.waypoints == gz.waypoints
    assert tab.checkpoints == gz.checkpoints
    assert sorted((e.exit_id, e.entry_id) for e in tab.exits) == sorted((e.exit_id, e.entry_id) for e in gz.exits)
    for sid, seg in gz.segments.items():
        other = tab.segments[sid]
        assert other.name == seg.name and other.lanes.keys() == seg.lanes.keys()
        for lid, lane in seg.lanes.items():
            o = other.lanes[lid]
            assert (o.waypoints, o.width_ft, o.left_boundary, o.right_boundary, o.checkpoints) == (
                lane.waypoints, lane.width_ft, lane.left_boundary, lane.right_boundary, lane.checkpoints)
    z_gz, z_tab = gz.zones[14], tab.zones[14]
    assert (z_tab.name, z_tab.perimeter.points, z_tab.spots) == (z_gz.name, z_gz.perimeter.points, z_gz.spots)


# --- a small complete RNDF to mutate ---------------------------------------------------------
MINI = """\
RNDF_name mini
num_segments 2
num_zones 1
format_version 1.0
creation_date 1-Jan-07
segment 1
num_lanes 1
segment_name A_St
lane 1.1
num_waypoints 3
lane_width 12
left_boundary double_yellow
checkpoint 1.1.3 1
stop 1.1.3
exit 1.1.3 2.1.1
exit 1.1.2 3.0.1
1.1.1 38.000000 -77.000000
1.1.2 38.001000 -77.000000
1.1.3 38.002000 -77.000000
end_lane
end_segment
segment 2
num_lanes 1
lane 2.1
num_waypoints 2
2.1.1 38.003000 -77.000000
2.1.2 38.004000 -77.000000
end_lane
end_segment
zone 3
num_spots 1
zone_name Lot
perimeter 3.0
num_perimeterpoints 3
exit 3.0.3 2.1.1
3.0.1 38.010000 -77.010000
3.0.2 38.010000 -77.000000
3.0.3 38.000000 -77.000000
end_perimeter
spot 3.1
spot_width 10
checkpoint 3.1.2 2
3.1.1 38.005000 -77.005000
3.1.2 38.005100 -77.005000
end_spot
end_zone
end_file
"""
MINI_LINES = MINI.splitlines()
SRC = "mini.rndf"


def mutate(replace: dict[int, str] | None = None, insert: dict[int, str] | None = None,
           delete: tuple[int, ...] = ()) -> str:
    """MINI with 1-based lines replaced, text inserted before a line, or lines deleted."""
    out = []
    for n, line in enumerate(MINI_LINES, start=1):
        if insert and n in insert:
            out.append(insert[n])
        if n in delete:
            continue
        out.append((replace or {}).get(n, line))
    if insert and len(MINI_LINES) + 1 in insert:
        out.append(insert[len(MINI_LINES) + 1])
    return "\n".join(out) + "\n"


def test_mini_parses() -> None:
    r = parse_rndf(MINI, source=SRC)
    assert counts(r) == Counts(2, 1, 2, 5, 3, 1, 2, 2, 1, 2, 1, 1)
    assert r.checkpoints == {1: (1, 1, 3), 2: (3, 1, 2)}
    assert [(e.exit_id, e.entry_id, e.line) for e in r.exits] == [
        ((1, 1, 3), (2, 1, 1), 15), ((1, 1, 2), (3, 0, 1), 16), ((3, 0, 3), (2, 1, 1), 35)]
    assert r.segments[1].name == "A_St" and r.zones[3].name == "Lot"
    assert r.zones[3].spots[1].width_ft == 10.0 and r.zones[3].spots[1].width_m == pytest.approx(3.048)


def test_all_boundary_types_accepted() -> None:
    for kind in BOUNDARY_TYPES:
        r = parse_rndf(mutate(replace={12: f"right_boundary {kind}"}))
        assert r.lane((1, 1)).right_boundary == kind


def test_optional_headers_may_be_absent() -> None:
    r = parse_rndf(mutate(delete=(4, 5, 8, 11, 12, 32, 41)))
    assert r.format_version is None and r.creation_date is None
    assert r.segments[1].name is None and r.zones[3].name is None
    assert r.lane((1, 1)).width_ft is None and r.lane((1, 1)).width_m is None
    assert r.zones[3].spots[1].width_ft is None


def test_float_lane_width_and_exponent_coordinates() -> None:
    r = parse_rndf(mutate(replace={11: "lane_width 11.5", 17: "1.1.1 3.8e1 -7.7E+01"}))
    assert r.lane((1, 1)).width_ft == 11.5
    assert r.waypoints[(1, 1, 1)] == Waypoint((1, 1, 1), 38.0, -77.0)


# --- comments ------------------------------------------------------------------------------------
def test_comments_mid_line_and_glued() -> None:
    r = parse_rndf(mutate(replace={9: "lane 1.1/*glued*/", 17: "1.1.1 /* mid */ 38.000000\t-77.000000 /*end*/",
                                   2: "num_segments/**/2"}))
    assert r == parse_rndf(MINI)


def test_multi_line_comment_keeps_line_numbers() -> None:
    # lines 17-18 become one comment spanning three lines; the waypoints stay on their lines
    text = mutate(replace={17: "1.1.1 38.000000 -77.000000 /* a comment", 18: "still the comment */ 1.1.2 38.001 -77.0",
                           19: "/* another\nmulti-line\ncomment */ 1.1.3 91.0 -77.0"})
    with pytest.raises(RndfError) as info:
        parse_rndf(text, source=SRC)
    assert info.value.line == 21  # line 19 plus the two lines the comment added
    assert "latitude must be within [-90.0, 90.0], found '91.0'" in info.value.message


def test_comment_can_hide_whole_blocks() -> None:
    text = mutate(insert={22: "/*", 30: "*/"},
                  replace={2: "num_segments 1", 15: "exit 1.1.3 1.1.1", 35: "exit 3.0.3 1.1.1"})
    r = parse_rndf(text)
    assert sorted(r.segments) == [1]
    assert r.lane((1, 1)).exits[0].entry_id == (1, 1, 1)


def test_slash_star_slash_does_not_close_a_comment() -> None:
    # '/*/' opens a comment that runs to the next '*/', swallowing 'bogus'
    assert parse_rndf(mutate(insert={6: "/*/ bogus\n*/"})).segments.keys() == {1, 2}


def test_unclosed_comment_after_end_file_is_harmless() -> None:
    assert parse_rndf(MINI + "/* trailing, never closed\nend_file\n") == parse_rndf(MINI)


def test_unclosed_comment_swallows_the_rest() -> None:
    with pytest.raises(RndfError) as info:
        parse_rndf(mutate(insert={20: "/* unclosed"}), source=SRC)
    assert "unexpected end of file" in info.value.message and "'end_lane'" in info.value.message
    assert info.value.line == 48  # the file's last line


# --- errors: file, line, what was expected -------------------------------------------------------
ERROR_CASES: list[tuple[str, str, int, str]] = [
    # (case id, text, line, substance of the message)
    ("wrong_first_keyword", mutate(replace={1: "RNDF mini"}), 1, "expected 'RNDF_name', found 'RNDF'"),
    ("wrong_keyword", mutate(replace={7: "num_lane 1"}), 7, "expected 'num_lanes', found 'num_lane'"),
    ("unknown_top_level", mutate(replace={22: "segmnet 2"}), 22, "expected 'segment', 'zone' or 'end_file'"),
    ("unknown_lane_field", mutate(replace={11: "lane_wdth 12"}), 11, "unknown lane field 'lane_wdth' in lane 1.1"),
    ("arity", mutate(replace={7: "num_lanes 1 2"}), 7, "'num_lanes' takes 1 value(s), found 2"),
    ("count_not_integer", mutate(replace={10: "num_waypoints three"}), 10,
     "num_waypoints must be a whole number, found 'three'"),
    ("count_negative", mutate(replace={10: "num_waypoints -3"}), 10, "num_waypoints must be >= 0, found -3"),
    ("count_underscore", mutate(replace={10: "num_waypoints 1_0"}), 10, "must be a whole number, found '1_0'"),
    ("bad_segment_id", mutate(replace={6: "segment 1.1"}), 6, "segment id must have the form M, found '1.1'"),
    ("bad_lane_id", mutate(replace={9: "lane 1"}), 9, "lane id must have the form M.N, found '1'"),
    ("bad_waypoint_id", mutate(replace={17: "1.1.x 38.0 -77.0"}), 17, "waypoint id must have the form M.N.P"),
    ("unicode_digit_id", mutate(replace={22: "segment ²"}), 22, "segment id must have the form M, found '²'"),
    ("huge_id", mutate(replace={22: "segment " + "9" * 5000}), 22, "segment id must have the form M"),
    ("segment_zero", mutate(replace={6: "segment 0"}), 6, "positive numbers, found '0'"),
    ("lane_zero", mutate(replace={9: "lane 1.0"}), 9, "lane id must have the form M.N of positive numbers"),
    ("waypoint_zero", mutate(replace={17: "1.1.0 38.0 -77.0"}), 17, "of positive numbers, found '1.1.0'"),
    ("lane_not_in_segment", mutate(replace={9: "lane 2.1"}), 9, "lane 2.1 is not in segment 1"),
    ("waypoint_of_other_lane", mutate(replace={18: "1.2.2 38.001 -77.0"}), 18, "waypoint 1.2.2 does not belong to 1.1"),
    ("lat_out_of_range", mutate(replace={18: "1.1.2 90.5 -77.0"}), 18, "latitude must be within [-90.0, 90.0]"),
    ("lon_out_of_range", mutate(replace={18: "1.1.2 38.0 -180.01"}), 18, "longitude must be within [-180.0, 180.0]"),
    ("lat_nan", mutate(replace={18: "1.1.2 nan -77.0"}), 18, "latitude must be a number, found 'nan'"),
    ("lat_inf", mutate(replace={18: "1.1.2 inf -77.0"}), 18, "latitude must be a number, found 'inf'"),
    ("lat_overflow", mutate(replace={18: "1.1.2 1e999 -77.0"}), 18, "latitude must be within"),
    ("lat_text", mutate(replace={18: "1.1.2 north -77.0"}), 18, "latitude must be a number, found 'north'"),
    ("waypoint_missing_lon", mutate(replace={18: "1.1.2 38.0"}), 18, "'1.1.2' takes 2 value(s), found 1"),
    ("unknown_boundary", mutate(replace={12: "left_boundary dotted_pink"}), 12,
     "left_boundary must be one of double_yellow, solid_yellow, solid_white, broken_white, found 'dotted_pink'"),
    ("negative_lane_width", mutate(replace={11: "lane_width -1"}), 11, "lane_width must be within [0.0, 1000.0]"),
    ("checkpoint_id_zero", mutate(replace={13: "checkpoint 1.1.3 0"}), 13, "checkpoint id must be >= 1, found 0"),
    ("spot_one_waypoint", mutate(delete=(44,)), 40, "spot 3.1 must have exactly 2 waypoints, found 1"),
    ("spot_three_waypoints", mutate(insert={45: "3.1.3 38.0052 -77.005"}), 40,
     "spot 3.1 must have exactly 2 waypoints, found 3"),
    ("spot_of_other_zone", mutate(replace={40: "spot 4.1"}), 40, "spot 4.1 is not a spot of zone 3"),
    ("perimeter_id", mutate(replace={33: "perimeter 3.1"}), 33, "perimeter of zone 3 must be 3.0, found '3.1'"),
    ("perimeter_point_of_other_zone", mutate(replace={37: "4.0.2 38.01 -77.0"}), 37,
     "perimeter point 4.0.2 does not belong to 3.0"),
    ("unknown_perimeter_field", mutate(replace={35: "entry 3.0.3 2.1.1"}), 35, "unknown perimeter field 'entry'"),
    ("unknown_spot_field", mutate(replace={41: "spot_length 10"}), 41, "unknown spot field 'spot_length'"),
    ("missing_end_lane", mutate(delete=(20,)), 20, "unknown lane field 'end_segment' in lane 1.1"),
    ("missing_end_file", mutate(delete=(47,)), 46, "unexpected end of file, expected 'segment', 'zone' or 'end_file'"),
    ("text_after_end_file", MINI + "segment 4\n", 48, "unexpected 'segment' after 'end_file'"),
    ("end_file_with_value", mutate(replace={47: "end_file now"}), 47, "'end_file' takes 0 value(s), found 1"),
    ("empty_file", "", 1, "unexpected end of file, expected 'RNDF_name'"),
    ("only_comments", "/* nothing */\n\n/* here */\n", 3, "unexpected end of file, expected 'RNDF_name'"),
    ("form_feed_is_whitespace", mutate(replace={1: "RNDF_name mini\x0cmore"}, insert={7: "bogus"}), 7,
     "expected 'num_lanes', found 'bogus'"),
    # inconsistencies: strict mode raises
    ("num_segments_mismatch", mutate(replace={2: "num_segments 3"}), 2, "num_segments says 3, the file defines 2"),
    ("num_zones_mismatch", mutate(replace={3: "num_zones 0"}), 3, "num_zones says 0, the file defines 1"),
    ("num_lanes_mismatch", mutate(replace={7: "num_lanes 2"}), 7, "num_lanes says 2, segment 1 defines 1"),
    ("num_waypoints_mismatch", mutate(replace={10: "num_waypoints 4"}), 10, "num_waypoints says 4, lane 1.1 lists 3"),
    ("num_spots_mismatch", mutate(replace={31: "num_spots 2"}), 31, "num_spots says 2, zone 3 defines 1"),
    ("num_perimeterpoints_mismatch", mutate(replace={34: "num_perimeterpoints 4"}), 34,
     "num_perimeterpoints says 4, perimeter 3.0 lists 3"),
    ("perimeter_too_small", mutate(replace={34: "num_perimeterpoints 2"}, delete=(35, 38)), 34,
     "perimeter 3.0 needs at least 3 points, found 2"),
    ("dangling_exit", mutate(replace={15: "exit 1.1.3 9.1.1"}), 15, "dangling exit: entry 9.1.1 of exit 1.1.3"),
    ("dangling_exit_into_zone", mutate(replace={16: "exit 1.1.2 3.0.7"}),
     16, "entry 3.0.7 of exit 1.1.2 is not defined"),
    ("dangling_perimeter_exit", mutate(replace={35: "exit 3.0.3 2.1.9"}), 35, "entry 2.1.9 of exit 3.0.3"),
    ("exit_from_other_lane", mutate(replace={15: "exit 2.1.2 1.1.1"}),
     15, "exit waypoint 2.1.2 is not a waypoint of lane 1.1"),
    ("exit_not_on_perimeter", mutate(replace={35: "exit 3.0.9 2.1.1"}),
     35, "exit 3.0.9 is not a point of perimeter 3.0"),
    ("stop_of_other_lane", mutate(replace={14: "stop 2.1.1"}), 14, "stop waypoint 2.1.1 is not a waypoint of lane 1.1"),
    ("checkpoint_of_other_lane", mutate(replace={13: "checkpoint 1.1.4 1"}), 13,
     "checkpoint waypoint 1.1.4 is not a waypoint of lane 1.1"),
    ("spot_checkpoint_elsewhere", mutate(replace={42: "checkpoint 3.1.3 2"}), 42,
     "checkpoint 3.1.3 is not a waypoint of spot 3.1"),
    ("duplicate_segment", mutate(replace={22: "segment 1", 24: "lane 1.2", 26: "1.2.1 38.003 -77.0",
                                          27: "1.2.2 38.004 -77.0", 15: "exit 1.1.3 1.1.1"}),
     22, "duplicate segment id 1"),
    ("zone_id_of_segment", mutate(replace={30: "zone 2", 31: "num_spots 0", 33: "perimeter 2.0",
                                           35: "exit 2.0.3 2.1.1", 36: "2.0.1 38.01 -77.01", 37: "2.0.2 38.01 -77.0",
                                           38: "2.0.3 38.0 -77.0", 16: "exit 1.1.2 1.1.1"},
                                  delete=(40, 41, 42, 43, 44, 45)), 30,
     "duplicate zone id 2 (segment and zone ids are unique)"),
    ("duplicate_lane", mutate(replace={7: "num_lanes 2"}, insert={21: "lane 1.1\nnum_waypoints 0\nend_lane"}), 21,
     "duplicate lane id 1.1"),
    ("duplicate_waypoint", mutate(replace={10: "num_waypoints 4"}, insert={20: "1.1.3 38.003 -77.0"}), 20,
     "waypoint 1.1.3 out of order, expected 1.1.4"),
    ("duplicate_checkpoint_id", mutate(replace={42: "checkpoint 3.1.2 1"}),
     42, "duplicate checkpoint id 1 (also at 1.1.3)"),
    ("second_checkpoint_same_waypoint", mutate(insert={14: "checkpoint 1.1.3 5"}), 14,
     "waypoint 1.1.3 already is checkpoint 1"),
    ("second_checkpoint_in_spot", mutate(insert={43: "checkpoint 3.1.1 5"}), 43, "spot 3.1 already has checkpoint 2"),
    # a second spot 3.1 repeats the waypoint ids of the first: reported on its first waypoint
    ("duplicate_spot", mutate(insert={46: "spot 3.1\n3.1.1 38.0 -77.0\n3.1.2 38.0 -77.0\nend_spot"}),
     47, "duplicate waypoint id 3.1.1 (first on line 43)"),
    ("waypoint_out_of_order", mutate(replace={18: "1.1.3 38.001 -77.0", 19: "1.1.2 38.002 -77.0"}), 18,
     "waypoint 1.1.3 out of order, expected 1.1.2"),
    ("long_name", mutate(replace={8: "segment_name " + "x" * 200}), 8, "segment_name longer than 128 characters"),
]


@pytest.mark.parametrize(("text", "line", "message"), [c[1:] for c in ERROR_CASES], ids=[c[0] for c in ERROR_CASES])
def test_error_names_file_line_and_expectation(text: str, line: int, message: str) -> None:
    with pytest.raises(RndfError) as info:
        parse_rndf(text, source=SRC)
    err = info.value
    assert type(err) is RndfError
    assert (err.source, err.line) == (SRC, line), str(err)
    assert message in err.message
    assert str(err).startswith(f"{SRC}:{line}: ")


def test_duplicate_waypoint_in_order_is_reported_as_duplicate() -> None:
    # a lane listing 1.1.1 twice: the second is out of order and a duplicate (lenient shows both)
    text = mutate(replace={18: "1.1.1 38.001 -77.0", 10: "num_waypoints 3"})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = parse_rndf(text, source=SRC, strict=False)
    messages = [str(w.message) for w in caught]
    assert any("mini.rndf:18: duplicate waypoint id 1.1.1 (first on line 17)" in m for m in messages)
    assert [w.id for w in r.lane((1, 1)).waypoints] == [(1, 1, 1), (1, 1, 3)]


def test_error_on_disk_names_path_and_line(tmp_path: Path) -> None:
    text = SAMPLE_RNDF.read_text().replace("stop  2.1.5\n", "stop  2.1.6\n")
    path = tmp_path / "bad_sample.rndf"
    path.write_text(text)
    with pytest.raises(RndfError) as info:
        read_rndf(path)
    assert (info.value.source, info.value.line) == (str(path), 48)
    assert str(info.value).startswith(f"{path}:48: stop waypoint 2.1.6 is not a waypoint of lane 2.1")


def test_crlf_errors_count_lines_like_an_editor(tmp_path: Path) -> None:
    path = tmp_path / "crlf.rndf"
    path.write_bytes(mutate(replace={18: "1.1.2 38.0 east"}).replace("\n", "\r\n").encode())
    with pytest.raises(RndfError, match=r"crlf\.rndf:18: longitude must be a number, found 'east'"):
        read_rndf(path)


def test_missing_file_is_rndf_error(tmp_path: Path) -> None:
    path = tmp_path / "absent.rndf"
    with pytest.raises(RndfError) as info:
        read_rndf(path)
    assert type(info.value) is RndfError and not isinstance(info.value, OSError)
    assert info.value.source == str(path) and "cannot read file" in info.value.message


def test_directory_is_rndf_error(tmp_path: Path) -> None:
    with pytest.raises(RndfError, match="cannot read file"):
        read_rndf(tmp_path)


def test_latin1_bytes_are_read(tmp_path: Path) -> None:
    path = tmp_path / "latin1.rndf"
    path.write_bytes(mutate(replace={8: "segment_name Stra\xdfe"}).encode("latin-1"))
    assert read_rndf(path).segments[1].name == "Stra\xdfe"


# --- lenient mode --------------------------------------------------------------------------------
def lenient(text: str) -> tuple[Rndf, list[str]]:
    with pytest.warns(RndfWarning) as record:
        r = parse_rndf(text, source=SRC, strict=False)
    return r, [str(w.message) for w in record if issubclass(w.category, RndfWarning)]


def test_lenient_clean_file_has_no_problems() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = parse_rndf(MINI, strict=False)
    assert r.problems == [] and r == parse_rndf(MINI)


def test_lenient_counts_warn_and_keep_body() -> None:
    text = mutate(replace={2: "num_segments 5", 10: "num_waypoints 9", 31: "num_spots 0", 34: "num_perimeterpoints 7"})
    r, messages = lenient(text)
    assert messages == r.problems
    assert sorted(messages) == sorted([
        "mini.rndf:10: num_waypoints says 9, lane 1.1 lists 3",
        "mini.rndf:34: num_perimeterpoints says 7, perimeter 3.0 lists 3",
        "mini.rndf:31: num_spots says 0, zone 3 defines 1",
        "mini.rndf:2: num_segments says 5, the file defines 2",
    ])
    assert counts(r) == counts(parse_rndf(MINI))


def test_lenient_dangling_exit_dropped_others_kept() -> None:
    r, messages = lenient(mutate(replace={15: "exit 1.1.3 9.1.1", 35: "exit 3.0.3 2.1.9"}))
    assert messages == ["mini.rndf:15: dangling exit: entry 9.1.1 of exit 1.1.3 is not defined",
                        "mini.rndf:35: dangling exit: entry 2.1.9 of exit 3.0.3 is not defined"]
    assert [(e.exit_id, e.entry_id) for e in r.exits] == [((1, 1, 2), (3, 0, 1))]


def test_lenient_foreign_stop_checkpoint_exit_dropped() -> None:
    r, messages = lenient(mutate(replace={13: "checkpoint 2.1.1 1", 14: "stop 2.1.1", 15: "exit 2.1.2 1.1.1"}))
    assert len(messages) == 3 and all("is not a waypoint of lane 1.1" in m for m in messages)
    lane = r.lane((1, 1))
    assert lane.stops == set() and lane.checkpoints == {}
    assert [e.exit_id for e in lane.exits] == [(1, 1, 2)]
    assert r.checkpoints == {2: (3, 1, 2)}


def test_lenient_duplicate_segment_first_wins_and_its_waypoints_only() -> None:
    # a second 'segment 1' with a lane 1.2: dropped whole, so 1.2.x is no waypoint of the model
    text = mutate(replace={22: "segment 1", 24: "lane 1.2", 26: "1.2.1 38.003 -77.0", 27: "1.2.2 38.004 -77.0"})
    r, messages = lenient(text)
    assert "mini.rndf:22: duplicate segment id 1 (segment and zone ids are unique)" in messages
    assert "mini.rndf:2: num_segments says 2, the file defines 1" in messages
    # the exits into 2.1.1 now dangle, and the dropped segment's waypoints do not resolve them
    assert any("mini.rndf:15: dangling exit: entry 2.1.1" in m for m in messages)
    assert sorted(r.segments) == [1] and sorted(r.segments[1].lanes) == [1]
    assert (1, 2, 1) not in r.waypoints and (2, 1, 1) not in r.waypoints
    assert set(r.waypoints) == {w.id for w in r.lane((1, 1)).waypoints} | {
        p.id for p in r.zones[3].perimeter.points} | {w.id for w in r.zones[3].spots[1].waypoints}


def test_lenient_duplicate_lane_first_wins() -> None:
    r, messages = lenient(mutate(replace={7: "num_lanes 2"},
                                 insert={21: "lane 1.1\nnum_waypoints 1\n1.1.1 10.0 10.0\nend_lane"}))
    assert "mini.rndf:21: duplicate lane id 1.1" in messages
    assert "mini.rndf:7: num_lanes says 2, segment 1 defines 1" in messages
    assert r.waypoints[(1, 1, 1)] == Waypoint((1, 1, 1), 38.0, -77.0)


def test_lenient_duplicate_checkpoint_first_wins() -> None:
    r, messages = lenient(mutate(replace={42: "checkpoint 3.1.2 1"}))
    assert messages == ["mini.rndf:42: duplicate checkpoint id 1 (also at 1.1.3)"]
    assert r.checkpoints == {1: (1, 1, 3)}


def test_lenient_second_checkpoint_on_waypoint_keeps_first() -> None:
    r, messages = lenient(mutate(insert={14: "checkpoint 1.1.3 5"}))
    assert messages == ["mini.rndf:14: waypoint 1.1.3 already is checkpoint 1"]
    assert r.checkpoints == {1: (1, 1, 3), 2: (3, 1, 2)}


def test_lenient_duplicate_spot_first_wins() -> None:
    r, messages = lenient(mutate(insert={46: "spot 3.1\n3.1.1 10.0 10.0\n3.1.2 10.0 10.0\nend_spot"}))
    assert "mini.rndf:46: duplicate spot id 3.1" in messages
    assert "mini.rndf:47: duplicate waypoint id 3.1.1 (first on line 43)" in messages
    assert r.zones[3].spots[1].waypoints[0] == Waypoint((3, 1, 1), 38.005, -77.005)
    assert r.waypoints[(3, 1, 2)] == Waypoint((3, 1, 2), 38.0051, -77.005)


def test_lenient_still_raises_on_syntax() -> None:
    with pytest.raises(RndfError, match=r"mini\.rndf:18: latitude"):
        parse_rndf(mutate(replace={18: "1.1.2 95.0 -77.0"}), source=SRC, strict=False)
    with pytest.raises(RndfError, match=r"mini\.rndf:40: spot 3.1 must have exactly 2 waypoints"):
        parse_rndf(mutate(delete=(44,)), source=SRC, strict=False)


def test_lenient_problems_are_the_strict_errors() -> None:
    """Every inconsistency lenient mode warns about is what strict mode raises first."""
    text = mutate(replace={15: "exit 1.1.3 9.1.1"})
    with pytest.raises(RndfError) as info:
        parse_rndf(text, source=SRC)
    r, messages = lenient(text)
    assert messages == r.problems == [str(info.value)]


def test_lenient_spot_with_repeated_waypoint_cannot_be_kept() -> None:
    text = mutate(replace={44: "3.1.1 38.0051 -77.005"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RndfWarning)
        with pytest.raises(RndfError, match=r"mini\.rndf:40: spot 3.1 must have 2 distinct waypoints, found 1"):
            parse_rndf(text, source=SRC, strict=False)


def test_error_survives_pickling() -> None:
    """Errors cross process boundaries (parallel workers) with their fields intact."""
    with pytest.raises(RndfError) as info:
        parse_rndf(mutate(replace={18: "1.1.2 95.0 -77.0"}), source=SRC)
    copy = pickle.loads(pickle.dumps(info.value))
    assert type(copy) is RndfError
    assert (copy.source, copy.line, copy.message, str(copy)) == (
        info.value.source, info.value.line, info.value.message, str(info.value))
