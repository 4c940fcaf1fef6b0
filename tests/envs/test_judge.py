"""Judge metrics and the nuPlan-style score on hand-made episodes with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annieway_gym.routing import MissionPlanner
from annieway_gym.types import EgoState, Pose2D, StaticObstacle, WorldSnapshot
from envs.judge import CollisionEvent, EpisodeJudge, JudgeParams, judge_episode
from envs.judge._geometry import Polyline, box_corners, boxes_overlap
from tests.envs.test_judge_support import Actor, Motion, Path, episode, lane_station, sample_graph, sample_mission

LANE = (4, 1)


def _run(ego: Actor, others: tuple[Actor, ...] = (), duration_s: float = 10.0, checkpoints: tuple[int, ...] = (1, 2),
         collisions: tuple[CollisionEvent, ...] = ()) -> dict[str, object]:
    return judge_episode(sample_graph(), sample_mission(checkpoints), None, episode(ego, others, duration_s),
                         collisions)


def test_boxes_overlap_and_projection() -> None:
    a = box_corners(0.0, 0.0, 0.0, 4.0, 2.0)
    b = box_corners(np.array([3.9, 4.1, 0.0]), np.array([0.0, 0.0, 1.9]), np.array([0.0, 0.0, math.pi / 2]), 4.0, 2.0)
    assert boxes_overlap(a[None], b).tolist() == [True, False, True]
    line = Polyline(np.array([[0.0, 0.0], [10.0, 0.0]]))
    s, o, _ = line.project(np.array([3.0, -2.0, 12.0]), np.array([1.0, -1.0, 0.0]))
    assert s.tolist() == pytest.approx([3.0, -2.0, 12.0])
    assert o.tolist() == pytest.approx([1.0, -1.0, 0.0])


def test_checkpoints_in_order_is_success() -> None:
    s_cp2 = lane_station(LANE, "4.1.6")
    ego = Actor(Path.lane(LANE), Motion(150.0, 11.0))  # drives 4.1.3 (cp 1) then 4.1.6 (cp 2)
    report = _run(ego, duration_s=(s_cp2 - 150.0) / 11.0 + 1.0)
    assert report["success"] is True
    assert report["checkpoints_visited"] == 2
    assert report["route_completion"] == 1.0
    assert report["darpa"]["checkpoints"]["pass"] is True  # type: ignore[index]


def test_checkpoints_out_of_order_is_not_success() -> None:
    s_cp2 = lane_station(LANE, "4.1.6")
    ego = Actor(Path.lane(LANE), Motion(150.0, 11.0))
    report = _run(ego, duration_s=(s_cp2 - 150.0) / 11.0 + 1.0, checkpoints=(2, 1))
    assert report["success"] is False
    assert report["checkpoints_out_of_order"] == 1
    assert report["checkpoints_visited"] == 1  # 2 after 1; 1 never again


def test_checkpoint_needs_the_right_lane() -> None:
    """Crossing checkpoint 1's line in the oncoming lane (3.66 m to the left) does not visit it."""
    ego = Actor(Path.lane(LANE, lambda s: 3.66), Motion(150.0, 8.0))
    report = _run(ego, duration_s=5.0, checkpoints=(1,))
    assert report["checkpoints_visited"] == 0


def test_route_completion_fraction() -> None:
    g = sample_graph()
    start_front = 120.0
    path = Path.lane(LANE)
    pose0 = path.pose(start_front - 2.4)
    route = MissionPlanner(g).plan(sample_mission((1, 2)), pose0)
    stop_front = 300.0
    ego = Actor(path, Motion(start_front, 8.0, (((stop_front - start_front - 16.0) / 8.0, 0.0), (4.0, -2.0))))
    report = judge_episode(g, sample_mission((1, 2)), route, episode(ego, (), 25.0))
    route_len = lane_station(LANE, "4.1.6") - (start_front - 2.4)
    expected = (stop_front - 2.4 - (start_front - 2.4)) / route_len
    assert report["route_length_m"] == pytest.approx(route_len, abs=0.5)
    assert report["route_completion"] == pytest.approx(expected, abs=0.01)
    assert report["success"] is False


