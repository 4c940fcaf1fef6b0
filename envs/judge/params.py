"""The judge's thresholds (units in the names) and the collision event an environment reports.

Every number has its source in ``docs/judge.md``: the DARPA Urban Challenge Rules §5.2 for the
pass/fail criteria, the nuPlan closed-loop score for the score, our own choices for the gates
that decide when a criterion is exercised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MPH = 0.44704  # metres per second in one mile per hour


@dataclass(frozen=True, slots=True)
class CollisionEvent:
    """A contact the simulator saw: when, with whom (a tracked-object or static-obstacle id), whose fault."""

    time_s: float
    other_id: int
    at_fault: bool


@dataclass(frozen=True, slots=True)
class JudgeParams:
    """Thresholds of the metrics, the DARPA criteria and the nuPlan-style score."""

    # --- motion states -----------------------------------------------------------------------
    stop_speed_mps: float = 0.2  # below this a vehicle stands still
    moving_speed_mps: float = 0.5  # above this a vehicle is moving (hysteresis against stop_speed)
    # --- lanes, drivable area, direction ------------------------------------------------------
    lane_search_m: float = 10.0  # radius of the (rare) global lane search when the local one fails
    lane_search_interval_s: float = 0.5  # at most one global search per this much simulated time
    drivable_tolerance_m: float = 0.3  # nuPlan: a corner more than this outside the drivable area
    wrong_way_window_s: float = 1.0  # nuPlan driving-direction window
    wrong_way_compliance_m: float = 2.0  # nuPlan devkit: <= this against the flow in a window -> 1.0
    wrong_way_violation_m: float = 6.0  # nuPlan devkit: <= this -> 0.5, above -> 0.0
    overspeed_tolerance_mps: float = 0.0  # speed above limit + this counts as overspeed time
    # --- checkpoints --------------------------------------------------------------------------
    checkpoint_heading_tol_rad: float = math.radians(45.0)
    spot_checkpoint_reach_m: float = 1.0  # a spot checkpoint counts when the front bumper is this close
    # --- stop lines, intersections (DARPA §5.2) ---------------------------------------------
    stop_line_max_m: float = 1.0  # DARPA: front bumper within 1 m of the stop line
    stop_window_back_m: float = 10.0  # stops this far before a stop line belong to its approach
    stop_window_front_m: float = 5.0  # ... and this far past it (overshoot)
    stop_gate_lateral_margin_m: float = 0.5  # added to the half lane width of the stop line's gate
    register_back_m: float = 3.0  # a vehicle stopped this close before a stop line waits there
    register_front_m: float = 2.0  # ... or this far past it
    depart_m: float = 2.0  # a waiting vehicle departs when its front moved this far past where it stopped
    depart_line_m: float = 1.0  # ... and at least this far past the line
    precedence_tie_s: float = 0.5  # arrivals closer than this are simultaneous (no precedence)
    intersection_delay_max_s: float = 10.0  # DARPA: under 10 s delay at a clear intersection
    clear_radius_m: float = 30.0  # a moving vehicle this close to the intersection centre makes it not clear
    # --- following / stopped-behind (DARPA §5.2) ----------------------------------------------
    lead_range_m: float = 60.0  # a lead vehicle is in the ego lane ahead within this gap
    following_lead_speed_mps: float = 15.0 * MPH
    following_lead_speed_tol_mps: float = 2.0 * MPH
    following_limit_mps: float = 20.0 * MPH
    following_limit_tol_mps: float = 1.0 * MPH
    following_min_gap_m: float = 15.0  # DARPA: never closer than 15 m
    following_max_gap_m: float = 40.0  # DARPA: stays within 40 m
    following_min_duration_s: float = 3.0  # a following phase shorter than this does not count
    stopped_behind_min_m: float = 5.0  # DARPA: stops between 5 and 10 m behind a stopped lead
    stopped_behind_max_m: float = 10.0
    stopped_behind_range_m: float = 25.0  # a stop with a stopped lead closer than this is a stop behind it
    # --- passing (DARPA §5.2) ---------------------------------------------------------------------
    pass_offset_m: float = 0.5  # the ego left (or is back in) its lane centre beyond this lateral offset
    pass_trigger_range_m: float = 40.0  # a stopped lead closer than this when the ego pulls out is passed
    pass_max_distance_m: float = 40.0  # DARPA: complete maneuver within 40 m
    pass_min_separation_m: float = 8.0  # DARPA: 8 m fore and aft
    # --- merging (DARPA §5.2) ---------------------------------------------------------------------
    merge_min_gap_s: float = 10.0  # DARPA: pull into traffic with a gap of at least 10 s
    merge_min_spacing_m: float = 8.0  # DARPA: 8 m fore and aft spacing during the maneuver
    merge_consider_s: float = 30.0  # vehicles arriving later than this are not traffic to merge with
    merge_window_m: float = 40.0  # spacing is watched until this far past the intersection lane
    # --- parking, e-stop -------------------------------------------------------------------------
    parking_approach_m: float = 15.0  # collisions count from when the front is this close to the spot
    estop_min_speed_mps: float = 18.0 * MPH  # a pause at about 20 mph exercises the e-stop criterion
    estop_max_distance_m: float = 20.0  # DARPA: stop in under 20 m
    # --- collisions, TTC (nuPlan) ---------------------------------------------------------------
    collision_stopped_speed_mps: float = 0.05  # nuPlan's stopped threshold for fault classification
    ttc_horizon_s: float = 5.0
    ttc_step_s: float = 0.1
    ttc_bound_s: float = 0.95
    # --- nuPlan-style score ------------------------------------------------------------------------
    progress_min_ratio: float = 0.2
    overspeed_normaliser_mps: float = 2.23
    weight_ttc: float = 5.0
    weight_progress: float = 5.0
    weight_speed: float = 4.0
    weight_comfort: float = 2.0
    comfort_lon_accel_min_mps2: float = -4.05
    comfort_lon_accel_max_mps2: float = 2.40
    comfort_lat_accel_max_mps2: float = 4.89
    comfort_yaw_rate_max_rps: float = 0.95
    comfort_yaw_accel_max_rps2: float = 1.93
    comfort_lon_jerk_max_mps3: float = 4.13
    comfort_jerk_max_mps3: float = 8.37
