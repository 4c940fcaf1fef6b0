"""RNDF text for the synthetic scenes (intersection, roads, parking lot), parsed by the project's reader.

Every env hands the planner a real :class:`RoadGraph` in ``EpisodeInit``, so the synthetic layouts
are written as RNDF files (generated here from metric geometry around a fixed origin and parsed
with :func:`annieway_gym.world.rndf.parse_rndf`) rather than as highway-env lanes. The graph's own
local frame is centred on the map's bounding box; the layouts are laid out so that this centre is
close to the metric origin used here, but nothing downstream relies on that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from annieway_gym.world.geometry import LocalFrame
from annieway_gym.world.graph_builder import build_road_graph
from annieway_gym.world.rndf import FEET_TO_M, parse_rndf
from annieway_gym.world.road_graph import RoadGraph

ORIGIN = LocalFrame(49.0130, 8.4190)  # Karlsruhe: any origin works, a fixed one keeps files identical
LANE_WIDTH_M = 4.0
XY = tuple[float, float]


@dataclass
class _LaneSpec:
    points: list[XY]
    width_m: float = LANE_WIDTH_M
    left_boundary: str | None = None
    right_boundary: str | None = None
    stops: set[int] = field(default_factory=set)  # waypoint numbers (1-based)
    checkpoints: dict[int, int] = field(default_factory=dict)  # waypoint number -> checkpoint id
    exits: list[tuple[int, str]] = field(default_factory=list)  # (waypoint number, target id)


@dataclass
class _ZoneSpec:
    perimeter: list[XY]
    exits: list[tuple[int, str]]
    spots: Sequence[tuple[XY, XY, float, int | None]]  # wp1, wp2, width_m, checkpoint id


class RndfWriter:
    """Collects segments and zones in metres and writes them as RNDF text."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.segments: list[tuple[str, list[_LaneSpec]]] = []
        self.zones: list[tuple[str, _ZoneSpec]] = []

    def segment(self, name: str, lanes: Sequence[_LaneSpec]) -> int:
        self.segments.append((name, list(lanes)))
        return len(self.segments)

    def zone(self, name: str, spec: _ZoneSpec) -> int:
        self.zones.append((name, spec))
        return len(self.segments) + len(self.zones)

    @staticmethod
    def _ll(xy: XY) -> str:
        lat, lon = ORIGIN.to_latlon(xy[0], xy[1])
        return f"{float(lat):.8f}\t{float(lon):.8f}"

    def text(self) -> str:
        out = [f"RNDF_name\t{self.name}", f"num_segments\t{len(self.segments)}", f"num_zones\t{len(self.zones)}",
               "format_version\t1.0", "creation_date\t2024-01-01"]
        for s, (name, lanes) in enumerate(self.segments, start=1):
            out += [f"segment\t{s}", f"num_lanes\t{len(lanes)}", f"segment_name\t{name}"]
            for ln, lane in enumerate(lanes, start=1):
                out += [f"lane\t{s}.{ln}", f"num_waypoints\t{len(lane.points)}",
                        f"lane_width\t{round(lane.width_m / FEET_TO_M)}"]
                if lane.left_boundary:
                    out.append(f"left_boundary\t{lane.left_boundary}")
                if lane.right_boundary:
                    out.append(f"right_boundary\t{lane.right_boundary}")
                out += [f"checkpoint\t{s}.{ln}.{w}\t{c}" for w, c in sorted(lane.checkpoints.items())]
                out += [f"stop\t{s}.{ln}.{w}" for w in sorted(lane.stops)]
                out += [f"exit\t{s}.{ln}.{w}\t{target}" for w, target in lane.exits]
                out += [f"{s}.{ln}.{w}\t{self._ll(p)}" for w, p in enumerate(lane.points, start=1)]
                out.append("end_lane")
            out.append("end_segment")
        for z, (name, spec) in enumerate(self.zones, start=len(self.segments) + 1):
            out += [f"zone\t{z}", f"num_spots\t{len(spec.spots)}", f"zone_name\t{name}", f"perimeter\t{z}.0",
                    f"num_perimeterpoints\t{len(spec.perimeter)}"]
            out += [f"exit\t{z}.0.{w}\t{target}" for w, target in spec.exits]
            out += [f"{z}.0.{w}\t{self._ll(p)}" for w, p in enumerate(spec.perimeter, start=1)]
            out.append("end_perimeter")
            for k, (a, b, width, cp) in enumerate(spec.spots, start=1):
                out += [f"spot\t{z}.{k}", f"spot_width\t{round(width / FEET_TO_M)}"]
                if cp is not None:
                    out.append(f"checkpoint\t{z}.{k}.2\t{cp}")
                out += [f"{z}.{k}.1\t{self._ll(a)}", f"{z}.{k}.2\t{self._ll(b)}", "end_spot"]
            out.append("end_zone")
        out.append("end_file")
        return "\n".join(out) + "\n"


def _line(start: XY, end: XY, n: int) -> list[XY]:
    return [(start[0] + (end[0] - start[0]) * k / (n - 1), start[1] + (end[1] - start[1]) * k / (n - 1))
            for k in range(n)]


# --- intersection ---------------------------------------------------------------------------------
ARMS = ("east", "north", "west", "south")  # segment k+1 is arm k; lane 1 inbound, lane 2 outbound
ARM_ANGLE = {"east": 0.0, "north": math.pi / 2, "west": math.pi, "south": -math.pi / 2}


