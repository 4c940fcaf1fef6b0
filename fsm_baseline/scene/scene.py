"""One cycle's scene: built once per ``EvProcess`` and read by every active state.

The paper's states "analyse the scene" each cycle; building the shared part once (where the ego
is on its route, what is ahead, who leads in the lane) keeps each state's reaction cheap and
every state's view consistent within a cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from annieway_gym.types import EgoState, WorldSnapshot
from annieway_gym.world.road_graph import Edge, RoadGraph
from fsm_baseline.params import PlannerParams
from fsm_baseline.scene.objects import (
    ObjectOnRoute,
    ObstacleOnRoute,
    lead_vehicle,
    objects_on_route,
    obstacles_on_route,
)
from fsm_baseline.scene.route_tracker import EventKind, RouteAhead, RouteEvent, RouteProgress, RouteTracker


@dataclass(slots=True)
class Scene:
    time_s: float
    ego: EgoState
    progress: RouteProgress
    ahead: RouteAhead
    ego_front_m: float  # station of the ego's front bumper on ``ahead``
    objects: list[ObjectOnRoute]
    obstacles: list[ObstacleOnRoute]
    lead: ObjectOnRoute | None
    edge: Edge
    lane_width_m: float
    speed_limit_mps: float

    def next_event(self, kind: EventKind, after_m: float = -math.inf) -> RouteEvent | None:
        return next((e for e in self.ahead.events if e.kind is kind and e.distance_m >= after_m), None)

    def distance_to(self, kind: EventKind) -> float:
        event = self.next_event(kind)
        return math.inf if event is None else event.distance_m

    @property
    def speed_mps(self) -> float:
        return self.ego.speed_mps


def build_scene(snapshot: WorldSnapshot, graph: RoadGraph, tracker: RouteTracker, params: PlannerParams
                ) -> Scene:
    """Locate the ego on its route and put everything ahead in route coordinates."""
    ego = snapshot.ego
    progress = tracker.locate(ego.pose)
    if progress.distance_m > params.off_track_distance_m:  # lost the window: search the whole route
        progress = tracker.locate(ego.pose, global_search=True)
    horizon = max(params.lead_search_distance_m, params.intersection_trigger_m + 30.0)
    half_length = 0.5 * ego.length_m
    ahead = tracker.ahead(progress, horizon + half_length, front_offset_m=half_length)
    ego_front = ahead.ego_station_m + half_length
    edge = graph.edges[tracker.route.edges[progress.route_index]] if tracker.route.edges else graph.edges[0]
    lane_width = edge.width_m
    objects = objects_on_route(ahead, snapshot.objects, lane_width, ego_front, params.lead_lateral_margin_m)
    obstacles = obstacles_on_route(ahead, snapshot.static_obstacles, lane_width, ego_front)
    limit = edge.max_speed_mps if edge.max_speed_mps is not None else params.default_speed_mps
    return Scene(snapshot.time_s, ego, progress, ahead, ego_front, objects, obstacles, lead_vehicle(objects),
                 edge, lane_width, max(limit - params.speed_limit_margin_mps, 0.5))
