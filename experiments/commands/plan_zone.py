"""``annieway plan-zone RNDF ZONE_ID --spot SPOT_ID --out path.png``: park in a spot and leave again.

Plans with the zone planner from the zone's first entry to the spot (forward in) and from the
spot back out (in reverse) to the zone's first exit, with cars parked in the neighbouring spots
unless ``--empty``; plots the zone, the obstacles and both paths.
"""

from __future__ import annotations

import argparse
import json

from annieway_gym.world.rndf import read_rndf
from experiments.cli import UserError
from experiments.commands._files import resolve
from fsm_baseline.planning.costmap import PlanningInputError
from fsm_baseline.planning.params import ZonePlannerParams
from fsm_baseline.planning.zone_map import ZoneMap, build_zone_map, port_pose
from fsm_baseline.planning.zone_planner import ZoneGoal, ZonePlan, ZonePlanner, footprints_along

NAME = "plan-zone"
HELP = "plan from a zone's entry into a parking spot and out to an exit; plot it (and print JSON with --json)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rndf", help="RNDF file (or a shipped name: nqe, sample)")
    parser.add_argument("zone_id", type=int, help="zone id as in the RNDF, e.g. 14")
    parser.add_argument("--spot", required=True, help="spot id as in the RNDF, e.g. 14.1")
    parser.add_argument("--out", required=True, help="image file to write (.png, .svg, .pdf)")
    parser.add_argument("--json", action="store_true", help="print found, length_m, planning_time_s, direction_changes")
    parser.add_argument("--empty", action="store_true", help="no parked cars in the neighbouring spots")
    parser.add_argument("--lenient", action="store_true", help="warn instead of failing on RNDF inconsistencies")


def _plot(out: str, zone: ZoneMap, plans: list[ZonePlan], params: ZonePlannerParams) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 8))
    ax.plot(*zone.perimeter.exterior.xy, color="black", lw=1.5, label="perimeter")
    for spot in zone.spots.values():
        ax.plot(*spot.polygon.exterior.xy, color="tab:blue", lw=0.8)
        ax.annotate(spot.spot_id, spot.checkpoint_xy_m, fontsize=7)
    for obstacle in zone.obstacles:
        ax.fill(*obstacle.exterior.xy, color="0.5", alpha=0.8)
    for port in zone.entries:
        ax.plot(*port.xy_m, "g^", ms=8)
    for port in zone.exits:
        ax.plot(*port.xy_m, "rv", ms=8)
    for plan, colour, label in zip(plans, ("tab:green", "tab:red"), ("park", "leave"), strict=False):
        if not plan.found:
            continue
        for traj in plan.trajectories:
            style = "-" if traj.gear.name == "DRIVE" else "--"
            ax.plot(traj.x_m, traj.y_m, style, color=colour, lw=1.5)
        for fp in footprints_along(plan.poses, params.vehicle, every=25):
            ax.plot(*fp.exterior.xy, color=colour, lw=0.4, alpha=0.6)
        ax.plot([], [], color=colour, label=f"{label} ({plan.length_m:.1f} m, {plan.direction_changes} cusps)")
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"zone {zone.zone_id}: solid forward, dashed reverse")
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    rndf = read_rndf(resolve(args.rndf, "RNDF"), strict=not args.lenient)
    params = ZonePlannerParams()
    v = params.vehicle
    try:
        zone = build_zone_map(rndf, args.zone_id)
        spot = zone.spot(args.spot)
        if not args.empty:
            zone = zone.with_parked_cars(zone.neighbour_spots(args.spot), v)
        if not zone.entries or not zone.exits:
            raise UserError(f"zone {args.zone_id} has no entry or no exit")
        planner = ZonePlanner.from_zone_map(zone, params)
    except PlanningInputError as exc:
        raise UserError(str(exc)) from exc
    start = port_pose(zone.entries[0], planner.base_checker, v, entering=True)
    exit_pose = port_pose(zone.exits[0], planner.base_checker, v, entering=False)
    if start is None or exit_pose is None:
        raise UserError(f"no free pose at the entry or exit of zone {args.zone_id}")
    park = planner.plan(start, ZoneGoal.park(spot, v))
    leave = planner.plan(spot.parked_pose(v), ZoneGoal.leave_spot(exit_pose, zone.exits[0].point_id))
    _plot(args.out, zone, [park, leave], params)
    found = park.found and leave.found
    result = {
        "found": found,
        "length_m": round(park.length_m + leave.length_m, 3),
        "planning_time_s": round(park.planning_time_s + leave.planning_time_s, 4),
        "direction_changes": park.direction_changes + leave.direction_changes,
        "park": park.summary(),
        "leave": leave.summary(),
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"wrote {args.out}: park {park.summary()}, leave {leave.summary()}")
    return 0 if found else 1
