"""Simulated seconds per wall second, reset time, and make_vec throughput of the annieway envs.

``annieway/Intersection-v0`` runs against highway-env's ``intersection-v2`` in the same process,
with the same physics (15 Hz) and policy (1 Hz) frequencies and about the same vehicle count, the
ego idle (meta KEEP_LANE here, IDLE there); terminated episodes are reset and the reset time is
excluded. Also prints ``Mission-v0`` on the NQE map with 20 traffic vehicles, every env's reset
time, and policy steps per second of ``gymnasium.make_vec(..., num_envs=8, vectorization_mode="sync")``.
The ``continuous`` line (constant zero action) is the same scene without the kernel's trajectory
controller, which the meta action runs every 0.1 s; the difference is the controller's cost.
Usage: ``python benchmarks/bench_envs.py [--seconds S]``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import annieway_gym  # noqa: F401  (registers the envs)


def sim_rate(env_id: str, config: dict[str, Any], action: Any, seconds: float, seed: int = 0
             ) -> tuple[float, float, float]:
    """(simulated s per wall s, mean vehicles, mean reset ms), resets excluded from the rate."""
    env = gym.make(env_id, config=config)
    policy_hz = float(env.unwrapped.config["policy_frequency"])
    resets: list[float] = []
    t0 = time.perf_counter()
    env.reset(seed=seed)
    resets.append(time.perf_counter() - t0)
    steps, sim_wall, counts = 0, 0.0, []
    episode = 0
    while sim_wall < seconds:
        t = time.perf_counter()
        _, _, term, trunc, _ = env.step(action)
        sim_wall += time.perf_counter() - t
        steps += 1
        counts.append(len(env.unwrapped.road.vehicles) - 1)
        if term or trunc:
            episode += 1
            t = time.perf_counter()
            env.reset(seed=seed + episode)
            resets.append(time.perf_counter() - t)
    env.close()
    return steps / policy_hz / sim_wall, float(np.mean(counts)), 1000.0 * float(np.mean(resets))


def reset_ms(env_id: str, config: dict[str, Any], n: int = 5) -> float:
    env = gym.make(env_id, config=config)
    env.reset(seed=0)
    t = time.perf_counter()
    for k in range(n):
        env.reset(seed=k + 1)
    env.close()
    return 1000.0 * (time.perf_counter() - t) / n


def vec_rate(env_id: str, seconds: float) -> float:
    envs = gym.make_vec(env_id, num_envs=8, vectorization_mode="sync")
    envs.reset(seed=0)
    actions = np.zeros(8, dtype=np.int64)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        envs.step(actions)
        n += 8
    rate = n / (time.perf_counter() - t0)
    envs.close()
    return rate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall seconds of stepping per measurement")
    args = parser.parse_args()
    import highway_env  # noqa: F401  (registers intersection-v2)

    common = {"simulation_frequency": 15, "policy_frequency": 1}
    peer, peer_n, peer_reset = sim_rate("intersection-v2", dict(common), 1, args.seconds)
    ours_cfg = {**common, "vehicles_count": 5, "max_vehicles": 10, "traffic_density": 8.0, "duration": 30.0}
    ours, ours_n, ours_reset = sim_rate("annieway/Intersection-v0", ours_cfg, 0, args.seconds)
    bare, bare_n, _ = sim_rate("annieway/Intersection-v0", {**ours_cfg, "judge": False}, 0, args.seconds)
    print(f"intersection-v2          {peer:8.1f} sim-s/wall-s  ({peer_n:.1f} vehicles, reset {peer_reset:.0f} ms)")
    print(f"annieway/Intersection-v0 {ours:8.1f} sim-s/wall-s  ({ours_n:.1f} vehicles, reset {ours_reset:.0f} ms)"
          f"  ratio {ours / peer:.1f}x (target >= 20x)")
    print(f"  same, judge off        {bare:8.1f} sim-s/wall-s  ({bare_n:.1f} vehicles)  ratio {bare / peer:.1f}x")
    cont_cfg = {**ours_cfg, "action": {"type": "continuous"}}
    cont, cont_n, _ = sim_rate("annieway/Intersection-v0", cont_cfg, np.zeros(2, dtype=np.float32), args.seconds)
    print(f"  same, continuous [0,0] {cont:8.1f} sim-s/wall-s  ({cont_n:.1f} vehicles)  ratio {cont / peer:.1f}x"
          "  (no trajectory controller)")
    mission, m_n, m_reset = sim_rate("annieway/Mission-v0", {**common, "vehicles_count": 20}, 0, args.seconds)
    print(f"annieway/Mission-v0 NQE  {mission:8.1f} sim-s/wall-s  ({m_n:.1f} vehicles, reset {m_reset:.0f} ms)")
    for env_id in ("annieway/Intersection-v0", "annieway/LaneChange-v0", "annieway/Zone-v0", "annieway/Mission-v0"):
        print(f"reset {env_id:26s} {reset_ms(env_id, {}):7.1f} ms")
    vec = vec_rate("annieway/Intersection-v0", args.seconds)
    print(f"make_vec(Intersection-v0, 8, sync): {vec:.0f} policy steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