def intersection_rndf(layout: str, arm_length_m: float = 80.0, box_m: float = 9.0) -> str:
    """A four-arm intersection. ``layout``: ``all_way_stop`` (every entry has a stop line) or
    ``priority`` (east-west is the priority road without stops; north and south entries stop).

    Checkpoints: 1..4 at the far end of each outbound lane (east, north, west, south), 5..8 at the
    start of each inbound lane.
    """
    if layout not in ("all_way_stop", "priority"):
        raise ValueError(f"unknown intersection layout {layout!r}")
    w = RndfWriter(f"annieway_intersection_{layout}")
    for k, arm in enumerate(ARMS):
        th = ARM_ANGLE[arm]
        ux, uy = math.cos(th), math.sin(th)
        nx, ny = -uy, ux
        off = LANE_WIDTH_M / 2
        inbound = _line((arm_length_m * ux + off * nx, arm_length_m * uy + off * ny),
                        (box_m * ux + off * nx, box_m * uy + off * ny), 4)
        outbound = _line((box_m * ux - off * nx, box_m * uy - off * ny),
                         (arm_length_m * ux - off * nx, arm_length_m * uy - off * ny), 4)
        stop = layout == "all_way_stop" or arm in ("north", "south")
        exits = [(4, f"{j + 1}.2.1") for j in range(4) if j != k]
        lane_in = _LaneSpec(inbound, left_boundary="double_yellow", right_boundary="solid_white",
                            stops={4} if stop else set(), checkpoints={1: 5 + k}, exits=exits)
        lane_out = _LaneSpec(outbound, left_boundary="double_yellow", right_boundary="solid_white",
                             checkpoints={4: 1 + k})
        w.segment(arm, [lane_in, lane_out])
    return w.text()


# --- straight roads (lane change, overtaking) -----------------------------------------------------
def road_rndf(lanes_forward: int, lanes_backward: int, length_m: float = 400.0, n_waypoints: int = 9) -> str:
    """A straight road along x: ``lanes_forward`` lanes eastbound (lane 1 rightmost), then
    ``lanes_backward`` westbound lanes. Checkpoint 1 at the east end of lane 1, 2 at its start,
    3 at the west end of the first westbound lane (if any).
    """
    w = RndfWriter(f"annieway_road_{lanes_forward}x{lanes_backward}")
    lanes: list[_LaneSpec] = []
    half = length_m / 2
    for i in range(lanes_forward):  # lane 1 is the rightmost (lowest y)
        if lanes_backward:
            y = -LANE_WIDTH_M / 2 - (lanes_forward - 1 - i) * LANE_WIDTH_M
        else:
            y = (i - (lanes_forward - 1) / 2) * LANE_WIDTH_M
        left = "broken_white" if i < lanes_forward - 1 else ("double_yellow" if lanes_backward else "solid_white")
        right = "broken_white" if i > 0 else "solid_white"
        cps = {n_waypoints: 1, 1: 2} if i == 0 else {}
        lanes.append(_LaneSpec(_line((-half, y), (half, y), n_waypoints), left_boundary=left, right_boundary=right,
                               checkpoints=cps))
    for i in range(lanes_backward):  # westbound, the first next to the centre line
        y = LANE_WIDTH_M / 2 + i * LANE_WIDTH_M
        left = "double_yellow" if i == 0 else "broken_white"
        right = "broken_white" if i < lanes_backward - 1 else "solid_white"
        cps = {n_waypoints: 3} if i == 0 else {}
        lanes.append(_LaneSpec(_line((half, y), (-half, y), n_waypoints), left_boundary=left, right_boundary=right,
                               checkpoints=cps))
    w.segment("main_road", lanes)
    return w.text()


# --- parking lot ----------------------------------------------------------------------------------
def parking_rndf(n_spots: int = 8, spot_width_m: float = 3.0, spot_depth_m: float = 6.0) -> str:
    """A two-way access road along x (west of the lot) and a rectangular zone with a row of spots.

    Segment 1 lane 1 runs east into the zone entry (perimeter point 1); the zone exit (perimeter
    point 2) leads onto lane 2 westbound. Checkpoint 1 is the start of lane 1, 2 the end of lane 2,
    10 + k the centre of spot k.
    """
    w = RndfWriter("annieway_parking_lot")
    x0, x1 = -40.0, 40.0  # zone extent
    y0, y1 = -20.0, 20.0
    road_len = 50.0
    lane_in = _LaneSpec(_line((x0 - road_len, -LANE_WIDTH_M / 2), (x0, -LANE_WIDTH_M / 2), 4),
                        left_boundary="double_yellow", right_boundary="solid_white", checkpoints={1: 1},
                        exits=[(4, "2.0.1")])
    lane_out = _LaneSpec(_line((x0, LANE_WIDTH_M / 2), (x0 - road_len, LANE_WIDTH_M / 2), 4),
                         left_boundary="solid_white", right_boundary="double_yellow", checkpoints={4: 2})
    w.segment("access_road", [lane_in, lane_out])
    spots = []
    row_y = y1 - 2.0  # spots along the north edge, facing north
    first_x = -(n_spots - 1) * spot_width_m / 2
    for k in range(n_spots):
        x = first_x + k * spot_width_m
        spots.append(((x, row_y - spot_depth_m), (x, row_y - spot_depth_m / 2 + 0.5), spot_width_m, 10 + k + 1))
    perimeter = [(x0, -LANE_WIDTH_M / 2), (x0, LANE_WIDTH_M / 2), (x0, y1), (x1, y1), (x1, y0), (x0, y0)]
    w.zone("parking_lot", _ZoneSpec(perimeter, exits=[(2, "1.2.1")], spots=spots))
    return w.text()


def graph_from_text(text: str, source: str) -> RoadGraph:
    """Parse and build a graph; each env builds its own (blockade flags are per graph)."""
    return build_road_graph(parse_rndf(text, source=source))
