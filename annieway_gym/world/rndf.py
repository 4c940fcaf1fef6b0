"""Reader for the DARPA Route Network Definition File (RNDF), May 2006 / 2007 format.

The grammar (segments, lanes, waypoints, optional lane headers, zones with perimeters and
parking spots) is the DARPA "RNDF and MDF Formats" document. No maintained Python RNDF
package exists, so the reader is our own. It is a single forward pass over tokenised lines;
every loop consumes a line, so it cannot hang on any input.

Strict mode (the default) raises :class:`RndfError` on every inconsistency. Lenient mode raises
only on syntax it cannot read and warns (:class:`RndfWarning`) on header counts that disagree
with the body, dangling exits, checkpoints or stops on unknown waypoints and duplicate ids,
keeping what it safely can (first definition wins; dangling references are dropped).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from annieway_gym.world._lines import FormatError, Line, LineCursor, count_lines, read_text, tokenise
from annieway_gym.world.geometry import LocalFrame

WaypointId = tuple[int, int, int]
LaneId = tuple[int, int]

BOUNDARY_TYPES = ("double_yellow", "solid_yellow", "solid_white", "broken_white")
_LANE_FIELDS = ("lane_width", "left_boundary", "right_boundary", "checkpoint", "stop", "exit")
FEET_TO_M = 0.3048


class RndfError(FormatError):
    """An RNDF that cannot be read: ``file:line: what was expected``."""


class RndfWarning(UserWarning):
    """An RNDF inconsistency that lenient mode skipped."""


def format_id(ident: tuple[int, ...]) -> str:
    """``(1, 2, 3)`` -> ``"1.2.3"``."""
    return ".".join(str(i) for i in ident)


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A point in WGS84 decimal degrees with its RNDF id (perimeter points have lane 0)."""

    id: WaypointId
    lat_deg: float
    lon_deg: float


@dataclass(frozen=True, slots=True)
class Exit:
    """A connection from an exit waypoint to an entry waypoint (a lane or zone perimeter point)."""

    exit_id: WaypointId
    entry_id: WaypointId
    line: int = 0


@dataclass(slots=True)
class Lane:
    """One lane of a segment: ordered waypoints plus the optional header fields."""

    id: LaneId
    waypoints: list[Waypoint]
    width_ft: float | None = None
    left_boundary: str | None = None
    right_boundary: str | None = None
    checkpoints: dict[WaypointId, int] = field(default_factory=dict)
    stops: set[WaypointId] = field(default_factory=set)
    exits: list[Exit] = field(default_factory=list)

    @property
    def width_m(self) -> float | None:
        return None if self.width_ft is None else self.width_ft * FEET_TO_M


@dataclass(slots=True)
class Segment:
    id: int
    lanes: dict[int, Lane]
    name: str | None = None


@dataclass(slots=True)
class Perimeter:
    """A zone's boundary polygon; some points are exits out of the zone or entries into it."""

    points: list[Waypoint]
    exits: list[Exit] = field(default_factory=list)


@dataclass(slots=True)
class Spot:
    """A parking spot: waypoint 1 is the entry, waypoint 2 the centre (its checkpoint)."""

    id: LaneId
    waypoints: list[Waypoint]
    width_ft: float | None = None
    checkpoint: tuple[WaypointId, int] | None = None

    @property
    def width_m(self) -> float | None:
        return None if self.width_ft is None else self.width_ft * FEET_TO_M


@dataclass(slots=True)
class Zone:
    id: int
    perimeter: Perimeter
    spots: dict[int, Spot]
    name: str | None = None


@dataclass(slots=True)
class Rndf:
    """A whole route network: segments and zones by id, plus lookups built once after reading."""

    name: str
    source: str
    segments: dict[int, Segment]
    zones: dict[int, Zone]
    format_version: str | None = None
    creation_date: str | None = None
    problems: list[str] = field(default_factory=list)
    waypoints: dict[WaypointId, Waypoint] = field(default_factory=dict)
    checkpoints: dict[int, WaypointId] = field(default_factory=dict)

    @property
    def exits(self) -> list[Exit]:
        out = [e for s in self.segments.values() for ln in s.lanes.values() for e in ln.exits]
        out += [e for z in self.zones.values() for e in z.perimeter.exits]
        return out

    def lane(self, lane_id: LaneId) -> Lane:
        return self.segments[lane_id[0]].lanes[lane_id[1]]

    def local_frame(self) -> LocalFrame:
        """The map's local metric frame: centred on the bounding box of all its points."""
        pts = list(self.waypoints.values())
        return LocalFrame.centred_on([p.lat_deg for p in pts], [p.lon_deg for p in pts])

    def stops(self) -> set[WaypointId]:
        return {w for s in self.segments.values() for ln in s.lanes.values() for w in ln.stops}


