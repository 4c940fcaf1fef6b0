"""Every parameter of the AnnieWAY planner, typed, documented, with units in the names.

Defaults follow Team AnnieWAY's published constants where they exist (trigger distances, wait
and recovery timeouts, the blockade standstill time) and the DARPA Urban Challenge rules where
they set a number (stop within 1 m, 10 s merge gap, 8 m spacing, 15-40 m following). Presets
are data: YAML files in ``fsm_baseline/presets/`` that override any subset of the fields.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

PRESET_DIR = Path(__file__).resolve().parent / "presets"


class ParamsError(ValueError):
    """A preset file or override that does not fit :class:`PlannerParams`."""


@dataclass(frozen=True, slots=True)
class PlannerParams:
    """The planner's parameters. Field docstrings are the comments beside each field."""

    # cycle
    cycle_hz: float = 10.0  # EvProcess frequency the planner is built for (the paper's fixed cycle)
    optional_change_cooldown_s: float = 10.0  # after finding no lane for an optional change, wait this long
    trajectory_horizon_s: float = 6.0  # length of each emitted trajectory
    trajectory_dt_s: float = 0.2  # sample spacing of emitted trajectories

    # vehicle
    ego_length_m: float = 4.8
    ego_width_m: float = 1.8

    # speed and comfort
    max_accel_mps2: float = 1.5
    comfort_decel_mps2: float = 2.0
    max_decel_mps2: float = 3.5  # braking limit of the actuator (VW PQ platform limit)
    error_decel_mps2: float = 2.5  # controlled stop in Error and Pause
    default_speed_mps: float = 8.9  # 20 mph where the mission gives no limit
    speed_limit_margin_mps: float = 0.2  # stay this far below the limit
    curve_lateral_accel_mps2: float = 2.0  # speed through curves: v = sqrt(a_lat / curvature)
    turn_speed_mps: float = 4.5  # through intersection turns
    zone_speed_mps: float = 2.5  # in zones and parking lots
    zone_approach_speed_mps: float = 4.0

    # car following (IDM-style desired gap: standstill + time gap * speed)
    standstill_gap_m: float = 7.5  # DARPA: stop 5-10 m behind a stopped vehicle
    time_gap_s: float = 1.5  # 15 mph lead -> 17.5 m gap, inside DARPA's 15-40 m
    lead_search_distance_m: float = 80.0
    lead_lateral_margin_m: float = 0.3  # objects this much inside the lane edge count as in the lane

    # trigger distances (AnnieWAY)
    stopline_trigger_m: float = 50.0
    intersection_trigger_m: float = 55.0
    lane_change_trigger_m: float = 15.0
    kturn_trigger_m: float = 20.0
    zone_trigger_m: float = 30.0

    # stopping
    stopped_speed_mps: float = 0.15
    min_wait_stopline_s: float = 0.5  # AnnieWAY MIN_WAIT_STOPLINE
    drive_stop_wait_s: float = 1.0  # DriveStop: stop point outside an intersection

    # intersections and merging (moving traffic check)
    merge_gap_s: float = 10.0  # DARPA: pull into traffic with a gap of at least 10 s
    merge_spacing_m: float = 8.0  # DARPA: merge with at least 8 m spacing
    mtc_hysteresis_s: float = 1.0  # a free check must hold this long before driving
    mtc_gap_margin_s: float = 1.0  # the merge gap is asked for this much longer than DARPA's 10 s
    mtc_clear_margin_s: float = 3.0  # and the other arrives this long after the ego has cleared the point
    mtc_horizon_s: float = 15.0
    mtc_conflict_radius_m: float = 1.6  # paths closer than this plus half the other's width conflict
    stopline_register_radius_m: float = 4.0  # a vehicle this close to another stop line waits there
    intersection_through_m: float = 25.0  # a lane crossing an intersection straight on: its extent
    max_intersection_wait_s: float = 180.0  # AnnieWAY INTERSECTION_MAX_WAIT_TIME
    intersection_deadlock_s: float = 4.0  # standing inside, each in the other's way, this long: back off
    intersection_backoff_m: float = 4.0  # at most this far the ego backs off out of the other's way (once)

    # blockades and lane changes
    blockade_standstill_s: float = 10.0  # AnnieWAY VEHICLE_STAND_TILL_BLOCKADE_TIME
    blockade_distance_m: float = 25.0  # only obstacles this close ahead make a blockade
    slow_lead_ratio: float = 0.6  # lead slower than this x desired speed triggers an overtake
    slow_lead_duration_s: float = 5.0
    lane_change_length_m: float = 20.0  # the ramp from one lane to the next
    lane_change_safety_m: float = 8.0  # DARPA 8 m fore/aft separation
    lane_change_check_horizon_s: float = 8.0
    overtake_min_free_s: float = 12.0  # oncoming lane free for this long before overtaking on it
    change_back_gap_m: float = 8.5  # the rear passes the obstacle by this much before changing back (DARPA 8 m)
    change_back_length_m: float = 12.0  # the ramp back from the oncoming lane
    pass_ramp_length_m: float = 12.0  # the ramp out when passing an obstacle (DARPA: the pass within 40 m)
    pass_fore_gap_m: float = 5.0  # the ramp out ends this far before the obstacle
    pass_fore_separation_m: float = 8.5  # leave the lane at least this far behind it (DARPA: 8 m fore and aft)
    backup_speed_mps: float = 1.5  # reversing along the lane to make room for a pass
    backup_clearance_m: float = 5.0  # keep this far from whatever stands behind when reversing
    overtake_speed_mps: float = 4.0  # speed while passing on the oncoming lane
    lane_change_abort_ttc_s: float = 3.0  # acute danger: an oncoming vehicle this close in time

    # progress monitoring and recovery
    recovery_progress_m: float = 0.5  # AnnieWAY RECOVERY_PROGRESS_INDICATOR
    drive_progress_timeout_s: float = 25.0  # short: DriveOnLane assumes a clear passage
    drive_stop_progress_timeout_s: float = 30.0  # DriveStop: stopping, waiting, going on
    lane_change_progress_timeout_s: float = 40.0
    intersection_progress_timeout_s: float = 60.0
    zone_progress_timeout_s: float = 90.0
    recover_attempts: int = 2  # specific recoveries before GlobalRecover
    recover_distance_m: float = 20.0  # DriveRecover goal: this far further along the mission
    global_recovery_timeout_s: float = 1200.0  # AnnieWAY GLOBAL_RECOVERY_TIMEOUT
    off_track_distance_m: float = 6.0  # farther from the route: GetBackOnTrack

    # zones
    zone_parked_s: float = 5.0  # ZoneParked
    checkpoint_reached_m: float = 1.5
    goal_overrun_m: float = 0.2  # stop with the front bumper this far past the last checkpoint (it must cross it)

    # free-space manoeuvres (zone, K-turn, recoveries): the ego's kinematics as the planners see them
    free_space_wheelbase_m: float = 5.0  # rear axle to front axle of the tracked bicycle (highway-env: 5 m)
    free_space_ref_from_rear_axle_m: float = 2.5  # the pose reference point (car centre) ahead of the rear axle
    free_space_turning_radius_m: float = 8.0  # rear axle at full lock (5 m / tan 0.6 rad = 7.3 m) plus margin
    free_space_retry_s: float = 2.0  # wait before planning a failed free-space path again
    free_space_attempts: int = 3  # failed plans in a row before the state counts a recovery failure
    free_space_progress_timeout_s: float = 30.0  # no progress along a free-space path this long: failed
    free_space_margin_m: float = 15.0  # the drivable window reaches this far around start and goal
    free_space_segment_end_m: float = 0.6  # stopped this close to a segment's end: take the next gear segment
    zone_entry_inset_m: float = 1.0  # ZoneApproach stops the front bumper this far past the perimeter entry
    zone_port_reach_m: float = 20.0  # lane strips within this of a zone entry/exit join the zone's drivable area
    zone_exit_clearance_m: float = 1.5  # exit goal: rear axle this far along the outbound lane
    zone_goal_heading_tolerance_rad: float = 0.26  # 15 deg: a finished path this well aligned reached its goal
    kturn_stop_before_m: float = 1.0  # DriveKTurn stops the front bumper this far before the U-turn point
    reentry_ahead_m: float = 12.0  # GetBackOnTrack: reentry point at least this far along the next lane
    global_recover_leg_m: float = 60.0  # GlobalRecover plans legs of at most this length towards the checkpoint

    # pause
    pause_move_threshold_m: float = 2.0  # moved further while paused: history discarded
    long_term_pause_s: float = 180.0  # AnnieWAY SWITCH_TO_LONGTERM_PAUSE

    def replace(self, **changes: Any) -> PlannerParams:
        return _from_mapping(changes, "override", base=self)


