"""4-way-stop precedence (paper §IV-D): first come, first served.

When the ego has stopped at its stop line, every vehicle already standing at another stop line
of the same intersection is registered; those have precedence. The ego may go (subject to the
moving traffic check) once each registered vehicle has left its stop line. Vehicles arriving
later do not delay the ego.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from annieway_gym.types import TrackedObject
from annieway_gym.world.geometry import wrap_angle
from annieway_gym.world.road_graph import Intersection, RoadGraph

ARRIVAL_MARGIN_S = 0.3  # arrivals this close to the ego's count as later (ties go to the ego's caution)


@dataclass(slots=True)
class PrecedenceRegistry:
    """The vehicles the ego must let go first at one intersection."""

    graph: RoadGraph
    intersection: Intersection
    ego_entry: int
    register_radius_m: float = 4.0
    stopped_speed_mps: float = 0.5
    waiting: dict[int, int] = field(default_factory=dict)  # object id -> stop node it waits at

    def register(self, objects: Sequence[TrackedObject], arrivals_s: dict[int, float] | None = None,
                 ego_arrival_s: float | None = None) -> None:
        """Register the vehicles standing at the other stop lines (call when the ego has stopped).

        With ``arrivals_s`` (when each vehicle came to a stop at its line) and the ego's own
        arrival time, only vehicles that stopped before the ego are registered: a car still rolling
        up to its line when the ego stopped came later and has to wait for the ego.
        """
        self.waiting = {}
        for obj in objects:
            node = self.stop_line_of(obj)
            if node is None or node == self.ego_entry or abs(obj.speed_mps) > self.stopped_speed_mps:
                continue
            if arrivals_s is not None and ego_arrival_s is not None:
                arrived = arrivals_s.get(obj.object_id)
                if arrived is None or arrived > ego_arrival_s - ARRIVAL_MARGIN_S:
                    continue
            self.waiting[obj.object_id] = node

    def observe_arrivals(self, objects: Sequence[TrackedObject], time_s: float, arrivals_s: dict[int, float],
                         standing_mps: float = 0.15) -> None:
        """Record when each vehicle first stands at one of the other stop lines (forget it when it leaves)."""
        here = set()
        for obj in objects:
            node = self.stop_line_of(obj)
            if node is None or node == self.ego_entry:
                continue
            here.add(obj.object_id)
            if abs(obj.speed_mps) <= standing_mps:
                arrivals_s.setdefault(obj.object_id, time_s)
        for oid in list(arrivals_s):
            if oid not in here:
                del arrivals_s[oid]

    def stop_line_of(self, obj: TrackedObject) -> int | None:
        """The stop node of this intersection ``obj`` waits at (front near the line, facing in)."""
        for node_index in self.intersection.stop_entries:
            node = self.graph.nodes[node_index]
            fx = obj.pose.x_m + 0.5 * obj.length_m * math.cos(obj.pose.yaw_rad)
            fy = obj.pose.y_m + 0.5 * obj.length_m * math.sin(obj.pose.yaw_rad)
            if math.hypot(fx - node.x_m, fy - node.y_m) > self.register_radius_m:
                continue
            if abs(wrap_angle(obj.pose.yaw_rad - node.heading_rad)) < math.radians(50):
                return node_index
        return None

    def update(self, objects: Sequence[TrackedObject]) -> None:
        """Drop registered vehicles that have left their stop line (or are no longer seen)."""
        by_id = {o.object_id: o for o in objects}
        for oid in list(self.waiting):
            obj = by_id.get(oid)
            if obj is None or self.stop_line_of(obj) != self.waiting[oid]:
                del self.waiting[oid]

    @property
    def ego_has_precedence(self) -> bool:
        return not self.waiting
