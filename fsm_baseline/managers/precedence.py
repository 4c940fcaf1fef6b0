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
FACING_IN_RAD = math.radians(50)  # a vehicle at a line heading within this of the lane's heading waits there


@dataclass(slots=True)
class PrecedenceRegistry:
    """The vehicles the ego must let go first at one intersection."""

    graph: RoadGraph
    intersection: Intersection
    ego_entry: int
    register_radius_m: float = 4.0
    stopped_speed_mps: float = 0.5
    waiting: dict[int, int] = field(default_factory=dict)  # object id -> stop node it waits at
    _lines: list[tuple[int, float, float, float]] | None = field(default=None, init=False, repr=False, compare=False)
    _bounds: tuple[float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0), init=False, repr=False,
                                                       compare=False)

    def register(self, objects: Sequence[TrackedObject], arrivals_s: dict[int, float] | None = None,
                 ego_arrival_s: float | None = None) -> None:
        """Register the vehicles standing at the other stop lines (call when the ego has stopped).

        With ``arrivals_s`` (when each vehicle came to a stop at its line) and the ego's own
        arrival time, only vehicles that stopped before the ego are registered: a car still rolling
        up to its line when the ego stopped came later and has to wait for the ego.
        """
        self.waiting = {}
        for obj, node in zip(objects, self.stop_lines_of(objects), strict=True):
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
        for obj, node in zip(objects, self.stop_lines_of(objects), strict=True):
            if node is None or node == self.ego_entry:
                continue
            here.add(obj.object_id)
            if abs(obj.speed_mps) <= standing_mps:
                arrivals_s.setdefault(obj.object_id, time_s)
        for oid in list(arrivals_s):
            if oid not in here:
                del arrivals_s[oid]

    def stop_lines_of(self, objects: Sequence[TrackedObject]) -> list[int | None]:
        """:meth:`stop_line_of` of each object; an object whose centre is farther from every line's box
        than the radius plus half its length (its front is at most that far from its centre, plus a
        margin far above the rounding) is at none, without working out its front."""
        if not self._stop_lines:
            return [None] * len(objects)
        x_lo, y_lo, x_hi, y_hi = self._bounds
        far = self.register_radius_m + 1e-6 + 1e-6
        out: list[int | None] = []
        for obj in objects:
            x, y, reach = obj.pose.x_m, obj.pose.y_m, far + 0.5 * abs(obj.length_m)
            if x < x_lo - reach or x > x_hi + reach or y < y_lo - reach or y > y_hi + reach:
                out.append(None)
            else:
                out.append(self.stop_line_of(obj))
        return out

    def stop_line_of(self, obj: TrackedObject) -> int | None:
        """The stop node of this intersection ``obj`` waits at (front near the line, facing in)."""
        lines = self._stop_lines
        if not lines:
            return None
        fx = obj.pose.x_m + 0.5 * obj.length_m * math.cos(obj.pose.yaw_rad)
        fy = obj.pose.y_m + 0.5 * obj.length_m * math.sin(obj.pose.yaw_rad)
        r = self.register_radius_m
        x_lo, y_lo, x_hi, y_hi = self._bounds
        far = r + 1e-6  # (a margin far above the rounding of these sums)
        if fx < x_lo - far or fx > x_hi + far or fy < y_lo - far or fy > y_hi + far:
            return None  # farther than the radius from every line along x or y
        for node_index, x_m, y_m, heading_rad in lines:
            dx, dy = fx - x_m, fy - y_m
            # math.hypot is at least the larger leg: a leg over the radius needs no hypot
            if abs(dx) > r or abs(dy) > r or math.hypot(dx, dy) > r:
                continue
            if abs(wrap_angle(obj.pose.yaw_rad - heading_rad)) < FACING_IN_RAD:
                return node_index
        return None

    @property
    def _stop_lines(self) -> list[tuple[int, float, float, float]]:
        """(node, x, y, heading) of each stop entry, in the intersection's order (made once)."""
        lines = self._lines
        if lines is None:
            nodes = self.graph.nodes
            lines = self._lines = [(n, nodes[n].x_m, nodes[n].y_m, nodes[n].heading_rad)
                                   for n in self.intersection.stop_entries]
            xs, ys = [x for _, x, _, _ in lines], [y for _, _, y, _ in lines]
            self._bounds = (min(xs), min(ys), max(xs), max(ys)) if lines else (0.0, 0.0, 0.0, 0.0)
        return lines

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
