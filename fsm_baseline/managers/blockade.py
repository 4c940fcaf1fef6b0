"""The blockade manager: what in front of the ego will not move away by itself.

A static obstacle in the lane ahead is a blockade at once; a vehicle in the lane that has stood
still for ``standstill_s`` (AnnieWAY: 10 s) is treated as one too, so the planner passes it or
replans instead of queueing forever.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fsm_baseline.scene.objects import ObjectOnRoute, ObstacleOnRoute


@dataclass(frozen=True, slots=True)
class Blockade:
    gap_m: float  # ego front bumper to the blockade, along the route
    object_id: int | None  # the standing vehicle, or None for a static obstacle
    reason: str


@dataclass(slots=True)
class BlockadeManager:
    standstill_s: float = 10.0
    distance_m: float = 25.0
    stopped_speed_mps: float = 0.2
    _still_since: dict[int, float] = field(default_factory=dict)

    def reset(self) -> None:
        self._still_since.clear()

    def update(self, time_s: float, objects: list[ObjectOnRoute], obstacles: list[ObstacleOnRoute]
               ) -> Blockade | None:
        """The nearest blockade ahead in the ego lane this cycle, if any."""
        seen = set()
        candidates: list[Blockade] = []
        for o in objects:
            if not o.in_lane or o.gap_m < -1.0 or o.gap_m > self.distance_m:
                continue
            oid = o.obj.object_id
            seen.add(oid)
            if abs(o.obj.speed_mps) > self.stopped_speed_mps:
                self._still_since.pop(oid, None)
                continue
            since = self._still_since.setdefault(oid, time_s)
            if time_s - since >= self.standstill_s:
                candidates.append(Blockade(o.gap_m, oid, f"vehicle {oid} standing for {time_s - since:.0f} s"))
        for oid in list(self._still_since):
            if oid not in seen:
                del self._still_since[oid]
        for obs in obstacles:
            if obs.in_lane and -1.0 <= obs.gap_m <= self.distance_m:
                candidates.append(Blockade(obs.gap_m, None, f"obstacle {obs.obstacle.obstacle_id} in the lane"))
        return min(candidates, key=lambda b: b.gap_m) if candidates else None

    def standing_for_s(self, object_id: int, time_s: float) -> float:
        since = self._still_since.get(object_id)
        return 0.0 if since is None else time_s - since