def test_overspeed_time() -> None:
    """Limit 20 mph = 8.94 m/s: 5 s at 8 m/s then 5 s at 10 m/s -> 5 s of overspeed, 1.06 m/s over."""
    ego = Actor(Path.lane(LANE), Motion(20.0, 8.0, ((5.0, 0.0), (1e-6, 2e6))))
    report = _run(ego, duration_s=10.0)
    assert report["overspeed_time_s"] == pytest.approx(5.0, abs=0.11)
    assert report["max_overspeed_mps"] == pytest.approx(10.0 - 20 * 0.44704, abs=1e-3)
    assert report["overspeed_integral_m"] == pytest.approx(5.0 * (10.0 - 20 * 0.44704), abs=0.15)
    assert report["darpa"]["speed_limit"]["pass"] is False  # type: ignore[index]
    assert 0.0 < report["score"]["speed_limit_compliance"] < 1.0  # type: ignore[index]


def test_comfort_jerk_on_a_known_acceleration_profile() -> None:
    """Acceleration ramps 0 -> 2 m/s² over 1 s (2 m/s³), holds, then ramps down over 0.5 s (-4 m/s³)."""
    frames = []
    for k in range(51):
        t = 0.1 * k
        a = min(2.0 * t, 2.0) if t <= 3.0 else max(2.0 - 4.0 * (t - 3.0), 0.0)
        frames.append(WorldSnapshot(t, EgoState(Path.lane(LANE).pose(20.0 + 5.0 * t), 5.0, a)))
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, frames)
    assert report["max_abs_lon_jerk_mps3"] == pytest.approx(4.0, abs=1e-6)
    assert report["max_lon_accel_mps2"] == pytest.approx(2.0)
    assert report["score"]["comfort"] == 1.0  # type: ignore[index]
    frames[20] = WorldSnapshot(2.0, EgoState(frames[20].ego.pose, 5.0, 2.6))
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, frames)
    assert report["max_abs_lon_jerk_mps3"] == pytest.approx(6.0, abs=1e-6)
    assert report["score"]["comfort"] == 0.0  # type: ignore[index]


def test_lateral_acceleration_from_yaw_rate() -> None:
    frames = [WorldSnapshot(0.1 * k, EgoState(Path.lane(LANE).pose(20.0 + k), 10.0, 0.0, 0.3)) for k in range(10)]
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, frames)
    assert report["max_abs_lat_accel_mps2"] == pytest.approx(3.0)


def _rear_end() -> list[WorldSnapshot]:
    stopped = Actor(Path.lane(LANE), Motion(100.0, 0.0), object_id=11)
    ego = Actor(Path.lane(LANE), Motion(60.0, 8.0))
    return episode(ego, (stopped,), 6.0)


def test_rear_ending_a_stopped_vehicle_is_at_fault_and_zeroes_the_score() -> None:
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, _rear_end())
    assert report["collisions"] == 1  # one contact, however many frames it lasts
    assert report["at_fault_collisions"] == 1
    assert report["collision_events"][0]["other_id"] == 11  # type: ignore[index]
    # contact when the front (60 m + 8 m/s t) reaches the stopped car's rear (100 - 4.8 m): t = 4.4 s
    assert report["collision_events"][0]["time_s"] == pytest.approx(4.4, abs=0.11)  # type: ignore[index]
    assert report["score"]["no_at_fault_collisions"] == 0.0  # type: ignore[index]
    assert report["score"]["total"] == 0.0  # type: ignore[index]
    assert report["min_ttc_s"] is not None and report["min_ttc_s"] < 0.95  # type: ignore[operator]
    assert report["score"]["ttc_within_bound"] == 0.0  # type: ignore[index]


def test_being_rear_ended_while_standing_is_not_at_fault() -> None:
    ego = Actor(Path.lane(LANE), Motion(100.0, 0.0))
    other = Actor(Path.lane(LANE), Motion(60.0, 8.0), object_id=12)
    report = _run(ego, (other,), duration_s=6.0)
    assert report["collisions"] == 1
    assert report["at_fault_collisions"] == 0
    assert report["score"]["no_at_fault_collisions"] == 1.0  # type: ignore[index]


def test_reported_collision_overrides_fault_and_is_not_double_counted() -> None:
    frames = _rear_end()
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, frames, [CollisionEvent(5.0, 11, False)])
    assert report["collisions"] == 1
    assert report["at_fault_collisions"] == 0
    # a reported contact the geometry cannot see still counts
    clear = episode(Actor(Path.lane(LANE), Motion(60.0, 8.0)), (), 3.0)
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, clear, [CollisionEvent(1.0, 99, True)])
    assert report["at_fault_collisions"] == 1


