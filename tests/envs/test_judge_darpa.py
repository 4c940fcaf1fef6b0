"""DARPA §5.2 criteria on hand-made episodes with known answers."""

from __future__ import annotations

import json
import math

import pytest

from annieway_gym.types import Gear, OperatorSignal
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.road_graph import RoadGraph
from envs.judge import MPH, EpisodeJudge, judge_episode
from tests.envs.test_judge_support import (
    Actor,
    Motion,
    Path,
    episode,
    lane_station,
    sample_graph,
    sample_mission,
    stop_at,
)

LANE = (4, 1)  # straight, 20 mph limit, stop line 4.1.4 at a 4-way stop, checkpoints 1 (4.1.3) and 2 (4.1.6)


def _judge(ego: Actor, others: tuple[Actor, ...] = (), duration_s: float = 30.0, **kw: object) -> dict[str, object]:
    frames = episode(ego, others, duration_s, **kw)  # type: ignore[arg-type]
    return judge_episode(sample_graph(), sample_mission((1, 2)), None, frames)


def _crit(report: dict[str, object], name: str) -> dict[str, object]:
    darpa = report["darpa"]
    assert isinstance(darpa, dict)
    return darpa[name]


@pytest.mark.parametrize(("short_m", "passes"), [(2.0, False), (0.5, True), (-1.5, False), (0.0, True)])
def test_stop_line_distance(short_m: float, passes: bool) -> None:
    s_stop = lane_station(LANE, "4.1.4")
    ego = Actor(Path.lane(LANE), stop_at(200.0, 8.0, s_stop - short_m, wait_s=2.0, then_accel_mps2=1.0, then_s=5.0))
    crit = _crit(_judge(ego), "stop_line")
    assert crit["pass"] is passes
    assert crit["value"] == pytest.approx(abs(short_m), abs=0.05)


def test_running_a_stop_line_fails_without_a_value() -> None:
    ego = Actor(Path.lane(LANE), Motion(200.0, 8.0))
    crit = _crit(_judge(ego, duration_s=15.0), "stop_line")
    assert crit == {"value": None, "pass": False}


def test_queue_stop_then_stop_at_the_line_counts_the_line() -> None:
    s_stop = lane_station(LANE, "4.1.4")
    brake = Motion(200.0, 8.0, ((stop_at(200.0, 8.0, s_stop - 8.0).pieces[0][0], 0.0), (4.0, -2.0), (3.0, 0.0),
                                (1.0, 1.0), (1.0, -1.0), (2.0, 0.0)))
    # the second stop is 1 m further: 8 m short, then 7 m short -> value 7
    crit = _crit(_judge(Actor(Path.lane(LANE), brake), duration_s=20.0), "stop_line")
    assert crit["value"] == pytest.approx(7.0, abs=0.05)
    assert crit["pass"] is False


def test_no_stop_lines_means_not_exercised() -> None:
    ego = Actor(Path.lane((1, 1)), Motion(20.0, 8.0))
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, episode(ego, duration_s=10.0))
    darpa = report["darpa"]
    assert isinstance(darpa, dict)
    assert darpa["stop_line"] == {"value": None, "pass": None}
    assert darpa["precedence"]["pass"] is None
    assert darpa["intersection_delay"]["pass"] is None


@pytest.mark.parametrize(("wait_s", "passes"), [(3.0, True), (12.0, False)])
def test_delay_at_a_clear_intersection(wait_s: float, passes: bool) -> None:
    s_stop = lane_station(LANE, "4.1.4")
    ego = Actor(Path.lane(LANE), stop_at(200.0, 8.0, s_stop - 0.3, wait_s=wait_s, then_accel_mps2=1.5, then_s=5.0))
    crit = _crit(_judge(ego, duration_s=40.0), "intersection_delay")
    assert crit["pass"] is passes
    assert crit["value"] == pytest.approx(wait_s, abs=0.5)


