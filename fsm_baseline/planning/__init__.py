"""Free-space planning: the zone planner (hybrid A* with an obstacle-sensitive cost, paper §IV-E
and its ref. [8]), K-turns, free navigation for the recovery states and the low-level collision
check of emitted trajectories. No state-machine code lives here; the HSM states call it."""

from fsm_baseline.planning.collision_check import CheckResult, LowLevelCollisionCheck
from fsm_baseline.planning.costmap import PlanningInputError
from fsm_baseline.planning.free_navigation import FreeNavigator
from fsm_baseline.planning.kturn import plan_kturn
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.zone_map import ZoneMap, build_zone_map
from fsm_baseline.planning.zone_planner import PlannerStatus, ZoneGoal, ZonePlan, ZonePlanner, ZoneProgress

__all__ = [
    "CheckResult",
    "FreeNavigator",
    "LowLevelCollisionCheck",
    "PlannerStatus",
    "PlanningInputError",
    "ZoneGoal",
    "ZoneMap",
    "ZonePlan",
    "ZonePlanner",
    "ZonePlannerParams",
    "ZoneProgress",
    "build_zone_map",
    "plan_kturn",
]
