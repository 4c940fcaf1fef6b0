"""``annieway/Zone-v0``: a parking lot (an RNDF zone) with parked cars and obstacles."""

from __future__ import annotations

from typing import Any

import numpy as np

from annieway_gym.types import Mission, Pose2D, StaticObstacle
from annieway_gym.world.road_graph import RoadGraph
from envs.base import AnnieAbstractEnv
from envs.maps import graph_from_text, parking_rndf
from envs.road_builder import RoutePath
from envs.world_adapter import ParkedCar, rectangle


class ZoneEnv(AnnieAbstractEnv):
    """Enter a parking lot, park forward in the given spot, reverse out and drive to the exit.

    ## Description
    The lot is an RNDF zone (perimeter, entry and exit, a row of spots) generated as RNDF text and
    parsed by the project's reader; a two-way access road leads in and out. Other spots hold
    parked cars (``parked_ratio``); ``obstacles_count`` boxes stand in the lot. The mission's
    checkpoints are the spot's centre, then the end of the outbound lane.

    ## Action Space
    ``trajectory`` is the natural one here (a planner emits DRIVE and REVERSE trajectories);
    ``meta`` (default, forward only) and ``continuous`` are available.

    ## Observation Space
    ``kinematics`` (default) or ``occupancy_grid``; parked cars appear as vehicles.

    ## Rewards
    Weighted terms of ``info["rewards"]``: progress, speed, collision, checkpoint, success, offroad.

    ## Starting State
    The ego stands at the start of the inbound access lane.

    ## Episode End
    Terminated on a collision (with cars or obstacles), after the exit checkpoint, or off road and
    outside the zone; truncated at ``duration``.

    ## Arguments
    ``spot`` (1-based spot number, or 0 for a random one), ``spots_count``, ``parked_ratio``,
    ``obstacles_count``, plus the common keys.

    ## Version History
    * v0: initial version.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"spot": 0, "spots_count": 8, "parked_ratio": 0.5, "obstacles_count": 2, "vehicles_count": 0,
                       "duration": 120.0, "checkpoint_radius_m": 1.5})
        return config

    def _check_scene_config(self) -> None:
        c = self.config
        if not isinstance(c["spots_count"], int) or not 1 <= c["spots_count"] <= 20:
            raise ValueError("config key 'spots_count' must be an integer in [1, 20]")
        if not isinstance(c["spot"], int) or not 0 <= c["spot"] <= c["spots_count"]:
            raise ValueError(f"config key 'spot' must be 0 (random) or a spot number 1..{c['spots_count']}")
        if not (isinstance(c["parked_ratio"], int | float) and 0 <= c["parked_ratio"] <= 1):
            raise ValueError("config key 'parked_ratio' must be in [0, 1]")

    def _map_identity(self) -> Any:
        return int(self.config["spots_count"])

    def _make_map(self) -> RoadGraph:
        return graph_from_text(parking_rndf(int(self.config["spots_count"])), "<parking lot>")

    def _start(self) -> tuple[Pose2D, float, Mission]:
        n = int(self.config["spots_count"])
        spot = int(self.config["spot"]) or int(self.np_random.integers(1, n + 1))
        self.target_spot = spot
        x, y, h = RoutePath(self.graph, self.graph.lane_edges[(1, 1)]).pose_at(5.0)
        return Pose2D(x, y, h), 0.0, Mission(checkpoints=(10 + spot, 2), name=f"park in spot {spot}")

    def _populate(self) -> None:
        rng = self.np_random
        g = self.graph
        zone = next(iter(g.zones.values()))
        for number, (wp1, wp2) in sorted(zone.spots.items()):
            if number == self.target_spot or rng.random() >= float(self.config["parked_ratio"]):
                continue
            a, b = g.nodes[wp1], g.nodes[wp2]
            yaw = float(np.arctan2(b.y_m - a.y_m, b.x_m - a.x_m))
            self.parked.append(ParkedCar(8_000 + number, Pose2D(b.x_m, b.y_m, yaw), 4.5, 1.8))
        per = zone.perimeter_xy_m
        x0, x1 = float(per[:, 0].min()), float(per[:, 0].max())
        y0 = float(per[:, 1].min())
        for k in range(int(self.config["obstacles_count"])):
            x = float(rng.uniform(x0 + 25.0, x1 - 5.0))
            y = float(rng.uniform(y0 + 2.0, y0 + 7.0))
            self.obstacles.append(StaticObstacle(11_000 + k, rectangle(x, y, float(rng.uniform(0, np.pi)), 2.0, 1.0)))