def _precedence(other_departs_s: float | None) -> dict[str, object]:
    """The other car waits at 13.1.7 from t=0; the ego stops at 4.1.4 at about t=9 and leaves 2 s later."""
    other_lane = (13, 1)
    s_other = lane_station(other_lane, "13.1.7") - 0.5
    pieces: tuple[tuple[float, float], ...] = ((other_departs_s, 0.0), (20.0, 2.0)) if other_departs_s else ()
    other = Actor(Path.lane(other_lane), Motion(s_other, 0.0, pieces), object_id=7)
    s_stop = lane_station(LANE, "4.1.4")
    ego = Actor(Path.lane(LANE), stop_at(s_stop - 40.0, 5.0, s_stop - 0.3, wait_s=2.0, then_accel_mps2=1.5,
                                         then_s=6.0))
    return _judge(ego, (other,), duration_s=25.0)


def test_departing_before_an_earlier_arrival_fails_precedence() -> None:
    report = _precedence(None)
    assert _crit(report, "precedence") == {"value": 1, "pass": False}
    assert _crit(report, "intersection_delay")["pass"] is None  # not a clear intersection


def test_departing_after_the_earlier_arrival_left_passes_precedence() -> None:
    assert _crit(_precedence(10.0), "precedence") == {"value": 0, "pass": True}  # left while the ego waited


def _following(gap_m: float, lead_mps: float = 15 * MPH) -> dict[str, object]:
    lead = Actor(Path.lane(LANE), Motion(20.0 + gap_m + 4.8, lead_mps), object_id=3)
    ego = Actor(Path.lane(LANE), Motion(20.0, lead_mps))
    return _judge(ego, (lead,), duration_s=12.0)


def test_following_at_25_m_passes() -> None:
    report = _following(25.0)
    assert _crit(report, "following_min_gap") == {"value": pytest.approx(25.0, abs=0.1), "pass": True}
    assert _crit(report, "following_max_gap")["pass"] is True


def test_following_at_12_m_fails_the_15_m_minimum() -> None:
    report = _following(12.0)
    crit = _crit(report, "following_min_gap")
    assert crit["pass"] is False
    assert crit["value"] == pytest.approx(12.0, abs=0.1)


def test_following_at_45_m_fails_the_40_m_maximum() -> None:
    assert _crit(_following(45.0), "following_max_gap")["pass"] is False


def test_a_faster_lead_is_not_a_following_test() -> None:
    assert _crit(_following(25.0, lead_mps=25 * MPH), "following_min_gap")["pass"] is None


@pytest.mark.parametrize(("gap_m", "passes"), [(7.0, True), (3.0, False), (14.0, False)])
def test_stopped_behind_a_stopped_vehicle(gap_m: float, passes: bool) -> None:
    lead_front = 150.0
    lead = Actor(Path.lane(LANE), Motion(lead_front, 0.0), object_id=4)
    ego = Actor(Path.lane(LANE), stop_at(60.0, 8.0, lead_front - 4.8 - gap_m, wait_s=5.0))
    crit = _crit(_judge(ego, (lead,), duration_s=25.0), "stopped_behind_gap")
    assert crit["pass"] is passes
    assert crit["value"] == pytest.approx(gap_m, abs=0.1)