def test_hitting_a_static_obstacle() -> None:
    frames = episode(Actor(Path.lane(LANE), Motion(60.0, 8.0)), (), 6.0)
    p = Path.lane(LANE).pose(99.0)
    box = box_corners(p.x_m, p.y_m, p.yaw_rad, 2.0, 2.0)
    obstacle = StaticObstacle(5, tuple((float(x), float(y)) for x, y in box))
    frames = [WorldSnapshot(f.time_s, f.ego, static_obstacles=(obstacle,)) for f in frames]
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, frames)
    assert report["at_fault_collisions"] == 1
    assert report["collision_events"][0]["kind"] == "object"  # type: ignore[index]
    assert report["score"]["no_at_fault_collisions"] == 0.5  # type: ignore[index]  # nuPlan: one object


def test_off_road_and_wrong_direction() -> None:
    # 6 m to the right of a two-lane road: off the drivable area
    off = _run(Actor(Path.lane(LANE, lambda s: -6.0), Motion(30.0, 5.0)), duration_s=4.0)
    assert off["off_road_time_s"] == pytest.approx(4.0, abs=0.11)
    assert off["score"]["drivable_area_compliance"] == 0.0  # type: ignore[index]
    assert off["darpa"]["stays_on_road"]["pass"] is False  # type: ignore[index]
    # on the lane: no off-road time
    on = _run(Actor(Path.lane(LANE), Motion(30.0, 5.0)), duration_s=4.0)
    assert on["off_road_time_s"] == 0.0
    assert on["max_wrong_way_window_m"] == 0.0
    # the oncoming lane 4.2, driving it against its direction at 5 m/s for 4 s
    wrong = Actor(Path.lane((4, 2)), Motion(300.0, 5.0))
    flipped = [WorldSnapshot(f.time_s, EgoState(Pose2D(f.ego.pose.x_m, f.ego.pose.y_m, f.ego.pose.yaw_rad + math.pi),
                                                 5.0)) for f in episode(wrong, (), 4.0)]
    flipped.reverse()
    flipped = [WorldSnapshot(0.1 * k, f.ego) for k, f in enumerate(flipped)]
    report = judge_episode(sample_graph(), sample_mission((1, 2)), None, flipped)
    assert report["wrong_direction_m"] == pytest.approx(20.0, abs=0.5)
    assert report["max_wrong_way_window_m"] == pytest.approx(5.0, abs=0.2)
    assert report["score"]["driving_direction_compliance"] == 0.5  # type: ignore[index]
    assert report["off_road_time_s"] == 0.0


def test_score_parts_and_total_on_a_clean_run() -> None:
    s_cp2 = lane_station(LANE, "4.1.6")
    ego = Actor(Path.lane(LANE), Motion(150.0, 8.5))
    report = _run(ego, duration_s=(s_cp2 - 150.0) / 8.5 + 1.0)
    score = report["score"]
    assert isinstance(score, dict)
    assert score["total"] == pytest.approx(1.0)
    assert report["darpa"]["stop_line"] == {"value": None, "pass": False}  # type: ignore[index]  # ran 4.1.4


def test_no_progress_zeroes_the_score() -> None:
    ego = Actor(Path.lane(LANE), Motion(150.0, 0.0))
    report = _run(ego, duration_s=30.0)
    assert report["score"]["making_progress"] == 0.0  # type: ignore[index]
    assert report["score"]["total"] == 0.0  # type: ignore[index]


def test_empty_episode_and_params() -> None:
    judge = EpisodeJudge(sample_graph(), sample_mission((1, 2)), None, JudgeParams(stop_line_max_m=3.0))
    report = judge.report()
    assert report["frames"] == 0
    assert report["success"] is False


def test_frame_cost_is_small() -> None:
    import time

    frames = _rear_end() * 1
    judge = EpisodeJudge(sample_graph(), sample_mission((1, 2)), None)
    t0 = time.perf_counter()
    for f in frames:
        judge.add_frame(f)
    per_frame = (time.perf_counter() - t0) / len(frames)
    assert per_frame < 0.02
