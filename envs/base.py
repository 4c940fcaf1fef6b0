"""The base of every annieway env: config checking, the scene lifecycle, the frame loop, the info dict.

``AnnieAbstractEnv`` subclasses highway-env's ``AbstractEnv`` (its config conventions, lanes,
vehicles and renderer) but runs its own frame loop: the ego is stepped by the action type's
``ControlCommand``, NPCs by the :class:`TrafficManager` (arrays, routes, rules), and nothing calls
highway-env's global nearest-lane search or its pairwise ``neighbour_vehicles``.

Subclasses provide the map (``_make_map``), the start pose and mission (``_start``) and the
population (``_populate``, optional ``_spawn`` every frame). Every ``reset`` puts an
``EpisodeInit`` in ``info["episode"]``; every step a ``WorldSnapshot`` in ``info["world"]``, the
named reward terms in ``info["rewards"]`` and, at the episode's end, the judge's report in
``info["judge"]``. Seeds come only through ``reset(seed=...)`` (``self.np_random``).
"""

from __future__ import annotations

import copy
import importlib
import inspect
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.road import Road
from shapely import LineString, Point, Polygon

from annieway_gym.routing import MissionPlanner, Route, RouteError
from annieway_gym.types import EpisodeInit, Mission, OperatorSignal, Pose2D, StaticObstacle, WorldSnapshot
from annieway_gym.world.road_graph import EdgeKind, NodeKind, RoadGraph
from envs.actions import ACTION_TYPES, AnnieActionType
from envs.ego import EgoVehicle
from envs.observations import OBSERVATION_TYPES, AnnieObservation
from envs.road_builder import LaneTracker, RoadNetworkIndex, RoutePath, build_network
from envs.scenario import PauseEgo, PlaceBlockade, ResumeEgo, Scenario, SpawnVehicle, StallVehicle, load_scenario
from envs.traffic import EgoView, TrafficManager
from envs.world_adapter import ParkedCar, episode_init, rectangle, snapshot

DEFAULT_REWARD_WEIGHTS = {"progress": 1.0, "speed": 0.0, "collision": -5.0, "checkpoint": 1.0, "success": 5.0,
                          "offroad": -5.0}