def test_backing_up_from_a_stopped_vehicle_keeps_the_approach_stop() -> None:
    """A pass may need room: the ego stops 7 m behind, then reverses to 15 m; the approach stop counts."""
    lead_front = 150.0
    lead = Actor(Path.lane(LANE), Motion(lead_front, 0.0), object_id=4)
    approach = stop_at(60.0, 8.0, lead_front - 4.8 - 7.0, wait_s=3.0)
    t_stop = sum(d for d, _ in approach.pieces)
    s_stop = approach.at(t_stop)[0]

    class Back(Motion):
        def at(self, t_s: float) -> tuple[float, float, float]:
            if t_s <= t_stop:
                return approach.at(t_s)
            tau = min(t_s - t_stop, 8.0)  # 0.5 m/s^2 for 4 s, then -0.5 m/s^2 for 4 s: 8 m back
            if tau <= 4.0:
                return s_stop - 0.25 * tau * tau, 0.5 * tau, 0.5
            u = tau - 4.0
            return s_stop - 4.0 - 2.0 * u + 0.25 * u * u, 2.0 - 0.5 * u, -0.5

    ego = Actor(Path.lane(LANE), Back(0.0, 0.0))
    frames = episode(ego, (lead,), t_stop + 12.0, gear=lambda t: Gear.DRIVE if t <= t_stop else Gear.REVERSE)
    crit = _crit(judge_episode(sample_graph(), sample_mission((1, 2)), None, frames), "stopped_behind_gap")
    assert crit["value"] == pytest.approx(7.0, abs=0.1)
    assert crit["pass"] is True


def test_pass_into_a_same_direction_lane_ends_centred_there() -> None:
    """Two eastbound lanes: the ego moves to the left lane past a stopped car and stays; complete, fore only."""
    from annieway_gym.types import Mission
    from envs.maps import graph_from_text, road_rndf

    graph = graph_from_text(road_rndf(2, 0), "<road 2x0>")
    lane = graph.lane_polyline((1, 1))
    obstacle_centre = 200.0
    s_out = obstacle_centre - 2.4 - 5.0 - 20.0
    ramp = 10.0

    def offset(s: float) -> float:  # +4 m: the left lane's centre
        if s <= s_out:
            return 0.0
        return 4.0 if s >= s_out + ramp else 2.0 * (1 - math.cos(math.pi * (s - s_out) / ramp))

    obstacle = Actor(Path(lane), Motion(obstacle_centre, 0.0), object_id=9, front=False)
    ego = Actor(Path(lane, offset), Motion(150.0, 6.0), front=False)
    frames = episode(ego, (obstacle,), 20.0)
    report = judge_episode(graph, Mission((1,)), None, frames)
    passes = report["darpa_events"]["passing"]  # type: ignore[index]
    assert len(passes) == 1 and passes[0]["complete"] is True and passes[0]["aft_m"] is None
    fore = (obstacle_centre - 2.4) - (s_out + ramp / 2 + 2.4)  # front bumper when the centre crosses 2 m
    assert _crit(report, "passing_separation")["value"] == pytest.approx(fore, abs=0.8)
    assert _crit(report, "passing_separation")["pass"] is True
    assert _crit(report, "passing_distance")["pass"] is True


def _pass_offset(s_out: float, s_back: float, ramp_m: float = 10.0, width_m: float = 3.66):
    def offset(s: float) -> float:
        if s <= s_out or s >= s_back + ramp_m:
            return 0.0
        if s < s_out + ramp_m:
            return width_m / 2 * (1 - math.cos(math.pi * (s - s_out) / ramp_m))
        if s <= s_back:
            return width_m
        return width_m / 2 * (1 + math.cos(math.pi * (s - s_back) / ramp_m))
    return offset


@pytest.mark.parametrize(("hold_m", "passes"), [(22.0, True), (40.0, False)])
def test_passing_a_stopped_vehicle(hold_m: float, passes: bool) -> None:
    """Leave the lane over 10 m (cosine), hold in the oncoming lane, come back over 10 m."""
    obstacle_centre = 100.0
    s_out = obstacle_centre - 2.4 - 5.0 - 12.0  # fore gap at the lane boundary (ramp half-way): 12 m - 5 m = 7 m
    s_back = s_out + 10.0 + hold_m
    ego_path = Path.lane(LANE, _pass_offset(s_out, s_back))
    obstacle = Actor(Path.lane(LANE), Motion(obstacle_centre, 0.0), object_id=9, front=False)
    ego = Actor(ego_path, Motion(40.0, 6.0), front=False)
    report = _judge(ego, (obstacle,), duration_s=18.0)
    dist = _crit(report, "passing_distance")
    x = 10.0 * math.acos(1 - 1 / 3.66) / math.pi  # where the cosine ramp crosses 0.5 m
    expected = (s_back + 10.0 - x) - (s_out + x)
    assert dist["value"] == pytest.approx(expected, abs=0.8)
    assert dist["pass"] is passes
    sep = _crit(report, "passing_separation")
    fore = (obstacle_centre - 2.4) - (s_out + 5.0 + 2.4)
    aft = (s_back + 5.0 - 2.4) - (obstacle_centre + 2.4)
    assert sep["value"] == pytest.approx(min(fore, aft), abs=0.8)
    assert sep["pass"] is (min(fore, aft) >= 8.0)


