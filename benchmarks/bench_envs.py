"""Simulated seconds per wall second, reset time, and make_vec throughput of the annieway envs.

``annieway/Intersection-v0`` runs against highway-env's ``intersection-v2`` in the same process,
with the same physics (15 Hz) and policy (1 Hz) frequencies and about the same vehicle count, the
ego idle (meta KEEP_LANE here, IDLE there); terminated episodes are reset and the reset time is
excluded, and so is every env's first step (printed: it loads the compiled traffic kernels, or
compiles them in the first process after an install). Also prints ``Mission-v0`` on the NQE map
with 20 traffic vehicles, every env's reset time, and policy steps per second of
``gymnasium.make_vec(..., num_envs=8, vectorization_mode="sync")``.
The ``continuous`` line (constant zero action) is the same scene without the kernel's trajectory
controller, which the meta action runs every 0.1 s; the difference is the controller's cost.

The Intersection-v0 variants and ``intersection-v2`` are stepped in ``--rounds`` alternating turns,
all in one process, so that every rate is measured under the same machine load (on a shared machine
the load can change by tens of percent between two measurements taken a few seconds apart); each
ratio is of totals over the whole run. Each env steps a fixed simulated duration (``--peer-sim-s``,
``--sim-s``: its first episodes from seed 0, the same in every run), so that two runs differ only
by the machine: with a fixed wall time the peer covered a different number of its episodes, whose
costs differ, from run to run.
Usage: ``python benchmarks/bench_envs.py [--peer-sim-s S] [--sim-s S] [--rounds R] [--seconds S]``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import annieway_gym  # noqa: F401  (registers the envs)


class Stepper:
    """One env stepped in blocks (the idle action), with the wall and CPU time of its steps.

    Resets after an episode end are excluded from the times, and recorded on their own.
    """

    def __init__(self, env_id: str, config: dict[str, Any], action: Any, seed: int = 0) -> None:
        self.env = gym.make(env_id, config=config)
        self.base: Any = self.env.unwrapped
        self.policy_hz = float(self.base.config["policy_frequency"])
        self.action = action
        self.seed = seed
        self.episode = 0
        self.steps, self.wall_s, self.cpu_s = 0, 0.0, 0.0
        self.counts: list[int] = []
        t0 = time.perf_counter()
        self.env.reset(seed=seed)
        self.resets = [time.perf_counter() - t0]
        # the first step is timed on its own: it loads (or, after an install, compiles) the traffic kernels
        t0 = time.perf_counter()
        self._done(*self.env.step(self.action)[2:4])
        self.first_step_s = time.perf_counter() - t0

    def run(self, seconds: float) -> None:
        """Step for about ``seconds`` of wall time."""
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            self._step()

    def run_steps(self, steps: int) -> None:
        """Step ``steps`` policy steps (the same episodes in every run of the benchmark)."""
        for _ in range(steps):
            self._step()

    def _step(self) -> None:
        t, c = time.perf_counter(), time.process_time()
        _, _, term, trunc, _ = self.env.step(self.action)
        self.wall_s += time.perf_counter() - t
        self.cpu_s += time.process_time() - c
        self.steps += 1
        self.counts.append(len(self.base.road.vehicles) - 1)
        self._done(term, trunc)

    def _done(self, term: bool, trunc: bool) -> None:
        """Reset after an episode end (timed on its own)."""
        if term or trunc:
            self.episode += 1
            t = time.perf_counter()
            self.env.reset(seed=self.seed + self.episode)
            self.resets.append(time.perf_counter() - t)

    def rates(self) -> tuple[float, float, float, float]:
        """(simulated s per wall s, mean vehicles, mean reset ms, simulated s per CPU s)."""
        sim_s = self.steps / self.policy_hz
        return (sim_s / max(self.wall_s, 1e-9), float(np.mean(self.counts)), 1000.0 * float(np.mean(self.resets)),
                sim_s / max(self.cpu_s, 1e-9))

    def close(self) -> None:
        self.env.close()


def interleaved(steppers: list[Stepper], sim_s: list[float], rounds: int) -> None:
    """Step each env for its ``sim_s`` simulated seconds, in ``rounds`` turns, so that all see the same load.

    Fixed simulated durations (not wall time) make every run step the same episodes of each env, so
    that run-to-run differences are the machine's, not a different mix of episodes.
    """
    for r in range(rounds):
        for st, total in zip(steppers, sim_s, strict=True):
            steps = round(total * st.policy_hz)
            st.run_steps(steps * (r + 1) // rounds - steps * r // rounds)


def sim_rate(env_id: str, config: dict[str, Any], action: Any, seconds: float, seed: int = 0
             ) -> tuple[float, float, float, float]:
    """(simulated s per wall s, mean vehicles, mean reset ms, simulated s per CPU s), resets excluded.

    The CPU-time rate is what the wall rate would be on an otherwise idle core: on a shared machine
    the wall rates of two envs measured a few seconds apart can differ by the load, not the code.
    """
    st = Stepper(env_id, config, action, seed)
    st.run(seconds)
    st.close()
    return st.rates()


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
    parser.add_argument("--peer-sim-s", type=float, default=120.0,
                        help="simulated seconds of intersection-v2 (its first episodes from seed 0)")
    parser.add_argument("--sim-s", type=float, default=2400.0,
                        help="simulated seconds of each Intersection-v0 variant (its first episodes from seed 0)")
    parser.add_argument("--rounds", type=int, default=12, help="turns of the interleaved envs")
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="wall seconds of stepping for Mission-v0 and make_vec")
    args = parser.parse_args()
    import highway_env  # noqa: F401  (registers intersection-v2)

    common = {"simulation_frequency": 15, "policy_frequency": 1}
    ours_cfg = {**common, "vehicles_count": 5, "max_vehicles": 10, "traffic_density": 8.0, "duration": 30.0}
    runs = (("annieway/Intersection-v0", ours_cfg, 0, ""),
            ("  same, judge off", {**ours_cfg, "judge": False}, 0, ""),
            ("  same, continuous [0,0]", {**ours_cfg, "action": {"type": "continuous"}}, np.zeros(2, dtype=np.float32),
             "  (no trajectory controller)"))
    peer_st = Stepper("intersection-v2", dict(common), 1)
    ours = [Stepper("annieway/Intersection-v0", cfg, action) for _, cfg, action, _ in runs]
    interleaved([peer_st, *ours], [args.peer_sim_s] + [args.sim_s] * len(ours), args.rounds)
    peer, peer_n, peer_reset, peer_cpu = peer_st.rates()
    print("                         sim-s/wall-s (sim-s/CPU-s)")
    print(f"intersection-v2          {peer:8.1f} ({peer_cpu:6.1f})  ({peer_n:.1f} vehicles, reset {peer_reset:.0f} ms)")
    for (label, _, _, note), st in zip(runs, ours, strict=True):
        rate, n, reset, cpu = st.rates()
        extra = f", reset {reset:.0f} ms, first step {1000.0 * st.first_step_s:.0f} ms" if not label.startswith(" ") \
            else ""
        print(f"{label:24s} {rate:8.1f} ({cpu:6.1f})  ({n:.1f} vehicles{extra})  ratio {rate / peer:.1f}x "
              f"(CPU {cpu / peer_cpu:.1f}x, target >= 20x){note}")
    for st in (peer_st, *ours):
        st.close()
    mission, m_n, m_reset, m_cpu = sim_rate("annieway/Mission-v0", {**common, "vehicles_count": 20}, 0, args.seconds)
    print(f"annieway/Mission-v0 NQE  {mission:8.1f} ({m_cpu:6.1f})  ({m_n:.1f} vehicles, reset {m_reset:.0f} ms)")
    for env_id in ("annieway/Intersection-v0", "annieway/LaneChange-v0", "annieway/Zone-v0", "annieway/Mission-v0"):
        print(f"reset {env_id:26s} {reset_ms(env_id, {}):7.1f} ms")
    vec = vec_rate("annieway/Intersection-v0", args.seconds)
    print(f"make_vec(Intersection-v0, 8, sync): {vec:.0f} policy steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
