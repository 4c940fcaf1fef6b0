"""``annieway/LaneChange-v0``: a slow, stopped or blocked ego lane on a multi-lane or two-way road."""

from __future__ import annotations

from typing import Any

from annieway_gym.types import Mission, Pose2D
from annieway_gym.world.road_graph import RoadGraph
from envs.base import AnnieAbstractEnv
from envs.maps import graph_from_text, road_rndf
from envs.road_builder import RoutePath
from envs.traffic import IDMParams
from envs.world_adapter import ParkedCar, rectangle

ROADS = ("multi_lane", "two_way")
OBSTACLES = ("slow_lead", "stopped_vehicle", "blockade", "sight_shadow")


class LaneChangeEnv(AnnieAbstractEnv):
    """Get past something in the ego lane: change lanes, or overtake on the oncoming lane.

    ## Description
    A straight 400 m road generated as RNDF text and parsed by the project's reader: ``multi_lane``
    has two eastbound lanes, ``two_way`` one lane each way. In the ego lane ahead is a slow lead
    vehicle, a stopped vehicle, a road blockade, or (``sight_shadow``) a stopped truck that hides a
    vehicle behind it from the ego's view (the snapshot leaves out objects whose line of sight
    crosses the truck). ``neighbour_traffic`` NPCs drive in the neighbour lane, ``oncoming_traffic``
    NPCs in the oncoming lane.

    ## Action Space
    ``meta`` (default) ``Discrete(7)``, ``continuous`` ``Box(-1, 1, (2,))``, or ``trajectory``.

    ## Observation Space
    ``kinematics`` (default) or ``occupancy_grid`` (see ``envs.observations``).

    ## Rewards
    Weighted terms of ``info["rewards"]``: progress, speed, collision, checkpoint, success, offroad.

    ## Starting State
    The ego drives at 8 m/s in the rightmost eastbound lane, 30 m after the road's start.

    ## Episode End
    Terminated on a collision, at the end-of-road checkpoint, or off the road; truncated at ``duration``
    (default 150 s: enough to follow the 3 m/s slow lead to the checkpoint on the ``two_way`` road,
    where the double yellow centre line forbids overtaking a moving vehicle).

    ## Arguments
    ``road`` (``multi_lane`` | ``two_way``), ``obstacle`` (``slow_lead`` | ``stopped_vehicle`` |
    ``blockade`` | ``sight_shadow``), ``obstacle_distance_m``, ``neighbour_traffic``,
    ``oncoming_traffic``, plus the common keys.

    ## Version History
    * v0: initial version.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"road": "multi_lane", "obstacle": "slow_lead", "obstacle_distance_m": 60.0,
                       "neighbour_traffic": 3, "oncoming_traffic": 3, "vehicles_count": 0, "duration": 150.0})
        return config

    def _check_scene_config(self) -> None:
        c = self.config
        if c["road"] not in ROADS:
            raise ValueError(f"config key 'road' must be one of {ROADS}, got {c['road']!r}")
        if c["obstacle"] not in OBSTACLES:
            raise ValueError(f"config key 'obstacle' must be one of {OBSTACLES}, got {c['obstacle']!r}")
        for key in ("neighbour_traffic", "oncoming_traffic"):
            if not isinstance(c[key], int) or c[key] < 0:
                raise ValueError(f"config key {key!r} must be an integer >= 0")

    def _map_identity(self) -> Any:
        return self.config["road"]

    def _make_map(self) -> RoadGraph:
        text = road_rndf(2, 0) if self.config["road"] == "multi_lane" else road_rndf(1, 1)
        return graph_from_text(text, f"<road {self.config['road']}>")

    def _lane(self, lane: int) -> list[int]:
        return self.graph.lane_edges[(1, lane)]

    def _start(self) -> tuple[Pose2D, float, Mission]:
        x, y, h = RoutePath(self.graph, self._lane(1)).pose_at(30.0)
        return Pose2D(x, y, h), 8.0, Mission(checkpoints=(1,), name=f"lane change {self.config['obstacle']}")

    def _populate(self) -> None:
        rng = self.np_random
        view = self.ego_view()
        ego_lane = self._lane(1)
        ahead = 30.0 + float(self.config["obstacle_distance_m"])
        path = RoutePath(self.graph, ego_lane)
        kind = self.config["obstacle"]
        if kind == "slow_lead":
            self.traffic.spawn(ego_lane, rng, station_m=30.0 + 25.0, speed_mps=3.0,
                               idm=IDMParams(desired_speed_mps=3.0), ego=view)
        elif kind in ("stopped_vehicle", "sight_shadow"):
            length = 4.6 if kind == "stopped_vehicle" else 10.0
            x, y, h = path.pose_at(ahead)
            car = ParkedCar(9_000, Pose2D(x, y, h), length_m=length, width_m=2.2 if length > 5 else 1.9)
            self.parked.append(car)
            k, edge, st = path.edge_at(ahead)
            self.traffic.add_blockade(edge, st - length / 2, st + length / 2)
            if kind == "sight_shadow":
                import numpy as np

                self.occluders.append(np.array(rectangle(x, y, h, car.length_m, car.width_m)))
        elif kind == "blockade":
            _, edge, st = path.edge_at(ahead)
            self.place_blockade(edge, st)
        other = self._lane(2)
        n_side = int(self.config["neighbour_traffic"] if self.config["road"] == "multi_lane"
                     else self.config["oncoming_traffic"])
        other_len = RoutePath(self.graph, other).length_m
        for k in range(n_side):
            station = float(rng.uniform(0.0, other_len * 0.8))
            self.traffic.spawn(other, rng, station_m=station, ego=view, clearance_m=15.0)
            del k
        if kind == "sight_shadow":  # the hidden one: right behind the truck, in the other lane
            st = ahead + 8.0 if self.config["road"] == "multi_lane" else other_len - ahead - 10.0
            self.traffic.spawn(other, rng, station_m=max(st, 0.0), speed_mps=6.0, ego=view, clearance_m=6.0)