def test_merging_into_priority_traffic_measures_the_gap() -> None:
    """From the stop at 10.1.5 into the priority road of segment 3: a car far away is a long gap."""
    g = sample_graph()
    lane = (10, 1)
    s_stop = lane_station(lane, "10.1.5")
    it = g.intersections[4]
    assert g.node("10.1.5").index in it.stop_entries
    ego = Actor(Path(_merge_path(lane)), stop_at(s_stop - 30.0, 5.0, s_stop - 0.2, wait_s=2.0, then_accel_mps2=1.5,
                                                 then_s=8.0))
    results = {}
    # the ego enters the intersection lane at about t = 11.5 s; the car drives 8 m/s
    for start in (129.0, 239.0):
        s_prio = lane_station((3, 1), "3.1.7")
        other = Actor(Path.lane((3, 1)), Motion(s_prio - start, 8.0), object_id=5)
        report = judge_episode(g, sample_mission((1,)), None, episode(ego, (other,), 25.0))
        results[start] = report["darpa"]["merge_gap_time"]  # type: ignore[index]
    assert results[129.0]["pass"] is False
    assert 4.0 < results[129.0]["value"] < 8.0  # about 40 m / 8 m/s
    assert results[239.0]["pass"] is True
    assert results[239.0]["value"] > 15.0


def _merge_ego() -> Actor:
    s_stop = lane_station((10, 1), "10.1.5")
    return Actor(Path(_merge_path((10, 1))), stop_at(s_stop - 30.0, 5.0, s_stop - 0.2, wait_s=2.0,
                                                     then_accel_mps2=1.5, then_s=8.0))


@pytest.mark.parametrize("before_m", [20.0, 40.0, 60.0])
def test_a_car_that_must_stop_at_its_own_line_is_no_merge_traffic(before_m: float) -> None:
    """A car on 10.2 brakes for its stop line 10.2.2 while the ego pulls out: it must yield, not a gap."""
    s2 = lane_station((10, 2), "10.2.2")
    other = Actor(Path.lane((10, 2)), stop_at(s2 - before_m - 60.0, 6.0, s2 - 0.3, wait_s=10.0), object_id=6)
    report = judge_episode(sample_graph(), sample_mission((1,)), None, episode(_merge_ego(), (other,), 25.0))
    assert _crit(report, "merge_gap_time")["pass"] is None  # no priority traffic: not exercised


def test_the_queue_behind_the_ego_is_not_merge_spacing() -> None:
    """A car standing right behind the ego at the stop line: the ego pulls away from it, no merge spacing."""
    s_stop = lane_station((10, 1), "10.1.5")
    queued = Actor(Path.lane((10, 1)), stop_at(s_stop - 60.0, 5.0, s_stop - 0.2 - 4.8 - 1.5, wait_s=30.0),
                   object_id=7)
    report = judge_episode(sample_graph(), sample_mission((1,)), None, episode(_merge_ego(), (queued,), 25.0))
    assert _crit(report, "merge_spacing")["pass"] is None


