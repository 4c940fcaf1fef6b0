"""``annieway/Mission-v0``: any RNDF + MDF, with traffic, stop-line intersections, blockades and pauses."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from annieway_gym import DARPA_DIR
from annieway_gym.routing import MissionPlanner, RouteError
from annieway_gym.types import Mission, Pose2D
from annieway_gym.world.mdf import read_mdf
from annieway_gym.world.road_graph import EdgeKind, RoadGraph
from envs.base import AnnieAbstractEnv
from envs.scenario import PauseEgo, ResumeEgo

DEFAULT_RNDF = DARPA_DIR / "nqe_rndf_2007-10-15.txt"
DEFAULT_MDF = DARPA_DIR / "nqe_area_a_mdf.txt"
NPC_ROUTE_M = 500.0


class MissionEnv(AnnieAbstractEnv):
    """Drive a DARPA mission: the MDF's checkpoints in order over the RNDF's road network.

    ## Description
    The map is read from ``rndf`` (default: the 2007 NQE RNDF) and the mission from ``mdf``
    (default: NQE area A). ``vehicles_count`` NPCs drive random routes over the lanes and obey
    stop lines and right of way; finished NPCs are replaced away from the ego.
    ``blockades_count`` blockades are placed on lanes of the ego's route, each one leaving the
    mission feasible (a U-turn or another road gets round it); the planner is not told where they are
    (``info["episode"]``'s road graph has no edge marked blocked), it has to find them. Where no
    further lane leaves the mission feasible fewer are placed: the reset's ``info["blockades_placed"]``
    names the lanes that got one (ground truth for evaluation, not planner input). ``pauses``
    (``[[t_pause_s, t_resume_s], ...]``) or scenario events pause the ego as DARPA's radio does.

    ## Action Space
    ``meta`` (default) ``Discrete(7)``, ``continuous`` ``Box(-1, 1, (2,))``, or ``trajectory``.

    ## Observation Space
    ``kinematics`` (default) or ``occupancy_grid``.

    ## Rewards
    Weighted terms of ``info["rewards"]``: progress, speed, collision, checkpoint, success, offroad.

    ## Starting State
    The ego stands on the first checkpoint of the mission (DARPA's start chute).

    ## Episode End
    Terminated on a collision, after the last checkpoint, or off road; truncated at ``duration``
    (default "auto": 1.5 x the route's expected travel time plus 60 s; with blockades also 1.5 x the
    expected time of the route around them plus a minute per blockade).

    ## Arguments
    ``rndf``, ``mdf`` (file paths), ``vehicles_count``, ``blockades_count``, ``pauses``, plus the
    common keys.

    ## Version History
    * v0: initial version.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"rndf": str(DEFAULT_RNDF), "mdf": str(DEFAULT_MDF), "vehicles_count": 10,
                       "blockades_count": 0, "pauses": [], "duration": "auto"})
        return config

    def _check_scene_config(self) -> None:
        c = self.config
        for key in ("rndf", "mdf"):
            path = Path(str(c[key]))
            if not path.is_file():
                raise ValueError(f"config key {key!r}: file {str(path)!r} does not exist")
        for pair in c["pauses"]:
            if not (isinstance(pair, list | tuple) and len(pair) == 2 and 0 <= pair[0] < pair[1]):
                raise ValueError(f"config key 'pauses' needs [t_pause_s, t_resume_s] pairs, got {pair!r}")

    def _map_identity(self) -> Any:
        return (str(self.config["rndf"]), str(self.config["mdf"]))

    def _make_map(self) -> RoadGraph:
        graph = RoadGraph.from_files(self.config["rndf"], self.config["mdf"])
        self._mission = read_mdf(self.config["mdf"], graph.rndf).to_mission()
        self._drivable = [e.index for e in graph.edges if e.kind is EdgeKind.LANE and e.length_m > 5.0]
        return graph

    def _start(self) -> tuple[Pose2D, float, Mission]:
        g = self.graph
        node = g.nodes[g.checkpoint_node[self._mission.checkpoints[0]]]
        return Pose2D(node.x_m, node.y_m, node.heading_rad), 0.0, self._mission

    def _random_route(self, start_edge: int) -> list[int]:
        g = self.graph
        rng = self.np_random
        edges, total = [start_edge], g.edges[start_edge].length_m
        while total < NPC_ROUTE_M:
            nxt = [o for o in g.out_edges[g.edges[edges[-1]].dst]
                   if g.edges[o].kind in (EdgeKind.LANE, EdgeKind.VIRTUAL) and o not in self._blockaded]
            if not nxt:
                break
            e = nxt[int(rng.integers(len(nxt)))]
            edges.append(e)
            total += g.edges[e].length_m
        return edges

    def _spawn_one(self, min_ego_distance_m: float) -> None:
        rng = self.np_random
        view = self.ego_view()
        for _ in range(10):
            e = self._drivable[int(rng.integers(len(self._drivable)))]
            x, y = self.graph.edges[e].polyline[0]
            if abs(x - view.x_m) + abs(y - view.y_m) < min_ego_distance_m:
                continue
            if self.traffic.spawn(self._random_route(e), rng, ego=view, clearance_m=15.0):
                return

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        obs, info = super().reset(seed=seed, options=options)
        info["blockades_placed"] = [self.graph.edge_name(e) for e in sorted(self._blockaded)]
        return obs, info

    def _populate(self) -> None:
        self._blockaded: set[int] = set()
        if self.route is not None and self.config["blockades_count"]:
            self._place_blockades(int(self.config["blockades_count"]))
        for _ in range(int(self.config["vehicles_count"])):
            self._spawn_one(40.0)
        for t0, t1 in self.config["pauses"]:
            self._events.extend([PauseEgo(float(t0)), ResumeEgo(float(t1))])
        self._events.sort(key=lambda ev: ev.time_s)

    def _place_blockades(self, count: int) -> None:
        """Blockades on lanes of the ego's route, each leaving the mission feasible (as DARPA's did): the
        planner must find them and replan around them (U-turn, other roads). The road graph the planner
        gets is not marked: only NPC routes avoid the blockaded lanes."""
        assert self.route is not None
        g = self.graph
        lanes = [e for e in self.route.edges[5:] if g.edges[e].kind is EdgeKind.LANE and g.edges[e].length_m > 15.0]
        rng = self.np_random
        order = [int(k) for k in rng.permutation(len(lanes))] if lanes else []
        start = self.vehicle.pose
        planner = MissionPlanner(g)
        detour_s = 0.0
        for k in order:
            if len(self._blockaded) >= count:
                break
            edge = lanes[k]
            for e in (*self._blockaded, edge):
                g.mark_blocked(e)
            try:
                detour_s = planner.plan(self._mission, start).expected_time_s
                feasible = True
            except RouteError:
                feasible = False
            finally:
                g.clear_blocked()
            if feasible:
                self._blockaded.add(edge)
                self.place_blockade(edge, g.edges[edge].length_m / 2)
        if self._blockaded and self.config["duration"] == "auto":
            # the car finds a blockade only when it gets there, then turns and takes the way round: allow
            # for the whole route around the blockades on top of the route itself, and a minute at each
            self.episode_duration_s += 1.5 * detour_s + 60.0 * len(self._blockaded)

    def _spawn(self, dt_s: float) -> None:
        missing = int(self.config["vehicles_count"]) - len(self.traffic.vehicles)
        if missing > 0 and self.np_random.random() < 2.0 * dt_s:
            self._spawn_one(60.0)