def read_rndf(path: str | Path, strict: bool = True) -> Rndf:
    """Read an RNDF file. Raises :class:`RndfError` naming the file and line on bad input."""
    path = Path(path)
    text = read_text(path, lambda msg: RndfError(str(path), 0, msg))
    return parse_rndf(text, source=str(path), strict=strict)


def parse_rndf(text: str, source: str = "<rndf>", strict: bool = True) -> Rndf:
    """Parse RNDF text (see :func:`read_rndf`)."""
    cur = LineCursor(tokenise(text), source, RndfError, RndfWarning, strict, end_line=count_lines(text))
    return _RndfParser(cur).parse()


_LaneRef = tuple[Line, str, WaypointId, object]  # a checkpoint/stop/exit line, resolved at end_lane


class _RndfParser:
    def __init__(self, cur: LineCursor) -> None:
        self.cur = cur
        self.waypoints: dict[WaypointId, tuple[Waypoint, int]] = {}
        self.checkpoint_lines: dict[WaypointId, int] = {}  # line of each kept 'checkpoint'

    # --- file -------------------------------------------------------------------------------
    def parse(self) -> Rndf:
        cur = self.cur
        name_line = cur.next("'RNDF_name'")
        if name_line.keyword != "RNDF_name":
            raise cur.fail(name_line, f"expected 'RNDF_name', found '{name_line.keyword}'")
        rndf = Rndf(name=cur.header_text(name_line), source=cur.source,
                    segments={}, zones={})
        seg_line = cur.expect("num_segments", 1)
        num_segments = cur.integer(seg_line, seg_line.tokens[1], "num_segments")
        zone_line = cur.expect("num_zones", 1)
        num_zones = cur.integer(zone_line, zone_line.tokens[1], "num_zones")
        while cur.peek_keyword() in ("format_version", "creation_date"):
            line = cur.next("header")
            setattr(rndf, line.keyword, cur.header_text(line))
        while True:
            line = cur.next("'segment', 'zone' or 'end_file'")
            if line.keyword == "segment":
                segment = self.segment(line)
                self._add_unique(rndf.segments, segment.id, segment, line, "segment", rndf.zones)
            elif line.keyword == "zone":
                zone = self.zone(line)
                self._add_unique(rndf.zones, zone.id, zone, line, "zone", rndf.segments)
            elif line.keyword == "end_file":
                cur.arity(line, 0)
                break
            else:
                raise cur.fail(line, f"expected 'segment', 'zone' or 'end_file', found '{line.keyword}'")
        trailing = cur.peek()
        if trailing is not None:
            raise cur.fail(trailing, f"unexpected '{trailing.keyword}' after 'end_file'")
        if len(rndf.segments) != num_segments:
            cur.problem(seg_line, f"num_segments says {num_segments}, the file defines {len(rndf.segments)}")
        if len(rndf.zones) != num_zones:
            cur.problem(zone_line, f"num_zones says {num_zones}, the file defines {len(rndf.zones)}")
        rndf.waypoints = _model_waypoints(rndf)
        self._check_references(rndf)
        rndf.problems = cur.problems
        return rndf

    def _add_unique(self, table: dict, key: int, value: object, line: Line, what: str,
                    other: dict) -> None:
        if key in table or key in other:
            self.cur.problem(line, f"duplicate {what} id {key} (segment and zone ids are unique)")
            return
        table[key] = value

    # --- segments and lanes -----------------------------------------------------------------
    def segment(self, head: Line) -> Segment:
        cur = self.cur
        cur.arity(head, 1)
        seg_id = cur.ident(head, head.tokens[1], 1, "segment id")[0]
        lanes_line = cur.expect("num_lanes", 1)
        num_lanes = cur.integer(lanes_line, lanes_line.tokens[1], "num_lanes")
        segment = Segment(id=seg_id, lanes={})
        if cur.peek_keyword() == "segment_name":
            line = cur.next("segment_name")
            cur.arity(line, 1)
            segment.name = cur.string(line, line.tokens[1], "segment_name")
        while True:
            line = cur.next("'lane' or 'end_segment'")
            if line.keyword == "end_segment":
                cur.arity(line, 0)
                break
            if line.keyword != "lane":
                raise cur.fail(line, f"expected 'lane' or 'end_segment', found '{line.keyword}'")
            lane = self.lane(line, seg_id)
            if lane.id[1] in segment.lanes:
                cur.problem(line, f"duplicate lane id {format_id(lane.id)}")
            else:
                segment.lanes[lane.id[1]] = lane
        if len(segment.lanes) != num_lanes:
            cur.problem(lanes_line, f"num_lanes says {num_lanes}, segment {seg_id} defines {len(segment.lanes)}")
        return segment

    def lane(self, head: Line, seg_id: int) -> Lane:
        cur = self.cur
        cur.arity(head, 1)
        lane_id = cur.ident(head, head.tokens[1], 2, "lane id")
        if lane_id[0] != seg_id:
            raise cur.fail(head, f"lane {format_id(lane_id)} is not in segment {seg_id}")
        wp_line = cur.expect("num_waypoints", 1)
        count = cur.integer(wp_line, wp_line.tokens[1], "num_waypoints")
        lane = Lane(id=(lane_id[0], lane_id[1]), waypoints=[])
        pending: list[_LaneRef] = []
        while True:
            line = cur.next("a lane field, a waypoint or 'end_lane'")
            key = line.keyword
            if key == "end_lane":
                cur.arity(line, 0)
                break
            if key == "lane_width":
                cur.arity(line, 1)
                lane.width_ft = cur.number(line, line.tokens[1], "lane_width", 0.0, 1000.0)
            elif key in ("left_boundary", "right_boundary"):
                cur.arity(line, 1)
                if line.tokens[1] not in BOUNDARY_TYPES:
                    raise cur.fail(line, f"{key} must be one of {', '.join(BOUNDARY_TYPES)}, found '{line.tokens[1]}'")
                setattr(lane, key, line.tokens[1])
            elif key == "checkpoint":
                cur.arity(line, 2)
                wid = self._wp_id(line, line.tokens[1], "checkpoint waypoint")
                pending.append((line, key, wid, cur.integer(line, line.tokens[2], "checkpoint id", 1)))
            elif key == "stop":
                cur.arity(line, 1)
                pending.append((line, key, self._wp_id(line, line.tokens[1], "stop waypoint"), None))
            elif key == "exit":
                cur.arity(line, 2)
                exit_id = self._wp_id(line, line.tokens[1], "exit waypoint")
                entry = self._wp_id(line, line.tokens[2], "entry waypoint", zero_ok=(1,))
                pending.append((line, key, exit_id, entry))
            elif "." in key:
                self._waypoint(line, lane.id, lane.waypoints, "waypoint")
            else:
                raise cur.fail(line, f"unknown lane field '{key}' in lane {format_id(lane.id)}, expected one of "
                                     f"{', '.join(_LANE_FIELDS)}, a waypoint or 'end_lane'")
        if len(lane.waypoints) != count:
            cur.problem(wp_line, f"num_waypoints says {count}, lane {format_id(lane.id)} lists {len(lane.waypoints)}")
        self._resolve_lane_refs(lane, pending)
        return lane

    def _resolve_lane_refs(self, lane: Lane, pending: list[_LaneRef]) -> None:
        """Attach the lane's checkpoints, stops and exits once its waypoints are known."""
        cur = self.cur
        own = {w.id for w in lane.waypoints}
        for line, key, wid, value in pending:
            if wid not in own:
                cur.problem(line, f"{key} waypoint {format_id(wid)} is not a waypoint of lane {format_id(lane.id)}")
                continue
            if key == "checkpoint":
                assert isinstance(value, int)
                if wid in lane.checkpoints:
                    cur.problem(line, f"waypoint {format_id(wid)} already is checkpoint {lane.checkpoints[wid]}")
                    continue
                lane.checkpoints[wid] = value
                self.checkpoint_lines[wid] = line.number
            elif key == "stop":
                lane.stops.add(wid)
            else:
                assert isinstance(value, tuple)
                lane.exits.append(Exit(wid, value, line.number))

    def _wp_id(self, line: Line, token: str, what: str, zero_ok: tuple[int, ...] = ()) -> WaypointId:
        ident = self.cur.ident(line, token, 3, what, zero_ok)
        return (ident[0], ident[1], ident[2])

    def _waypoint(self, line: Line, parent: LaneId, into: list[Waypoint], what: str) -> None:
        cur = self.cur
        cur.arity(line, 2)
        wid = self._wp_id(line, line.tokens[0], f"{what} id", zero_ok=(1,) if parent[1] == 0 else ())
        if (wid[0], wid[1]) != parent:
            raise cur.fail(line, f"{what} {format_id(wid)} does not belong to {format_id(parent)}")
        expected = len(into) + 1
        if wid[2] != expected:
            cur.problem(line, f"{what} {format_id(wid)} out of order, expected {format_id((*parent, expected))}")
        lat = cur.number(line, line.tokens[1], "latitude", -90.0, 90.0)
        lon = cur.number(line, line.tokens[2], "longitude", -180.0, 180.0)
        if wid in self.waypoints:
            cur.problem(line, f"duplicate waypoint id {format_id(wid)} (first on line {self.waypoints[wid][1]})")
            return
        wp = Waypoint(wid, lat, lon)
        self.waypoints[wid] = (wp, line.number)
        into.append(wp)

    # --- zones ------------------------------------------------------------------------------
    def zone(self, head: Line) -> Zone:
        cur = self.cur
        cur.arity(head, 1)
        zone_id = cur.ident(head, head.tokens[1], 1, "zone id")[0]
        spots_line = cur.expect("num_spots", 1)
        num_spots = cur.integer(spots_line, spots_line.tokens[1], "num_spots")
        name = None
        if cur.peek_keyword() == "zone_name":
            line = cur.next("zone_name")
            cur.arity(line, 1)
            name = cur.string(line, line.tokens[1], "zone_name")
        perimeter = self.perimeter(zone_id)
        zone = Zone(id=zone_id, perimeter=perimeter, spots={}, name=name)
        while True:
            line = cur.next("'spot' or 'end_zone'")
            if line.keyword == "end_zone":
                cur.arity(line, 0)
                break
            if line.keyword != "spot":
                raise cur.fail(line, f"expected 'spot' or 'end_zone', found '{line.keyword}'")
            spot, checkpoint_line = self.spot(line, zone_id)
            if spot.id[1] in zone.spots:  # dropped whole (its waypoints repeat the first one's ids)
                cur.problem(line, f"duplicate spot id {format_id(spot.id)}")
                continue
            if len(spot.waypoints) != 2:
                raise cur.fail(line, f"spot {format_id(spot.id)} must have 2 distinct waypoints, "
                                     f"found {len(spot.waypoints)}")
            self._spot_checkpoint(spot, checkpoint_line)
            zone.spots[spot.id[1]] = spot
        if len(zone.spots) != num_spots:
            cur.problem(spots_line, f"num_spots says {num_spots}, zone {zone_id} defines {len(zone.spots)}")
        return zone

    def perimeter(self, zone_id: int) -> Perimeter:
        cur = self.cur
        head = cur.expect("perimeter", 1)
        pid = cur.ident(head, head.tokens[1], 2, "perimeter id", zero_ok=(1,))
        if pid != (zone_id, 0):
            raise cur.fail(head, f"perimeter of zone {zone_id} must be {zone_id}.0, found '{head.tokens[1]}'")
        count_line = cur.expect("num_perimeterpoints", 1)
        count = cur.integer(count_line, count_line.tokens[1], "num_perimeterpoints")
        perimeter = Perimeter(points=[])
        pending: list[tuple[Line, WaypointId, WaypointId]] = []
        while True:
            line = cur.next("a perimeter point, 'exit' or 'end_perimeter'")
            if line.keyword == "end_perimeter":
                cur.arity(line, 0)
                break
            if line.keyword == "exit":
                cur.arity(line, 2)
                exit_id = self._wp_id(line, line.tokens[1], "exit perimeter point", zero_ok=(1,))
                pending.append((line, exit_id, self._wp_id(line, line.tokens[2], "entry waypoint", zero_ok=(1,))))
            elif "." in line.keyword:
                self._waypoint(line, (zone_id, 0), perimeter.points, "perimeter point")
            else:
                raise cur.fail(line, f"unknown perimeter field '{line.keyword}', expected a perimeter point "
                                     f"{zone_id}.0.P, 'exit' or 'end_perimeter'")
        if len(perimeter.points) != count:
            cur.problem(count_line, f"num_perimeterpoints says {count}, perimeter {zone_id}.0 "
                                    f"lists {len(perimeter.points)}")
        if len(perimeter.points) < 3:
            cur.problem(count_line, f"perimeter {zone_id}.0 needs at least 3 points, found {len(perimeter.points)}")
        own = {p.id for p in perimeter.points}
        for line, exit_id, entry in pending:
            if exit_id not in own:
                cur.problem(line, f"exit {format_id(exit_id)} is not a point of perimeter {zone_id}.0")
                continue
            perimeter.exits.append(Exit(exit_id, entry, line.number))
        return perimeter

    def spot(self, head: Line, zone_id: int) -> tuple[Spot, Line | None]:
        """A spot and the line of its checkpoint (resolved by :meth:`_spot_checkpoint`)."""
        cur = self.cur
        cur.arity(head, 1)
        sid = cur.ident(head, head.tokens[1], 2, "spot id")
        if sid[0] != zone_id or sid[1] == 0:
            raise cur.fail(head, f"spot {head.tokens[1]} is not a spot of zone {zone_id}")
        spot = Spot(id=(sid[0], sid[1]), waypoints=[])
        checkpoint_line: Line | None = None
        listed = 0
        while True:
            line = cur.next("a spot field, a waypoint or 'end_spot'")
            if line.keyword == "end_spot":
                cur.arity(line, 0)
                break
            if line.keyword == "spot_width":
                cur.arity(line, 1)
                spot.width_ft = cur.number(line, line.tokens[1], "spot_width", 0.0, 1000.0)
            elif line.keyword == "checkpoint":
                cur.arity(line, 2)
                wid = self._wp_id(line, line.tokens[1], "checkpoint waypoint")
                cid = cur.integer(line, line.tokens[2], "checkpoint id", 1)
                if spot.checkpoint is not None:
                    cur.problem(line, f"spot {format_id(spot.id)} already has checkpoint {spot.checkpoint[1]}")
                    continue
                spot.checkpoint = (wid, cid)
                checkpoint_line = line
            elif "." in line.keyword:
                listed += 1
                self._waypoint(line, spot.id, spot.waypoints, "spot waypoint")
            else:
                raise cur.fail(line, f"unknown spot field '{line.keyword}', expected 'spot_width', "
                                     f"'checkpoint', a waypoint {format_id(spot.id)}.P or 'end_spot'")
        if listed != 2:
            raise cur.fail(head, f"spot {format_id(spot.id)} must have exactly 2 waypoints, found {listed}")
        return spot, checkpoint_line

    def _spot_checkpoint(self, spot: Spot, checkpoint_line: Line | None) -> None:
        cur = self.cur
        if spot.checkpoint is not None and checkpoint_line is not None:
            if spot.checkpoint[0] not in {w.id for w in spot.waypoints}:
                cur.problem(checkpoint_line, f"checkpoint {format_id(spot.checkpoint[0])} is not a waypoint "
                                             f"of spot {format_id(spot.id)}")
                spot.checkpoint = None
            else:
                self.checkpoint_lines[spot.checkpoint[0]] = checkpoint_line.number

    # --- cross references -------------------------------------------------------------------
    def _check_references(self, rndf: Rndf) -> None:
        # Entries resolve against the kept model only: waypoints of a dropped duplicate are gone.
        for seg in rndf.segments.values():
            for lane in seg.lanes.values():
                lane.exits = [e for e in lane.exits if self._exit_ok(e, rndf)]
                for wid, cid in lane.checkpoints.items():
                    self._add_checkpoint(rndf, cid, wid, self.checkpoint_lines[wid])
        for zone in rndf.zones.values():
            zone.perimeter.exits = [e for e in zone.perimeter.exits if self._exit_ok(e, rndf)]
            for spot in zone.spots.values():
                if spot.checkpoint is not None:
                    wid, cid = spot.checkpoint
                    self._add_checkpoint(rndf, cid, wid, self.checkpoint_lines[wid])

    def _exit_ok(self, exit_: Exit, rndf: Rndf) -> bool:
        if exit_.entry_id not in rndf.waypoints:
            self.cur.problem(exit_.line, f"dangling exit: entry {format_id(exit_.entry_id)} of exit "
                                         f"{format_id(exit_.exit_id)} is not defined")
            return False
        return True

    def _add_checkpoint(self, rndf: Rndf, cid: int, wid: WaypointId, line: int) -> None:
        if cid in rndf.checkpoints:
            self.cur.problem(line, f"duplicate checkpoint id {cid} (also at {format_id(rndf.checkpoints[cid])})")
            return
        rndf.checkpoints[cid] = wid


def _model_waypoints(rndf: Rndf) -> dict[WaypointId, Waypoint]:
    """Every waypoint of the kept segments, lanes, perimeters and spots, by id."""
    out: dict[WaypointId, Waypoint] = {}
    for seg in rndf.segments.values():
        for lane in seg.lanes.values():
            out.update((w.id, w) for w in lane.waypoints)
    for zone in rndf.zones.values():
        out.update((p.id, p) for p in zone.perimeter.points)
        for spot in zone.spots.values():
            out.update((w.id, w) for w in spot.waypoints)
    return out
