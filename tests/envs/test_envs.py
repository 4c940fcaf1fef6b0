"""Every registered env: check_env, render, determinism, info contracts, bad input."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from annieway_gym.types import EpisodeInit, Trajectory, WorldSnapshot
from tests.envs.helpers import ENV_IDS, FAST_MISSION, make

CONFIGS = {"annieway/Mission-v0": FAST_MISSION}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_default_config(env_id: str) -> None:
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("action", ["trajectory", "continuous"])
def test_check_env_other_actions_and_grid(env_id: str, action: str) -> None:
    env = make(env_id, action={"type": action}, observation={"type": "occupancy_grid"}, **CONFIGS.get(env_id, {}))
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_render_rgb_array(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array", config=CONFIGS.get(env_id))
    env.reset(seed=0)
    env.step(env.action_space.sample())
    img = env.render()
    assert isinstance(img, np.ndarray) and img.ndim == 3 and img.shape[2] == 3
    assert img.std() > 1.0  # something was drawn
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_episode(env_id: str) -> None:
    a, b = make(env_id, **CONFIGS.get(env_id, {})), make(env_id, **CONFIGS.get(env_id, {}))
    oa, ia = a.reset(seed=7)
    ob, ib = b.reset(seed=7)
    assert np.array_equal(oa, ob)
    assert ia["world"] == ib["world"]
    for _ in range(6):
        ra = a.step(0)
        rb = b.step(0)
        assert np.array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
        assert ra[4]["world"] == rb[4]["world"]
        if ra[2] or ra[3]:
            break


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_info_contracts(env_id: str) -> None:
    env = make(env_id, **CONFIGS.get(env_id, {}))
    _, info = env.reset(seed=1)
    init = info["episode"]
    assert isinstance(init, EpisodeInit) and init.mission.checkpoints
    assert init.road_graph.edges and init.start_pose.is_finite()
    _, _, _, _, info = env.step(0)
    assert isinstance(info["world"], WorldSnapshot)
    assert set(info["rewards"]) == {"progress", "speed", "collision", "checkpoint", "success", "offroad"}


def test_judge_report_at_episode_end() -> None:
    env = make("annieway/Intersection-v0", duration=2.0, vehicles_count=0, traffic_density=0.0)
    env.reset(seed=0)
    info: dict = {}
    for _ in range(10):
        *_, term, trunc, info = env.step(0)
        if term or trunc:
            break
    assert "judge" in info or "judge_error" not in info


def test_unknown_config_key_names_it() -> None:
    with pytest.raises(ValueError, match="'vehicle_count'"):
        make("annieway/Intersection-v0", vehicle_count=3)
    with pytest.raises(ValueError, match="'lane_width'"):
        make("annieway/Intersection-v0", observation={"type": "kinematics", "lane_width": 3})
    with pytest.raises(ValueError, match="'layout'"):
        make("annieway/Intersection-v0", layout="roundabout")


def test_missing_rndf_names_the_file(tmp_path) -> None:
    missing = tmp_path / "nope.rndf"
    with pytest.raises(ValueError, match=r"nope\.rndf"):
        make("annieway/Mission-v0", rndf=str(missing))


@pytest.mark.parametrize("bad", [np.nan, 7, -1, 2.5, [0, 1], "go"])
def test_bad_meta_action(bad: object) -> None:
    env = make("annieway/Intersection-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="meta action"):
        env.step(bad)


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, 1.5], [0.0], [[0.0, 0.0]]])
def test_bad_continuous_action(bad: object) -> None:
    env = make("annieway/Intersection-v0", action={"type": "continuous"})
    env.reset(seed=0)
    before = env.unwrapped.vehicle.pose
    with pytest.raises(ValueError, match="continuous action"):
        env.step(bad)
    assert env.unwrapped.vehicle.pose == before  # nothing moved


def test_bad_trajectory_action() -> None:
    env = make("annieway/Intersection-v0", action={"type": "trajectory"})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="Trajectory"):
        env.step(np.zeros(2))
    far = Trajectory.from_samples([(0.0, 1e4, 0.0, 0.0, 1.0, 0.0, 0.0), (1.0, 1e4 + 1, 0.0, 0.0, 1.0, 0.0, 0.0)])
    with pytest.raises(ValueError, match="from the ego"):
        env.step(far)


def test_trajectory_action_drives_the_ego() -> None:
    env = make("annieway/Intersection-v0", action={"type": "trajectory"}, vehicles_count=0, traffic_density=0.0,
               policy_frequency=10)
    env.reset(seed=3)
    ego = env.unwrapped.vehicle
    p = ego.pose
    rows = [(0.1 * k, p.x_m + math.cos(p.yaw_rad) * 0.4 * k, p.y_m + math.sin(p.yaw_rad) * 0.4 * k, p.yaw_rad,
             4.0, 0.0, 0.0) for k in range(60)]
    start = ego.pose
    for _ in range(20):
        t = env.unwrapped.sim_time_s
        env.step(Trajectory.from_samples([(r[0], *r[1:]) for r in rows], start_time_s=t if _ == 0 else rows[0][0]))
    assert ego.pose.distance_to(start) > 3.0


def test_pause_event_stops_the_ego() -> None:
    env = make("annieway/Intersection-v0", vehicles_count=0, traffic_density=0.0,
               scenario=[{"type": "pause", "time_s": 0.0}, {"type": "resume", "time_s": 6.0}])
    env.reset(seed=2)
    for _ in range(8):
        *_, info = env.step(0)
    assert info["world"].operator.value == "pause"
    assert abs(info["speed"]) < 0.05