def _priority_crossing_left_turn() -> tuple[RoadGraph, Actor]:
    """The priority crossing and an ego that stops at the south stop line and turns left to the west
    (its centre enters the turn at about t = 13.1 s)."""
    import numpy as np

    from envs.maps import graph_from_text, intersection_rndf

    g = graph_from_text(intersection_rndf("priority", 80.0), "<priority crossing>")
    south = g.lane_polyline((4, 1))
    turn = g.edge_between("4.1.4", "3.2.1").polyline
    ego_line = np.vstack([south, turn[1:], g.lane_polyline((3, 2))[1:]])
    s_stop = float(cumulative_length(south)[-1])
    ego = Actor(Path(ego_line), stop_at(s_stop - 40.0, 5.0, s_stop - 0.2, wait_s=2.0, then_accel_mps2=1.5,
                                        then_s=8.0))
    return g, ego


def test_an_opposing_left_turn_is_not_merge_traffic() -> None:
    """Priority crossing: the ego turns left from the south stop line while a car from the north stop
    line turns left to the east, in front of it. The two turns pass each other: no gap to keep.
    A car on the priority road 40 m out at 8 m/s is (about 5 s: fails the 10 s)."""
    import numpy as np

    from annieway_gym.types import Mission

    g, ego = _priority_crossing_left_turn()
    t_enter = 13.1  # when the ego's centre enters the turn (the merge starts)
    other_turn = np.vstack([g.lane_polyline((2, 1)), g.edge_between("2.1.4", "1.2.1").polyline[1:],
                            g.lane_polyline((1, 2))[1:]])
    s_line = float(cumulative_length(g.lane_polyline((2, 1)))[-1])
    opposing = Actor(Path(other_turn), Motion(s_line + 3.0 - 4.0 * t_enter, 4.0), object_id=5)
    report = judge_episode(g, Mission((3,)), None, episode(ego, (opposing,), 25.0))
    assert _crit(report, "merge_gap_time")["pass"] is None
    west = g.lane_polyline((3, 1))  # eastbound priority lane towards the crossing
    s_west = float(cumulative_length(west)[-1])
    priority_car = Actor(Path(west), Motion(s_west - 30.0 - 8.0 * t_enter, 8.0), object_id=6)
    report = judge_episode(g, Mission((3,)), None, episode(ego, (opposing, priority_car), 25.0))
    crit = _crit(report, "merge_gap_time")
    assert crit["pass"] is False and 2.0 < crit["value"] < 8.0


def _merge_path(lane: tuple[int, int]):
    g = sample_graph()
    pts = g.lane_polyline(lane)
    stop = g.node("10.1.5").index
    virtual = next(e for e in g.out_edges[stop] if e in _merge_edges())
    nxt = g.edges[virtual]
    after = next(e for e in g.out_edges[nxt.dst] if g.edges[e].kind.value == "lane")
    cut = pts[: int(lane_station(lane, "10.1.5")) + 1]
    import numpy as np

    return np.vstack([cut, g.node("10.1.5").xy, nxt.polyline[1:], g.edges[after].polyline[1:]])


def _merge_edges() -> set[int]:
    from envs.judge._map import MapIndex
    from envs.judge.params import JudgeParams

    return MapIndex(sample_graph(), sample_mission((1,)), None, JudgeParams()).merge_edges


def _parking(leave_gear: Gear) -> dict[str, object]:
    g = sample_graph()
    wp1, wp2 = g.node("14.1.1"), g.node("14.1.2")
    import numpy as np

    d = np.array(wp2.xy) - np.array(wp1.xy)
    u = d / np.linalg.norm(d)
    start = np.array(wp1.xy) - u * 15.0
    pts = np.vstack([start, np.array(wp2.xy)])
    path = Path(pts)
    s_cp = float(np.linalg.norm(np.array(wp2.xy) - start))
    # forward in to 0.3 m short of the checkpoint, wait, then (reverse gear) back out along the same line
    park = stop_at(0.0, 3.0, s_cp - 0.3, decel_mps2=1.5, wait_s=2.0)
    t_in = sum(d for d, _ in park.pieces)

    class Back(Motion):
        def at(self, t_s: float) -> tuple[float, float, float]:
            if t_s <= t_in:
                return park.at(t_s)
            tau = t_s - t_in
            s_in = park.at(t_in)[0]
            return s_in - 0.5 * 1.0 * tau * tau, 1.0 * tau, 1.0

    ego = Actor(path, Back(0.0, 0.0))
    frames = episode(ego, duration_s=t_in + 6.0, gear=lambda t: Gear.DRIVE if t <= t_in else leave_gear)
    return judge_episode(g, sample_mission((12,)), None, frames)