def _from_mapping(data: dict[str, Any], source: str, base: PlannerParams | None = None) -> PlannerParams:
    known = {f.name: f for f in fields(PlannerParams)}
    base = base or PlannerParams()
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise ParamsError(f"{source}: unknown planner parameter '{key}'")
        default = getattr(base, key)
        if isinstance(default, bool) or not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ParamsError(f"{source}: parameter '{key}' must be a number, got {value!r}")
        if isinstance(default, int) and not isinstance(value, int):
            raise ParamsError(f"{source}: parameter '{key}' must be a whole number, got {value!r}")
        if value != value or value < 0:  # NaN or negative
            raise ParamsError(f"{source}: parameter '{key}' must be >= 0, got {value!r}")
        values[key] = type(default)(value)
    return dataclasses.replace(base, **values)


def load_preset(name_or_path: str | Path) -> PlannerParams:
    """Parameters from a preset YAML (a name in ``fsm_baseline/presets`` or a path)."""
    path = Path(name_or_path)
    if not path.exists():
        path = PRESET_DIR / f"{name_or_path}.yaml"
    if not path.exists():
        names = ", ".join(sorted(p.stem for p in PRESET_DIR.glob("*.yaml")))
        raise ParamsError(f"preset '{name_or_path}' not found (presets: {names})")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ParamsError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ParamsError(f"{path}: a preset is a mapping of parameter names to numbers")
    return _from_mapping(data, str(path))
