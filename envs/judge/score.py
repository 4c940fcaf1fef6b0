"""A nuPlan-style closed-loop score from the judge's metrics.

score = Π(multipliers) × Σ wᵢ·sᵢ / Σ wᵢ, after the nuPlan CLS (nuplan-devkit metric docs, see
``docs/judge.md``). The multipliers are no at-fault collision, drivable-area compliance,
driving-direction compliance and making progress; the weighted parts TTC within bound (5),
progress (5), speed-limit compliance (4) and comfort (2). Where nuPlan compares with the expert's
log, this judge compares with the route: the reference progress is the route length the mission
planner expects to be driven in the episode's duration.
"""

from __future__ import annotations

from collections.abc import Mapping

from envs.judge.params import JudgeParams


def comfort_ok(m: Mapping[str, float], p: JudgeParams) -> bool:
    """nuPlan's ego_is_comfortable: every bound holds over the whole episode."""
    return (p.comfort_lon_accel_min_mps2 <= m["min_lon_accel_mps2"]
            and m["max_lon_accel_mps2"] <= p.comfort_lon_accel_max_mps2
            and m["max_abs_lat_accel_mps2"] <= p.comfort_lat_accel_max_mps2
            and m["max_abs_yaw_rate_rps"] <= p.comfort_yaw_rate_max_rps
            and m["max_abs_yaw_accel_rps2"] <= p.comfort_yaw_accel_max_rps2
            and m["max_abs_lon_jerk_mps3"] <= p.comfort_lon_jerk_max_mps3
            and m["max_abs_jerk_mps3"] <= p.comfort_jerk_max_mps3)


def nuplan_score(*, at_fault_vehicle_collisions: int, at_fault_object_collisions: int, off_road_frames: int,
                 max_wrong_way_window_m: float, progress_m: float, reference_progress_m: float,
                 min_ttc_s: float | None, overspeed_integral_m: float, duration_s: float,
                 comfort: Mapping[str, float], params: JudgeParams) -> dict[str, float]:
    """Every part of the score and the total, each in [0, 1]."""
    p = params
    if at_fault_vehicle_collisions > 0 or at_fault_object_collisions >= 2:
        collisions = 0.0
    elif at_fault_object_collisions == 1:
        collisions = 0.5
    else:
        collisions = 1.0
    drivable = 0.0 if off_road_frames > 0 else 1.0
    if max_wrong_way_window_m <= p.wrong_way_compliance_m:
        direction = 1.0
    elif max_wrong_way_window_m <= p.wrong_way_violation_m:
        direction = 0.5
    else:
        direction = 0.0
    progress = min(1.0, max(progress_m, 0.1) / max(reference_progress_m, 0.1))
    making_progress = 1.0 if progress >= p.progress_min_ratio else 0.0
    ttc = 1.0 if min_ttc_s is None or min_ttc_s >= p.ttc_bound_s else 0.0
    if duration_s > 0.0:
        speed = max(0.0, 1.0 - overspeed_integral_m / (p.overspeed_normaliser_mps * duration_s))
    else:
        speed = 1.0
    comfortable = 1.0 if comfort_ok(comfort, p) else 0.0
    weights = (p.weight_ttc, p.weight_progress, p.weight_speed, p.weight_comfort)
    parts = (ttc, progress, speed, comfortable)
    weighted = sum(w * s for w, s in zip(weights, parts, strict=True)) / sum(weights)
    total = collisions * drivable * direction * making_progress * weighted
    return {"no_at_fault_collisions": collisions, "drivable_area_compliance": drivable,
            "driving_direction_compliance": direction, "making_progress": making_progress,
            "ttc_within_bound": ttc, "progress": progress, "speed_limit_compliance": speed,
            "comfort": comfortable, "total": total}
