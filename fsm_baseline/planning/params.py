"""Parameters of the free-space planners (zone, K-turn, free navigation, low-level check).

One frozen dataclass per concern, units in the names, so a caller can override a single value
with :func:`dataclasses.replace` and the planner never reads a global.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Footprint and kinematics of the ego (a VW Passat-sized car, reference point = rear axle).

    ``turning_radius_m`` is the radius of the rear-axle centre at full steering lock; the
    kinematic bicycle model turns every path into arcs of curvature at most ``1 / turning_radius_m``.
    """

    length_m: float = 4.8
    width_m: float = 1.8
    wheelbase_m: float = 2.7
    rear_overhang_m: float = 1.0
    turning_radius_m: float = 5.0

    @property
    def front_overhang_m(self) -> float:
        return self.length_m - self.rear_overhang_m - self.wheelbase_m

    @property
    def rear_axle_to_front_m(self) -> float:
        return self.length_m - self.rear_overhang_m

    @property
    def rear_axle_to_centre_m(self) -> float:
        """Distance from the rear axle (reference point) forward to the footprint's centre."""
        return 0.5 * self.length_m - self.rear_overhang_m

    @property
    def max_curvature_1pm(self) -> float:
        return 1.0 / self.turning_radius_m

    @property
    def corner_radius_m(self) -> float:
        """Distance from the reference point to the farthest footprint corner."""
        far_x = max(self.rear_axle_to_front_m, self.rear_overhang_m)
        return math.hypot(far_x, 0.5 * self.width_m)


class HeuristicMode(enum.Enum):
    """Which heuristics the search combines (paper §IV-B3: the K-turn uses only the first)."""

    NONHOLONOMIC_ONLY = "nonholonomic"  # Reeds-Shepp (circle/tangent/circle) without obstacles
    NONHOLONOMIC_AND_HOLONOMIC = "both"  # max(Reeds-Shepp, 2-D grid distance with obstacles)


@dataclass(frozen=True, slots=True)
class SearchParams:
    """The hybrid A* search over (x, y, heading, driving direction).

    ``xy_resolution_m`` and ``heading_bins`` discretise the closed set; ``step_m`` is the arc
    length of one motion primitive, chosen above the cell diagonal so that successors leave
    the cell of their parent. Costs are metres of driving: reversing costs ``reverse_cost_factor``
    per metre, a cusp ``direction_change_cost_m``, and driving within ``obstacle_cost_distance_m``
    of an obstacle up to ``obstacle_cost_factor`` extra per metre (the obstacle-sensitive cost).
    ``heuristic_weight`` > 1 trades optimality for speed (weighted A*; the heuristics stay
    admissible, the weight is applied on top).
    """

    xy_resolution_m: float = 0.5
    heading_bins: int = 72
    step_m: float = 0.8
    steering_samples: int = 5
    sample_spacing_m: float = 0.1
    reverse_cost_factor: float = 1.5
    direction_change_cost_m: float = 3.0
    steering_cost_factor: float = 0.05
    obstacle_cost_factor: float = 0.6
    obstacle_cost_distance_m: float = 1.5
    analytic_expansion_interval: int = 5
    analytic_expansion_max_length_m: float = 60.0
    heuristic_mode: HeuristicMode = HeuristicMode.NONHOLONOMIC_AND_HOLONOMIC
    heuristic_weight: float = 1.0
    holonomic_resolution_m: float = 0.5
    timeout_s: float = 5.0
    max_expansions: int = 200_000
    goal_position_tolerance_m: float = 0.3
    goal_heading_tolerance_rad: float = math.radians(5.0)


@dataclass(frozen=True, slots=True)
class CollisionParams:
    """Occupancy grid resolution and the footprint margins of the collision checker."""

    grid_resolution_m: float = 0.1
    footprint_heading_bins: int = 360
    safety_margin_m: float = 0.05


@dataclass(frozen=True, slots=True)
class SpeedParams:
    """Speed profile of zone trajectories; every gear segment starts and ends at standstill."""

    max_forward_speed_mps: float = 2.5
    max_reverse_speed_mps: float = 1.5
    max_accel_mps2: float = 0.8
    max_decel_mps2: float = 1.0
    max_lateral_accel_mps2: float = 1.0


@dataclass(frozen=True, slots=True)
class ReplanParams:
    """When the zone planner replans and when it declares itself stuck."""

    progress_indicator_m: float = 0.5
    stuck_timeout_s: float = 20.0
    max_replans_per_goal: int = 20
    goal_reached_distance_m: float = 0.5
    goal_reached_heading_rad: float = math.radians(10.0)
    lookahead_check_m: float = 1000.0


@dataclass(frozen=True, slots=True)
class ZonePlannerParams:
    """Everything the zone planner needs, grouped by concern."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    search: SearchParams = field(default_factory=SearchParams)
    collision: CollisionParams = field(default_factory=CollisionParams)
    speed: SpeedParams = field(default_factory=SpeedParams)
    replan: ReplanParams = field(default_factory=ReplanParams)
    smoothing_iterations: int = 60
    smoothing_weight: float = 0.05


@dataclass(frozen=True, slots=True)
class LowLevelCheckParams:
    """The low-level collision check of emitted trajectories against predicted objects."""

    horizon_s: float = 6.0
    time_step_s: float = 0.1
    object_margin_m: float = 0.3
    stop_distance_m: float = 2.0
    max_decel_mps2: float = 3.0
    emergency_decel_mps2: float = 6.0
    lateral_shifts_m: tuple[float, ...] = (0.25, -0.25, 0.5, -0.5, 0.75, -0.75)