class AnnieAbstractEnv(AbstractEnv):
    """Shared machinery; see the module docstring. Not registered itself."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    # --- config -------------------------------------------------------------------------------
    @classmethod
    def default_config(cls) -> dict:
        return {
            "observation": {"type": "kinematics", "vehicles_count": 8},
            "action": {"type": "meta"},
            "simulation_frequency": 10,
            "policy_frequency": 2,
            "duration": 40.0,
            "vehicles_count": 6,
            "npc_speed_mps": 10.0,
            "ego_precedence_timeout_s": 8.0,
            "terminate_on_collision": True,
            "offroad_terminal_m": 8.0,
            "checkpoint_radius_m": 3.0,
            "reward_weights": dict(DEFAULT_REWARD_WEIGHTS),
            "scenario": None,
            "judge": True,
            "screen_width": 600,
            "screen_height": 600,
            "scaling": 4.0,
            "centering_position": [0.5, 0.5],
            "show_trajectories": False,
            "render_agent": True,
            "offscreen_rendering": None,
            "manual_control": False,
            "real_time_rendering": False,
            "neighbour_vehicles_connected_lanes": False,
        }

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported "
                             f"(use one of {self.metadata['render_modes']})")
        self._graph: RoadGraph | None = None
        self._map_key: Any = None
        self.sim_time_s = 0.0
        super().__init__(config, render_mode)

    def configure(self, config: dict | None) -> None:
        if config:
            if not isinstance(config, Mapping):
                raise ValueError(f"config must be a mapping, got {type(config).__name__}")
            known = self.default_config()
            for key, value in config.items():
                if key not in known:
                    raise ValueError(f"unknown config key {key!r} for {type(self).__name__} "
                                     f"(known keys: {', '.join(sorted(known))})")
                if key == "reward_weights":
                    bad = sorted(set(value) - set(DEFAULT_REWARD_WEIGHTS))
                    if bad:
                        raise ValueError(f"unknown reward term {bad[0]!r} in config key 'reward_weights' "
                                         f"(terms: {', '.join(DEFAULT_REWARD_WEIGHTS)})")
                    value = {**DEFAULT_REWARD_WEIGHTS, **value}
                self.config[key] = copy.deepcopy(value)
            self._check_config()
        if self.config["offscreen_rendering"] is None:
            self.config["offscreen_rendering"] = self.render_mode != "human"

    def _check_config(self) -> None:
        c = self.config
        for key in ("simulation_frequency", "policy_frequency"):
            if not isinstance(c[key], int) or c[key] <= 0:
                raise ValueError(f"config key {key!r} must be a positive integer, got {c[key]!r}")
        if c["simulation_frequency"] % c["policy_frequency"]:
            raise ValueError("config key 'simulation_frequency' must be a multiple of 'policy_frequency'")
        if c["duration"] != "auto" and not (isinstance(c["duration"], int | float) and c["duration"] > 0):
            raise ValueError(f"config key 'duration' must be > 0 seconds or 'auto', got {c['duration']!r}")
        if not isinstance(c["vehicles_count"], int) or c["vehicles_count"] < 0:
            raise ValueError(f"config key 'vehicles_count' must be an integer >= 0, got {c['vehicles_count']!r}")
        for key, table in (("observation", OBSERVATION_TYPES), ("action", ACTION_TYPES)):
            spec = c[key]
            if not isinstance(spec, Mapping) or spec.get("type") not in table:
                raise ValueError(f"config key {key!r} needs a 'type' in {sorted(table)}, got {spec!r}")
            cls = table[spec["type"]]
            allowed = {p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "env", "config")}
            for sub in spec:
                if sub != "type" and sub not in allowed:
                    raise ValueError(f"unknown key {sub!r} in config key {key!r} for type {spec['type']!r} "
                                     f"(known: {', '.join(sorted(allowed)) or 'none'})")
        self._check_scene_config()

    def _check_scene_config(self) -> None:
        """Subclasses validate their own keys."""

    def define_spaces(self) -> None:
        obs = dict(self.config["observation"])
        act = dict(self.config["action"])
        self.observation_type: AnnieObservation = OBSERVATION_TYPES[obs.pop("type")](self, **obs)
        self.action_type: AnnieActionType = ACTION_TYPES[act.pop("type")](self, **act)
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    # --- subclass hooks -----------------------------------------------------------------------
    def _map_identity(self) -> Any:
        """Config values the map depends on (the graph is rebuilt when they change)."""
        return None

    def _make_map(self) -> RoadGraph:
        raise NotImplementedError

    def _start(self) -> tuple[Pose2D, float, Mission]:
        """Start pose, start speed and mission of this episode."""
        raise NotImplementedError

    def _populate(self) -> None:
        """Initial NPCs, parked cars and obstacles."""

    def _spawn(self, dt_s: float) -> None:
        """Called every frame: new arrivals."""

    # --- reset --------------------------------------------------------------------------------
    @property
    def graph(self) -> RoadGraph:
        assert self._graph is not None
        return self._graph

    def _ensure_map(self) -> None:
        key = self._map_identity()
        if self._graph is None or key != self._map_key:
            self._graph = self._make_map()
            self._map_key = key
            self.net: RoadNetworkIndex = build_network(self._graph)
            self.planner = MissionPlanner(self._graph)
            self._zone_polys = [Polygon(z.perimeter_xy_m) for z in self._graph.zones.values()
                                if len(z.perimeter_xy_m) >= 3]
            # the way between a lane and a zone's perimeter point is road too (zone entries and exits)
            lane_nodes = {n.index for n in self._graph.nodes if n.kind is NodeKind.LANE}
            self._zone_connectors = [LineString(e.polyline) for e in self._graph.edges
                                     if e.kind is EdgeKind.ZONE and {e.src, e.dst} & lane_nodes]

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        obs, info = super().reset(seed=seed, options=options)
        info["episode"] = self.episode
        return obs, info

    def _reset(self) -> None:
        self._ensure_map()
        g = self.graph
        if g.blocked_edges:
            g.clear_blocked()
            self.planner.refresh()
        self.road = Road(self.net.network, np_random=self.np_random, record_history=self.config["show_trajectories"])
        self.sim_time_s = 0.0
        self.traffic = TrafficManager(g, self.net, self.road, default_speed_mps=float(self.config["npc_speed_mps"]),
                                      ego_precedence_timeout_s=float(self.config["ego_precedence_timeout_s"]))
        self.parked: list[ParkedCar] = []
        self.obstacles: list[StaticObstacle] = []
        self.occluders: list[np.ndarray] = []
        self.paused = False
        pose, speed, mission = self._start()
        self.mission = mission
        tracker = LaneTracker(g, self.net.lanes)
        self.vehicle = EgoVehicle(self.road, self.net, tracker, pose, speed)
        self.road.vehicles.append(self.vehicle)
        try:
            self.route: Route | None = self.planner.plan(mission, start_pose=pose)
        except RouteError:
            self.route = None
        self.reference_path: RoutePath | None = RoutePath(g, self.route.edges) if self.route and self.route.edges \
            else None
        self.episode_duration_s = self._duration_for(self.route)
        self._path_cache: dict[int, dict[str, Any]] = {}
        self.checkpoint_index = 0
        self._checkpoint_xy = [(g.nodes[g.checkpoint_node[c]].x_m, g.nodes[g.checkpoint_node[c]].y_m,
                                g.nodes[g.checkpoint_node[c]].heading_rad)
                               for c in mission.checkpoints if c in g.checkpoint_node]
        self.collided_with: set[int] = set()
        self.crashed_step = False
        self._step_collisions: list[dict[str, Any]] = []
        self._route_station = self._project_route()[0]
        self._object_cache: tuple[int, np.ndarray] | None = None
        self._reached_this_step = 0
        self._offroad = False
        self.action_type.reset()
        self.scenario: Scenario = load_scenario(self.config["scenario"])
        self._events = list(self.scenario.events)
        self._populate()
        self._process_events()
        self.traffic.sync()
        self.episode: EpisodeInit = episode_init(g, mission, self.vehicle)
        self.judge = self._make_judge()
        self._last_world: WorldSnapshot | None = None

    def _make_judge(self) -> Any:
        """The episode's judge; if it cannot be built the reason goes into every step's info."""
        self.judge_error: str | None = None
        if not self.config["judge"]:
            return None
        try:
            module = importlib.import_module("envs.judge")
            return module.EpisodeJudge(self.graph, self.mission, self.route)
        except Exception as exc:  # reported in info["judge_error"], never hidden
            self.judge_error = f"{type(exc).__name__}: {exc}"
            return None

    # --- step ---------------------------------------------------------------------------------
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.road is None or self.vehicle is None:
            raise RuntimeError("call reset() before step()")
        action = self.action_type.validate(action)
        self.time += 1 / self.config["policy_frequency"]
        self._reached_this_step = 0
        self._step_collisions = []
        self.crashed_step = False
        before = self._route_station
        self._simulate(action)
        self._route_station = self._project_route()[0]
        self._progress_m = self._route_station - before
        obs = self.observation_type.observe()
        rewards = self._rewards(action)
        reward = float(sum(self.config["reward_weights"].get(k, 0.0) * v for k, v in rewards.items()))
        terminated = self._is_terminated()
        truncated = self._is_truncated()
        info = self._info(obs, action)
        info["rewards"] = rewards
        if self.judge is None and self.judge_error is not None:
            info["judge_error"] = self.judge_error
        if self.judge is not None:
            try:
                self.judge.add_frame(info["world"], self._judge_collisions())
                if terminated or truncated:
                    info["judge"] = self.judge.report()
            except Exception as exc:  # report the judge's failure, never hide it in a silent pass
                info["judge_error"] = f"{type(exc).__name__}: {exc}"
        return obs, reward, terminated, truncated, info

    def _judge_collisions(self) -> list[Any]:
        module = importlib.import_module("envs.judge")
        return [module.CollisionEvent(c["time_s"], c["other_id"], c["at_fault"]) for c in self._step_collisions]

    def _simulate(self, action: Any | None = None) -> None:
        sim_hz = int(self.config["simulation_frequency"])
        frames = sim_hz // int(self.config["policy_frequency"])
        dt = 1.0 / sim_hz
        if action is not None:
            self.action_type.act(action)
        ego = self.vehicle
        # the per-frame hooks that most frames have nothing for are guarded here, by the same tests they
        # begin with (a method call per hook per frame is a measurable part of a frame)
        for _ in range(frames):
            if self._events:
                self._process_events()
            if self.paused or ego.crashed:
                cmd = ego.brake_command()
            else:
                cmd = self.action_type.command(ego, self.sim_time_s)
            ego.apply(cmd, dt)
            self.sim_time_s += dt
            view = self.ego_view()
            hits = self.traffic.step(dt, view)
            if hits:
                self._register_hits(hits)
            if self.parked or self.obstacles:
                self._obstacle_hits()
            self._spawn(dt)
            if self.checkpoint_index < len(self._checkpoint_xy):
                self._track_checkpoints()
            self.steps += 1
            if self.viewer is not None:
                self._automatic_rendering()
        self.enable_auto_render = False

    def ego_view(self) -> EgoView:
        ego = self.vehicle
        p = ego.plant.pose
        tr = ego.tracker
        return EgoView(p.x_m, p.y_m, p.yaw_rad, ego.plant.speed_mps, ego.LENGTH, ego.WIDTH, tr.edge, tr.station_m)

    def _register_hits(self, hits: list[int]) -> None:
        if not hits:
            return
        ego = self.vehicle
        p = ego.plant.pose
        tm = self.traffic
        for vid in hits:
            if vid in self.collided_with:
                continue
            # (as the traffic step saw it: an NPC that ended its route in that frame is gone from the list)
            other_speed, x, y = tm.hit_states[vid]
            dx, dy = x - p.x_m, y - p.y_m
            self._collide(vid, other_speed, dx * math.cos(p.yaw_rad) + dy * math.sin(p.yaw_rad))

    def _collide(self, other_id: int, other_speed_mps: float, lon_m: float) -> None:
        """Record a first contact; at fault (nuPlan) when the ego's front (or rear, reversing) hits, or the
        other is stopped."""
        v = self.vehicle.plant.speed_mps
        at_fault = other_speed_mps < 0.1 or (v > 0.1 and lon_m > 0.0) or (v < -0.1 and lon_m < 0.0)
        self.collided_with.add(other_id)
        self.vehicle.crashed = True
        self.crashed_step = True
        self._step_collisions.append({"time_s": round(self.sim_time_s, 6), "other_id": other_id,
                                      "at_fault": bool(at_fault)})

    def _obstacle_hits(self) -> None:
        if not self.parked and not self.obstacles:
            return
        from envs.traffic import _box, boxes_overlap

        ego = self.vehicle
        p = ego.plant.pose
        eb = _box(p.x_m, p.y_m, p.yaw_rad, ego.LENGTH, ego.WIDTH)
        reach = math.hypot(ego.LENGTH, ego.WIDTH) / 2
        for car in self.parked:
            if car.object_id in self.collided_with or car.pose.distance_to(p) > reach + 3.0:
                continue
            if boxes_overlap(eb, _box(car.pose.x_m, car.pose.y_m, car.pose.yaw_rad, car.length_m, car.width_m)):
                dx, dy = car.pose.x_m - p.x_m, car.pose.y_m - p.y_m
                self._collide(car.object_id, 0.0, dx * math.cos(p.yaw_rad) + dy * math.sin(p.yaw_rad))
        for ob in self.obstacles:
            if ob.obstacle_id in self.collided_with:
                continue
            poly = np.array(ob.polygon_m)
            if np.min(np.hypot(poly[:, 0] - p.x_m, poly[:, 1] - p.y_m)) > reach + 10.0:
                continue
            if Polygon(poly).intersects(Polygon(eb)):
                self._collide(ob.obstacle_id, 0.0, 1.0)

    def _track_checkpoints(self) -> None:
        """A checkpoint is visited when the front bumper crosses it (DARPA; the judge's definition):
        the front is past the checkpoint's line across the lane, within ``checkpoint_radius_m`` of it."""
        if self.checkpoint_index >= len(self._checkpoint_xy):
            return
        x, y, heading = self._checkpoint_xy[self.checkpoint_index]
        p = self.vehicle.plant.pose
        half = 0.5 * float(self.vehicle.LENGTH)
        fx, fy = p.x_m + half * math.cos(p.yaw_rad), p.y_m + half * math.sin(p.yaw_rad)
        c, s = math.cos(heading), math.sin(heading)  # the same values as computed at each use
        along = (fx - x) * c + (fy - y) * s
        across = -(fx - x) * s + (fy - y) * c
        if 0.0 <= along <= 3.0 and abs(across) <= float(self.config["checkpoint_radius_m"]):
            self.checkpoint_index += 1
            self._reached_this_step += 1

    # --- events -------------------------------------------------------------------------------
    def _process_events(self) -> None:
        while self._events and self._events[0].time_s <= self.sim_time_s + 1e-9:
            ev = self._events.pop(0)
            self._apply_event(ev)

    def _edge_by_name(self, name: str, what: str) -> int:
        src, _, dst = name.partition("->")
        try:
            return self.graph.edge_between(src.strip(), dst.strip()).index
        except KeyError:
            raise ValueError(f"{self.scenario.source}: {what} {name!r} is not an edge of the map "
                             f"{self.graph.rndf.name!r}") from None

    def _apply_event(self, ev: Any) -> None:
        if isinstance(ev, PauseEgo):
            self.paused = True
        elif isinstance(ev, ResumeEgo):
            self.paused = False
        elif isinstance(ev, StallVehicle):
            self.traffic.stall(ev.vehicle_id)
        elif isinstance(ev, SpawnVehicle):
            edges = [self._edge_by_name(n, "spawn_vehicle route") for n in ev.route]
            idm = None
            if ev.desired_speed_mps is not None:
                from envs.traffic import IDMParams
                idm = IDMParams(desired_speed_mps=ev.desired_speed_mps)
            self.traffic.spawn(edges, self.np_random, station_m=ev.station_m, speed_mps=ev.speed_mps, idm=idm,
                               ego=self.ego_view(), clearance_m=0.0)
        elif isinstance(ev, PlaceBlockade):
            edge = self._edge_by_name(ev.edge, "blockade edge")
            self.place_blockade(edge, ev.station_m, ev.length_m, ev.width_m)

    def place_blockade(self, edge: int, station_m: float, length_m: float = 1.5, width_m: float | None = None) -> None:
        """A static obstacle across the lane; NPCs queue behind it, the planner sees a StaticObstacle."""
        e = self.graph.edges[edge]
        path = RoutePath(self.graph, [edge])
        s = min(max(station_m, 0.0), path.length_m)
        x, y, h = path.pose_at(s + length_m / 2)
        w = width_m if width_m is not None else e.width_m * 0.9
        oid = 10_000 + len(self.obstacles)
        self.obstacles.append(StaticObstacle(oid, rectangle(x, y, h, length_m, w)))
        self.traffic.add_blockade(edge, s, s + length_m)

    # --- queries used by actions and observations -----------------------------------------------
    def lane_change_options(self) -> tuple[int | None, int | None]:
        edge = self.vehicle.tracker.edge
        if edge is None:
            return None, None
        e = self.graph.edges[edge]
        left = e.left_neighbour if e.can_change_left else None
        right = e.right_neighbour if e.can_change_right else None
        return left, right

    def path_from_edge(self, edge: int) -> RoutePath:
        """A reference path that starts on ``edge`` and routes on through the remaining checkpoints."""
        g = self.graph
        edges = [edge]
        node = g.edges[edge].dst
        for cid in self.mission.checkpoints[self.checkpoint_index:]:
            if cid not in g.checkpoint_node:
                break
            target = g.checkpoint_node[cid]
            leg = self.planner.shortest_path(node, target)
            if leg is None:
                break
            edges += leg[1]
            node = target
        if len(edges) == 1:  # nothing routable: follow the lane
            while len(edges) < 50:
                nxt = [o for o in g.out_edges[node] if g.edges[o].kind is EdgeKind.LANE]
                if not nxt:
                    break
                edges.append(nxt[0])
                node = g.edges[nxt[0]].dst
        return RoutePath(g, edges)

    def _current_path(self) -> RoutePath | None:
        meta_path = getattr(self.action_type, "path", None)
        return meta_path if meta_path is not None else self.reference_path

    def _project_route(self) -> tuple[float, float, float]:
        path = self.reference_path
        if path is None:
            return 0.0, 0.0, 0.0
        p = self.vehicle.plant.pose
        s, lat = path.project(p.x_m, p.y_m, getattr(self, "_route_station", None))
        _, _, h = path.pose_at(s)
        return s, lat, h

    def _path_marks(self, path: RoutePath) -> dict[str, Any]:
        marks = self._path_cache.get(id(path))
        if marks is None:
            g = self.graph
            stops, inters = [], []
            for k, e in enumerate(path.edges):
                edge = g.edges[e]
                end = float(path.edge_start_m[k]) + edge.length_m
                if g.nodes[edge.dst].is_stop and edge.kind in (EdgeKind.LANE, EdgeKind.LANE_CHANGE):
                    stops.append(end)
                if edge.kind is EdgeKind.VIRTUAL:
                    inters.append(float(path.edge_start_m[k]))
            cps = []
            for cid in self.mission.checkpoints:
                node = g.checkpoint_node.get(cid)
                at = next((j for j, e in enumerate(path.edges) if g.edges[e].dst == node), None)
                cps.append(math.inf if at is None else float(path.edge_start_m[at]) + g.edges[path.edges[at]].length_m)
            marks = {"stops": np.array(stops), "inters": np.array(inters), "cps": cps, "path": path,
                     "stops_l": np.array(stops, dtype=np.float64).tolist(),
                     "inters_l": np.array(inters, dtype=np.float64).tolist()}
            self._path_cache[id(path)] = marks
        return marks

    def route_features(self) -> dict[str, float]:
        path = self._current_path()
        left, right = self.lane_change_options()
        out = {"lateral_offset_m": 0.0, "heading_error_rad": 0.0, "stop_line_m": math.inf, "intersection_m": math.inf,
               "checkpoint_m": math.inf, "lane_left": float(left is not None), "lane_right": float(right is not None),
               "on_route": 0.0}
        if path is None:
            return out
        p = self.vehicle.plant.pose
        s, lat = path.project(p.x_m, p.y_m, self._route_station if path is self.reference_path else None)
        _, _, h = path.pose_at(s)
        marks = self._path_marks(path)
        ahead = s + self.vehicle.LENGTH / 2
        # the first mark past ``ahead - 1`` on the marks' Python floats (what the array mask's first element is)
        after = ahead - 1.0
        stop = next((v for v in marks["stops_l"] if v > after), None)
        inter = next((v for v in marks["inters_l"] if v > after), None)
        out["stop_line_m"] = stop - ahead if stop is not None else math.inf
        out["intersection_m"] = inter - ahead if inter is not None else math.inf
        if self.checkpoint_index < len(marks["cps"]):
            out["checkpoint_m"] = max(marks["cps"][self.checkpoint_index] - s, 0.0)
        out["lateral_offset_m"] = lat
        out["heading_error_rad"] = (p.yaw_rad - h + math.pi) % (2 * math.pi) - math.pi
        out["on_route"] = float(abs(lat) < 2.5)
        return out

    def object_arrays(self) -> np.ndarray:
        """(M, 6) x, y, yaw, speed, length, width of NPCs and parked cars (once per policy step)."""
        if self._object_cache is not None and self._object_cache[0] == self.steps:
            return self._object_cache[1]
        tm = self.traffic
        tm._ensure_positions()
        rows = [np.column_stack([tm.xy, tm.heading, tm.v, tm._length, tm._width])] if tm.vehicles else []
        if self.parked:
            rows.append(np.array([[c.pose.x_m, c.pose.y_m, c.pose.yaw_rad, 0.0, c.length_m, c.width_m]
                                  for c in self.parked]))
        arr = np.vstack(rows) if rows else np.zeros((0, 6))
        self._object_cache = (self.steps, arr)
        return arr

    def world(self) -> WorldSnapshot:
        op = OperatorSignal.PAUSE if self.paused else OperatorSignal.RUN
        return snapshot(self.sim_time_s, self.vehicle, self.traffic, self.parked, self.obstacles, op, self.occluders)

    # --- reward, termination, info ------------------------------------------------------------
    def _rewards(self, action: Any) -> dict[str, float]:
        policy_dt = 1.0 / self.config["policy_frequency"]
        scale = max(float(self.config["npc_speed_mps"]), 1.0) * policy_dt
        done = self.checkpoint_index >= len(self._checkpoint_xy) and self._reached_this_step > 0
        # ``min(max(x, -1), 1)`` is ``np.clip`` for one value (NaN included), without numpy's per-call cost
        return {"progress": float(min(max(getattr(self, "_progress_m", 0.0) / scale, -1.0), 1.0)),
                "speed": float(min(max(self.vehicle.plant.speed_mps / max(float(self.config["npc_speed_mps"]), 1.0),
                                       -1.0), 1.0)),
                "collision": float(self.crashed_step),
                "checkpoint": float(self._reached_this_step),
                "success": float(done),
                "offroad": float(self._is_offroad())}

    def _reward(self, action: Any) -> float:
        return float(sum(self.config["reward_weights"].get(k, 0.0) * v for k, v in self._rewards(action).items()))

    def _is_offroad(self) -> bool:
        ego = self.vehicle
        tr = ego.tracker
        if tr.edge is not None and abs(tr.lateral_m) <= self.config["offroad_terminal_m"]:
            return False
        p = ego.plant.pose
        here = Point(p.x_m, p.y_m)
        if any(poly.covers(here) for poly in self._zone_polys):
            return False
        if any(line.distance(here) <= float(self.config["offroad_terminal_m"]) for line in self._zone_connectors):
            return False
        return not self.graph.nearest_edges(p, float(self.config["offroad_terminal_m"]))

    @property
    def success(self) -> bool:
        return self.checkpoint_index >= len(self._checkpoint_xy) > 0

    def _is_terminated(self) -> bool:
        if self.success:
            return True
        if self.vehicle.crashed and self.config["terminate_on_collision"]:
            return True
        return self._is_offroad()

    def _duration_for(self, route: Route | None) -> float:
        """``duration`` in seconds; ``"auto"``: 1.5 x the route's expected time plus a minute."""
        if self.config["duration"] != "auto":
            return float(self.config["duration"])
        expected = route.expected_time_s if route is not None else 0.0
        return max(60.0, 1.5 * expected + 60.0)

    def _is_truncated(self) -> bool:
        return self.sim_time_s >= self.episode_duration_s - 1e-9

    def _info(self, obs: Any, action: Any | None = None) -> dict:
        world = self.world()
        self._last_world = world
        return {"world": world, "speed": float(self.vehicle.plant.speed_mps), "crashed": bool(self.vehicle.crashed),
                "collisions": list(self._step_collisions), "checkpoints_reached": self.checkpoint_index,
                "checkpoints_total": len(self._checkpoint_xy), "is_success": self.success,
                "npc_collisions": len(self.traffic.npc_collisions), "time_s": self.sim_time_s}

    # --- rendering ----------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return super().render()
        from envs.rendering import AnnieViewer

        if self.viewer is None:
            self.viewer: Any = AnnieViewer(self)
        self.traffic.sync()
        self.enable_auto_render = True
        self.viewer.display()
        return self.viewer.get_image()

    def _automatic_rendering(self) -> None:
        if self.viewer is not None and self.enable_auto_render and self._record_video_wrapper:
            self.traffic.sync()
            self._record_video_wrapper._capture_frame()
