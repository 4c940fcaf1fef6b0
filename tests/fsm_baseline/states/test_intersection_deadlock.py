"""IntersectionDriveInside: the ego and a crossing car standing inside, each in the other's way.

The geometry is that of ``annieway/Intersection-v0`` seed 69 (before the back-off the episode
ended in that standstill): the ego turns left from the south stop line, a car from the north
drives straight through and stops because the ego's front corner reaches into its lane, and the
collision check holds the ego for it.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import annieway_gym  # noqa: F401  (registers the envs)
from annieway_gym.types import EgoState, Pose2D, TrackedObject
from envs.maps import graph_from_text, intersection_rndf
from fsm_baseline.states.intersection import CLEAR_MARGIN_M, in_way_of, mutual_block
from policies.registry import make_policy


@pytest.fixture(scope="module")
def left_turn_path() -> np.ndarray:
    g = graph_from_text(intersection_rndf("all_way_stop", 80.0), "<all-way stop>")
    turn = g.edge_between("4.1.4", "3.2.1").polyline  # south arm inbound -> west arm outbound
    return np.vstack([turn, g.lane_polyline((3, 2))[1:]])


def _ego(x: float, y: float, yaw: float) -> EgoState:
    return EgoState(pose=Pose2D(x, y, yaw), speed_mps=0.0, length_m=5.0, width_m=2.0)


NORTH_CAR = TrackedObject(4, Pose2D(-2.0, 3.23, -math.pi / 2), 0.0, length_m=4.82, width_m=1.94)
EGO_IN_ITS_WAY = _ego(0.27, -3.71, 1.964)


def test_standing_crossing_car_and_ego_in_its_way_is_a_mutual_block(left_turn_path: np.ndarray) -> None:
    assert mutual_block(EGO_IN_ITS_WAY, left_turn_path, NORTH_CAR)


def test_a_moving_car_is_no_block(left_turn_path: np.ndarray) -> None:
    moving = TrackedObject(4, NORTH_CAR.pose, 2.0, length_m=4.82, width_m=1.94)
    assert not mutual_block(EGO_IN_ITS_WAY, left_turn_path, moving)


def test_a_car_ahead_in_the_ego_direction_is_a_queue_not_a_block(left_turn_path: np.ndarray) -> None:
    ahead = TrackedObject(5, Pose2D(-1.0, 1.0, 2.2), 0.0, length_m=4.8, width_m=1.9)
    assert not mutual_block(EGO_IN_ITS_WAY, left_turn_path, ahead)


def test_backed_off_out_of_its_way() -> None:
    c, s = math.cos(EGO_IN_ITS_WAY.pose.yaw_rad), math.sin(EGO_IN_ITS_WAY.pose.yaw_rad)
    back = [_ego(0.27 - d * c, -3.71 - d * s, 1.964) for d in (0.0, 2.0, 4.0)]
    assert [in_way_of(e, NORTH_CAR, CLEAR_MARGIN_M) for e in back] == [True, True, False]


def test_intersection_v0_seed_69_resolves_the_standstill() -> None:
    """Closed loop in the env: the ego backs off, the north car passes, the ego completes its turn."""
    env = gym.make("annieway/Intersection-v0", config={"action": {"type": "trajectory"}, "policy_frequency": 10})
    obs, info = env.reset(seed=69)
    policy = make_policy("fsm")
    policy.reset(info["episode"], seed=69)
    reversed_inside = False
    while True:
        obs, _r, terminated, truncated, info = env.step(policy.act(obs, info["world"]))
        w = info["world"]
        leaf = policy.planner.active_states[-1]
        reversed_inside |= leaf == "IntersectionDriveInside" and w.ego.speed_mps < -0.3
        if terminated or truncated:
            break
    env.close()
    assert reversed_inside
    judge = info["judge"]
    assert judge["success"] is True
    assert judge["at_fault_collisions"] == 0
    # it never backed out over its stop line (behind it, it would be a new arrival there): one stop, in order
    assert [e["stop"] for e in judge["darpa_events"]["stop_line"]] == ["4.1.4"]
    assert judge["darpa"]["stop_line"]["pass"] is True
    assert judge["darpa"]["precedence"]["pass"] is True