def test_parking_forward_in_reverse_out_passes() -> None:
    assert _crit(_parking(Gear.REVERSE), "parking") == {"value": "forward_in_reverse_out", "pass": True}


def test_parking_leaving_without_reverse_gear_fails() -> None:
    assert _crit(_parking(Gear.DRIVE), "parking")["pass"] is False


def test_estop_distance_from_20_mph() -> None:
    v = 20 * MPH
    ego = Actor(Path.lane(LANE), Motion(20.0, v, ((3.0, 0.0), (v / 3.0, -3.0))))
    report = _judge(ego, duration_s=10.0,
                    operator=lambda t: OperatorSignal.PAUSE if t >= 3.0 else OperatorSignal.RUN)
    crit = _crit(report, "estop_distance")
    assert crit["value"] == pytest.approx(v * v / 6.0, abs=0.5)
    assert crit["pass"] is True


def test_report_is_json_and_live_equals_replay() -> None:
    s_stop = lane_station(LANE, "4.1.4")
    ego = Actor(Path.lane(LANE), stop_at(200.0, 8.0, s_stop - 0.5, wait_s=2.0, then_accel_mps2=1.0, then_s=5.0))
    frames = episode(ego, duration_s=20.0)
    judge = EpisodeJudge(sample_graph(), sample_mission((1, 2)), None)
    for f in frames:
        judge.add_frame(f)
    live = judge.report()
    assert live == judge.report()  # report does not consume state
    assert json.loads(json.dumps(live)) == judge_episode(sample_graph(), sample_mission((1, 2)), None, frames)
    darpa = live["darpa"]
    assert isinstance(darpa, dict)
    for crit in darpa.values():
        assert set(crit) == {"value", "pass"}
        assert crit["pass"] in (True, False, None)


def test_a_car_with_a_stop_line_further_down_its_lane_is_no_merge_traffic() -> None:
    """The ego turns left from the south stop line of the priority crossing while a car on the north
    yield lane, still on its first edge (the stop line is two edges on), accelerates towards its line:
    it must stop there, so it is no gap to keep, however fast it comes (7.4 m/s, about 8 s from the
    ego's turn by its lanes if it ran the line)."""

    from annieway_gym.types import Mission

    g, ego = _priority_crossing_left_turn()
    north = g.lane_polyline((2, 1))
    first_edge_m = g.edges[g.lane_edges[(2, 1)][0]].length_m
    s_line = float(cumulative_length(north)[-1])
    # stands until t = 10 s, then 2.4 m/s^2 for 3 s (at the merge start, t = 13.1 s: 16.5 m along, 7.4 m/s), then
    # brakes to stand at its line
    s_go, v = 5.0 + 10.8, 7.2
    brake_m = v * v / (2 * 2.0)
    other = Actor(Path(north), Motion(5.0, 0.0, ((10.0, 0.0), (3.0, 2.4), ((s_line - 0.3 - s_go - brake_m) / v, 0.0),
                                                 (v / 2.0, -2.0))), object_id=5)
    assert 0.0 < other.motion.at(13.1)[0] < first_edge_m
    report = judge_episode(g, Mission((3,)), None, episode(ego, (other,), 25.0))
    assert _crit(report, "merge_gap_time")["pass"] is None  # nobody with priority: not exercised
