"""The one place where simulator objects become the planner's contracts.

``episode_init`` gives ``EpisodeInit`` (road graph, mission, start pose) at reset; ``snapshot``
gives the ``WorldSnapshot`` of every step: the ego from its bicycle, NPCs and parked cars as
``TrackedObject`` (optionally hidden when a static obstacle shadows them), blockades and obstacles
as ``StaticObstacle`` polygons, and the operator signal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import (
    EpisodeInit,
    Mission,
    ObjectKind,
    OperatorSignal,
    Pose2D,
    StaticObstacle,
    TrackedObject,
    WorldSnapshot,
)
from annieway_gym.world.road_graph import RoadGraph
from envs.ego import EgoVehicle
from envs.traffic import TrafficManager


@dataclass(frozen=True, slots=True)
class ParkedCar:
    """A vehicle that never moves (parked in a spot, or a stopped car in the lane)."""

    object_id: int
    pose: Pose2D
    length_m: float = 4.6
    width_m: float = 1.9


def rectangle(x_m: float, y_m: float, yaw_rad: float, length_m: float, width_m: float
              ) -> tuple[tuple[float, float], ...]:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    out = []
    for lx, ly in ((0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5), (0.5, -0.5)):
        dx, dy = lx * length_m, ly * width_m
        out.append((x_m + c * dx - s * dy, y_m + s * dx + c * dy))
    return tuple(out)


def episode_init(graph: RoadGraph, mission: Mission, ego: EgoVehicle) -> EpisodeInit:
    return EpisodeInit(road_graph=graph, mission=mission, start_pose=ego.pose)


def _segment_hits_polygon(p: tuple[float, float], q: tuple[float, float], poly: np.ndarray) -> bool:
    """Does the segment p-q cross any edge of polygon ``poly`` ((K,2))?"""
    a, b = poly, np.roll(poly, -1, axis=0)
    d1 = (q[0] - p[0]) * (a[:, 1] - p[1]) - (q[1] - p[1]) * (a[:, 0] - p[0])
    d2 = (q[0] - p[0]) * (b[:, 1] - p[1]) - (q[1] - p[1]) * (b[:, 0] - p[0])
    d3 = (b[:, 0] - a[:, 0]) * (p[1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (p[0] - a[:, 0])
    d4 = (b[:, 0] - a[:, 0]) * (q[1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (q[0] - a[:, 0])
    return bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def snapshot(time_s: float, ego: EgoVehicle, traffic: TrafficManager, parked: Sequence[ParkedCar],
             obstacles: Sequence[StaticObstacle], operator: OperatorSignal | None,
             occluders: Sequence[np.ndarray] = ()) -> WorldSnapshot:
    """The world as the planner sees it; objects behind an ``occluders`` polygon are left out."""
    traffic.sync()
    eg = ego.state()
    eye = (eg.pose.x_m, eg.pose.y_m)
    objects: list[TrackedObject] = []
    # the pose lists behind ``traffic.xy`` and ``traffic.heading`` (the same floats), read directly
    for veh, x, y, h, v in zip(traffic.vehicles, traffic._x, traffic._y, traffic._h, traffic._v_list, strict=True):
        if occluders and any(_segment_hits_polygon(eye, (x, y), poly) for poly in occluders):
            continue
        objects.append(TrackedObject(object_id=veh.vehicle_id, pose=Pose2D(x, y, h), speed_mps=v,
                                     length_m=float(veh.LENGTH), width_m=float(veh.WIDTH), kind=ObjectKind.VEHICLE))
    for car in parked:
        objects.append(TrackedObject(object_id=car.object_id, pose=car.pose, speed_mps=0.0, length_m=car.length_m,
                                     width_m=car.width_m, kind=ObjectKind.VEHICLE))
    return WorldSnapshot(time_s=time_s, ego=eg, objects=tuple(objects), static_obstacles=tuple(obstacles),
                         operator=operator)
