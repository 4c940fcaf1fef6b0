"""Lane-change feasibility (paper §IV-B2): does anyone's predicted motion conflict with the change?

Every vehicle near the target lane is predicted at constant speed along it; the ego is predicted
at its planned speed through the change area. The change is clear when, for the whole time the
ego is in the target lane (within the check horizon), every vehicle keeps at least
``safety_m`` (DARPA: 8 m) bumper to bumper from it. For an overtake on the oncoming lane the
ego's stay there is bounded, and oncoming vehicles must not reach it before it is back.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from annieway_gym.types import TrackedObject
from annieway_gym.world.geometry import FloatArray, cumulative_length
from fsm_baseline.scene.objects import project_points
from fsm_baseline.scene.route_tracker import RouteAhead


@dataclass(frozen=True, slots=True)
class ChangeCheck:
    clear: bool
    reason: str
    blocking_id: int | None = None
    min_separation_m: float = float("inf")


def check_lane_change(target_line: FloatArray, lane_width_m: float, objects: Sequence[TrackedObject],
                      ego_xy: tuple[float, float], ego_speed_mps: float, ego_length_m: float,
                      enter_after_s: float, leave_after_s: float | None, horizon_s: float,
                      safety_m: float, step_s: float = 0.25, ignore: set[int] | None = None) -> ChangeCheck:
    """Check the ego's stay in the target lane from ``enter_after_s`` to ``leave_after_s`` (or the horizon)."""
    if len(target_line) < 2:
        return ChangeCheck(False, "target lane has no geometry")
    view = RouteAhead(0, target_line, cumulative_length(target_line), np.zeros(len(target_line), dtype=int), 0.0)
    ego_station, _, _ = project_points(view, np.array([ego_xy]))
    candidates = [o for o in objects if not ignore or o.object_id not in ignore]
    if not candidates:
        return ChangeCheck(True, "target lane empty")
    pts = np.array([[o.pose.x_m, o.pose.y_m] for o in candidates])
    station, offset, heading = project_points(view, pts)
    times = np.arange(enter_after_s, (leave_after_s if leave_after_s is not None else horizon_s) + 1e-9, step_s)
    if len(times) == 0:
        times = np.array([enter_after_s])
    ego_s = float(ego_station[0]) + ego_speed_mps * times
    worst: tuple[float, int | None] = (float("inf"), None)
    for k, obj in enumerate(candidates):
        if abs(offset[k]) > 0.5 * lane_width_m + 0.5 * obj.width_m:
            continue
        along = obj.speed_mps * float(np.cos(obj.pose.yaw_rad - heading[k]))
        obj_s = float(station[k]) + along * times
        separation = np.abs(obj_s - ego_s) - 0.5 * (obj.length_m + ego_length_m)
        sep = float(separation.min())
        if sep < worst[0]:
            worst = (sep, obj.object_id)
    if worst[1] is not None and worst[0] < safety_m:
        return ChangeCheck(False, f"vehicle {worst[1]} comes within {max(worst[0], 0.0):.1f} m", worst[1], worst[0])
    return ChangeCheck(True, "clear", min_separation_m=worst[0])
