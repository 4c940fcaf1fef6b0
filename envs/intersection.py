"""``annieway/Intersection-v0``: a 4-way stop, or a priority intersection, with rule-obeying traffic."""

from __future__ import annotations

import math
from typing import Any

from annieway_gym.types import Mission, Pose2D
from annieway_gym.world.road_graph import RoadGraph
from envs.base import AnnieAbstractEnv
from envs.maps import ARMS, graph_from_text, intersection_rndf
from envs.road_builder import RoutePath

MANEUVERS = ("left", "right", "straight")


class IntersectionEnv(AnnieAbstractEnv):
    """Cross an intersection of four two-lane arms, obeying stop lines and right of way.

    ## Description
    The map is an RNDF generated at construction (``envs.maps.intersection_rndf``) and parsed by
    the project's reader, so the planner receives a real ``RoadGraph``. Layout ``all_way_stop``:
    every entry has a stop line; NPCs arrive at random times, stop fully and go in arrival order
    (first come, first served). Layout ``priority``: the east-west road has priority, north and
    south entries stop and yield (gap acceptance). The ego approaches from the south (yield road)
    or, with ``ego_road="priority"``, from the west on the priority road, e.g. turning left across
    oncoming traffic.

    ## Action Space
    ``meta`` (default): ``Discrete(7)`` keep lane, faster, slower, lane left, lane right, stop,
    go. ``continuous``: ``Box(-1, 1, (2,))`` acceleration and steering. ``trajectory``: an
    ``annieway_gym.types.Trajectory`` tracked by ``annieway_gym.control.TrajectoryController``.

    ## Observation Space
    ``kinematics`` (default): ``Box(-1, 1, (10 + 7 * vehicles_count,), float32)`` (ego, route
    features, nearest vehicles in the ego frame; see ``envs.observations``). ``occupancy_grid``:
    ``Box(-1, 1, (3, H, W))``.

    ## Rewards
    A weighted sum (``reward_weights``) of the terms in ``info["rewards"]``: ``progress`` along
    the route, ``speed``, ``collision``, ``checkpoint``, ``success``, ``offroad``.

    ## Starting State
    The ego stands or rolls (0-6 m/s) on its entry lane 25-45 m before the stop line;
    ``vehicles_count`` NPCs are placed on the entry lanes. ``info["episode"]`` holds the
    ``EpisodeInit``.

    ## Episode End
    Terminated on a collision (``terminate_on_collision``), on reaching the exit checkpoint, or
    more than ``offroad_terminal_m`` off every lane. Truncated after ``duration`` seconds.

    ## Arguments
    ``layout`` (``all_way_stop`` | ``priority``), ``ego_road`` (``yield`` | ``priority``),
    ``maneuver`` (``left`` | ``right`` | ``straight`` | ``random``), ``traffic_density`` (arrivals
    per minute per entry), ``vehicles_count`` (NPCs at reset), ``max_vehicles``, ``arm_length_m``,
    plus the common keys (``simulation_frequency``, ``policy_frequency``, ``duration``,
    ``observation``, ``action``, ``scenario``, ``reward_weights``, ``screen_width``, ...).

    ## Version History
    * v0: initial version.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"layout": "all_way_stop", "ego_road": "yield", "maneuver": "left", "traffic_density": 6.0,
                       "vehicles_count": 4, "max_vehicles": 10, "arm_length_m": 80.0, "duration": 50.0})
        return config

    def _check_scene_config(self) -> None:
        c = self.config
        if c["layout"] not in ("all_way_stop", "priority"):
            raise ValueError(f"config key 'layout' must be 'all_way_stop' or 'priority', got {c['layout']!r}")
        if c["ego_road"] not in ("yield", "priority"):
            raise ValueError(f"config key 'ego_road' must be 'yield' or 'priority', got {c['ego_road']!r}")
        if c["maneuver"] not in (*MANEUVERS, "random"):
            raise ValueError(f"config key 'maneuver' must be one of left, right, straight, random, "
                             f"got {c['maneuver']!r}")
        if not (isinstance(c["traffic_density"], int | float) and c["traffic_density"] >= 0):
            raise ValueError("config key 'traffic_density' must be a number >= 0 (arrivals per minute per entry)")
        if not (isinstance(c["arm_length_m"], int | float) and c["arm_length_m"] >= 40):
            raise ValueError("config key 'arm_length_m' must be >= 40")

    def _map_identity(self) -> Any:
        return (self.config["layout"], float(self.config["arm_length_m"]))

    def _make_map(self) -> RoadGraph:
        text = intersection_rndf(self.config["layout"], float(self.config["arm_length_m"]))
        return graph_from_text(text, f"<intersection {self.config['layout']}>")

    # --- routes ---------------------------------------------------------------------------------
    def npc_route(self, arm: int, exit_arm: int) -> list[int]:
        g = self.graph
        via = g.edge_between(f"{arm + 1}.1.4", f"{exit_arm + 1}.2.1").index
        return [*g.lane_edges[(arm + 1, 1)], via, *g.lane_edges[(exit_arm + 1, 2)]]

    def _ego_arm(self) -> int:
        if self.config["layout"] == "priority" and self.config["ego_road"] == "priority":
            return ARMS.index("west")
        return ARMS.index("south")

    def _start(self) -> tuple[Pose2D, float, Mission]:
        rng = self.np_random
        arm = self._ego_arm()
        maneuver = self.config["maneuver"]
        if maneuver == "random":
            maneuver = MANEUVERS[int(rng.integers(3))]
        self.ego_maneuver = maneuver
        exit_arm = {"left": (arm - 1) % 4, "right": (arm + 1) % 4, "straight": (arm + 2) % 4}[maneuver]
        path = RoutePath(self.graph, self.graph.lane_edges[(arm + 1, 1)])
        s = path.length_m - float(rng.uniform(25.0, 45.0))
        x, y, h = path.pose_at(s)
        speed = float(rng.uniform(0.0, 6.0))
        return Pose2D(x, y, h), speed, Mission(checkpoints=(1 + exit_arm,), name=f"intersection {maneuver}")

    def _random_route(self) -> tuple[int, list[int]]:
        rng = self.np_random
        arm = int(rng.integers(4))
        exit_arm = (arm + 1 + int(rng.integers(3))) % 4
        return arm, self.npc_route(arm, exit_arm)

    def _populate(self) -> None:
        rng = self.np_random
        view = self.ego_view()
        for _ in range(int(self.config["vehicles_count"])):
            for _attempt in range(10):
                _, edges = self._random_route()
                approach = sum(self.graph.edges[e].length_m for e in edges[:3])
                station = float(rng.uniform(0.0, max(approach - 20.0, 1.0)))
                to_line = approach - station
                speed = min(float(self.config["npc_speed_mps"]), math.sqrt(2.0 * 1.5 * max(to_line - 8.0, 0.0)))
                if self.traffic.spawn(edges, rng, station_m=station, speed_mps=speed, ego=view, clearance_m=14.0):
                    break

    def _spawn(self, dt_s: float) -> None:
        rate = float(self.config["traffic_density"]) / 60.0
        if rate <= 0 or len(self.traffic.vehicles) >= int(self.config["max_vehicles"]):
            return
        rng = self.np_random
        if rng.random() < 4 * rate * dt_s:
            _, edges = self._random_route()
            self.traffic.spawn(edges, rng, station_m=0.0, ego=self.ego_view(), clearance_m=15.0)
