"""Hand-made episodes for the judge tests: vehicles moving along real lanes of the DARPA sample RNDF.

Motions are piecewise constant acceleration, evaluated exactly at the frame times, so that where a
vehicle stops (and so the answer the judge must give) is known in closed form.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from annieway_gym.types import EgoState, Gear, Mission, OperatorSignal, Pose2D, TrackedObject, WorldSnapshot
from annieway_gym.world.geometry import cumulative_length
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import RoadGraph
from tests.conftest import SAMPLE_MDF, SAMPLE_RNDF

EGO_LENGTH_M = 4.8
DT_S = 0.1


@lru_cache(maxsize=1)
def sample_graph() -> RoadGraph:
    return RoadGraph.from_files(SAMPLE_RNDF, SAMPLE_MDF)


def sample_mission(checkpoints: Sequence[int]) -> Mission:
    limits = read_mdf(SAMPLE_MDF, sample_graph().rndf).to_mission().speed_limits
    return Mission(tuple(checkpoints), limits)


def lane_station(lane: tuple[int, int], node_name: str) -> float:
    """Arc length along an RNDF lane from its first waypoint to ``node_name``."""
    g = sample_graph()
    s = 0.0
    for e in g.lane_edges[lane]:
        if g.nodes[g.edges[e].src].name == node_name:
            return s
        s += g.edges[e].length_m
        if g.nodes[g.edges[e].dst].name == node_name:
            return s
    raise KeyError(node_name)


@dataclass(frozen=True)
class Motion:
    """Station along a path from constant-acceleration pieces ``(duration_s, accel_mps2)``; then it holds speed."""

    s0_m: float
    v0_mps: float
    pieces: tuple[tuple[float, float], ...] = ()

    def at(self, t_s: float) -> tuple[float, float, float]:
        s, v, t = self.s0_m, self.v0_mps, 0.0
        for dur, acc in self.pieces:
            if t_s <= t + dur:
                tau = t_s - t
                return s + v * tau + 0.5 * acc * tau * tau, v + acc * tau, acc
            s += v * dur + 0.5 * acc * dur * dur
            v += acc * dur
            t += dur
        return s + v * (t_s - t), v, 0.0


def stop_at(s_start_m: float, v_mps: float, s_stop_m: float, decel_mps2: float = 2.0, wait_s: float = 0.0,
            then_accel_mps2: float = 0.0, then_s: float = 0.0, t_cruise_min_s: float = 0.0) -> Motion:
    """Cruise at ``v_mps``, brake to stand exactly at ``s_stop_m``, wait, then accelerate for ``then_s``."""
    brake = v_mps * v_mps / (2.0 * decel_mps2)
    cruise = (s_stop_m - s_start_m - brake) / v_mps
    assert cruise >= t_cruise_min_s, "start too close to stop"
    pieces = [(cruise, 0.0), (v_mps / decel_mps2, -decel_mps2)]
    if wait_s > 0:
        pieces.append((wait_s, 0.0))
    if then_s > 0:
        pieces.append((then_s, then_accel_mps2))
    return Motion(s_start_m, v_mps, tuple(pieces))


class Path:
    """A polyline with a lateral offset profile; poses of a box centre at a station."""

    def __init__(self, points: np.ndarray, offset: Callable[[float], float] | None = None) -> None:
        self.points = np.asarray(points, dtype=float)
        self.cum = cumulative_length(self.points)
        self.offset = offset or (lambda s: 0.0)

    @classmethod
    def lane(cls, lane: tuple[int, int], offset: Callable[[float], float] | None = None) -> Path:
        return cls(sample_graph().lane_polyline(lane), offset)

    def _base(self, s: float) -> tuple[float, float, float]:
        s = min(max(s, 0.0), float(self.cum[-1]))
        i = int(np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, len(self.points) - 2))
        seg = self.points[i + 1] - self.points[i]
        ds = max(float(self.cum[i + 1] - self.cum[i]), 1e-9)
        p = self.points[i] + seg * (s - float(self.cum[i])) / ds
        return float(p[0]), float(p[1]), math.atan2(seg[1], seg[0])

    def pose(self, s: float) -> Pose2D:
        x, y, yaw = self._base(s)
        d = self.offset(s)
        slope = (self.offset(s + 0.05) - self.offset(s - 0.05)) / 0.1
        return Pose2D(x - d * math.sin(yaw), y + d * math.cos(yaw), yaw + math.atan(slope))


@dataclass
class Actor:
    """A vehicle on a path; the ego is the actor without an id."""

    path: Path
    motion: Motion
    object_id: int | None = None
    length_m: float = EGO_LENGTH_M
    width_m: float = 1.8
    # the station is of the centre unless front=True (then the front bumper is at the station)
    front: bool = True

    def state(self, t_s: float) -> tuple[Pose2D, float, float]:
        s, v, a = self.motion.at(t_s)
        centre = s - self.length_m / 2.0 if self.front else s
        return self.path.pose(centre), max(v, 0.0), a


def episode(ego: Actor, others: Sequence[Actor] = (), duration_s: float = 20.0, dt_s: float = DT_S,
            gear: Callable[[float], Gear] | None = None,
            operator: Callable[[float], OperatorSignal | None] | None = None) -> list[WorldSnapshot]:
    frames = []
    n = round(duration_s / dt_s)
    for k in range(n + 1):
        t = k * dt_s
        pose, v, a = ego.state(t)
        ego_state = EgoState(pose, v, a, 0.0, gear(t) if gear else Gear.DRIVE, ego.length_m, ego.width_m)
        objs = []
        for o in others:
            op, ov, oa = o.state(t)
            assert o.object_id is not None
            objs.append(TrackedObject(o.object_id, op, ov, o.length_m, o.width_m, accel_mps2=oa))
        frames.append(WorldSnapshot(t, ego_state, tuple(objs), operator=operator(t) if operator else None))
    return frames
