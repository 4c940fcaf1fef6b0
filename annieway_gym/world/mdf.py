"""Reader for the DARPA Mission Data File (MDF): checkpoints in order and speed limits in mph.

A speed of 0 mph means "undefined". :func:`check_mission` resolves an MDF against its RNDF:
unknown checkpoint ids and speed limits for segments or zones the RNDF lacks are errors (strict)
or warnings (lenient, the offending entry is dropped; an unknown checkpoint is never dropped
silently from a mission, so it is an error in both modes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from annieway_gym.types import Mission, SpeedLimit
from annieway_gym.world._lines import FormatError, LineCursor, count_lines, read_text, tokenise
from annieway_gym.world.rndf import Rndf

MPH_TO_MPS = 0.44704


class MdfError(FormatError):
    """An MDF that cannot be read or does not fit its RNDF: ``file:line: what was expected``."""


class MdfWarning(UserWarning):
    """An MDF inconsistency that lenient mode skipped."""


@dataclass(frozen=True, slots=True)
class MdfSpeedLimit:
    """Speed limit for one segment or zone id, in mph as written (0 = undefined)."""

    area_id: int
    min_mph: float
    max_mph: float
    line: int = 0

    def to_mps(self) -> SpeedLimit:
        return SpeedLimit(min_mps=self.min_mph * MPH_TO_MPS if self.min_mph > 0 else None,
                          max_mps=self.max_mph * MPH_TO_MPS if self.max_mph > 0 else None)


@dataclass(slots=True)
class Mdf:
    name: str
    rndf_name: str
    source: str
    checkpoints: list[int]
    speed_limits: dict[int, MdfSpeedLimit]
    format_version: str | None = None
    creation_date: str | None = None
    checkpoint_lines: list[int] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    def to_mission(self) -> Mission:
        return Mission(checkpoints=tuple(self.checkpoints),
                       speed_limits={k: v.to_mps() for k, v in self.speed_limits.items()},
                       name=self.name)


def read_mdf(path: str | Path, rndf: Rndf | None = None, strict: bool = True) -> Mdf:
    """Read an MDF file; with ``rndf`` also check its ids against the network."""
    path = Path(path)
    text = read_text(path, lambda msg: MdfError(str(path), 0, msg))
    return parse_mdf(text, source=str(path), rndf=rndf, strict=strict)


def parse_mdf(text: str, source: str = "<mdf>", rndf: Rndf | None = None, strict: bool = True) -> Mdf:
    """Parse MDF text (see :func:`read_mdf`)."""
    cur = LineCursor(tokenise(text), source, MdfError, MdfWarning, strict, end_line=count_lines(text))
    name_line = cur.next("'MDF_name'")
    if name_line.keyword != "MDF_name":
        raise cur.fail(name_line, f"expected 'MDF_name', found '{name_line.keyword}'")
    mdf = Mdf(name=cur.header_text(name_line), rndf_name="", source=source, checkpoints=[], speed_limits={})
    rndf_line = cur.next("'RNDF'")
    # 'RNDF_name' is what some team-generated MDFs (NQE e-stop, practice area) write instead.
    if rndf_line.keyword not in ("RNDF", "RNDF_name"):
        raise cur.fail(rndf_line, f"expected 'RNDF', found '{rndf_line.keyword}'")
    mdf.rndf_name = cur.header_text(rndf_line)
    while cur.peek_keyword() in ("format_version", "creation_date"):
        line = cur.next("header")
        setattr(mdf, line.keyword, cur.header_text(line))
    cur.expect("checkpoints", 0)
    count_line = cur.expect("num_checkpoints", 1)
    count = cur.integer(count_line, count_line.tokens[1], "num_checkpoints")
    while True:
        line = cur.next("a checkpoint id or 'end_checkpoints'")
        if line.keyword == "end_checkpoints":
            cur.arity(line, 0)
            break
        if len(line.tokens) != 1:
            raise cur.fail(line, f"a checkpoint line holds one checkpoint id, found {len(line.tokens)} values")
        mdf.checkpoints.append(cur.integer(line, line.keyword, "checkpoint id", 1))
        mdf.checkpoint_lines.append(line.number)
    if len(mdf.checkpoints) != count:
        cur.problem(count_line, f"num_checkpoints says {count}, the file lists {len(mdf.checkpoints)}")
    _speed_limits(cur, mdf)
    end = cur.expect("end_file", 0)
    trailing = cur.peek()
    if trailing is not None:
        raise cur.fail(trailing, f"unexpected '{trailing.keyword}' after 'end_file' (line {end.number})")
    mdf.problems = cur.problems
    if rndf is not None:
        check_mission(mdf, rndf, strict=strict)
    return mdf


def _speed_limits(cur: LineCursor, mdf: Mdf) -> None:
    """The ``speed_limits`` section: ``id min_mph max_mph`` lines (first of duplicates wins)."""
    cur.expect("speed_limits", 0)
    limits_line = cur.expect("num_speed_limits", 1)
    num_limits = cur.integer(limits_line, limits_line.tokens[1], "num_speed_limits")
    read_limits = 0
    while True:
        line = cur.next("a speed limit 'id min max' or 'end_speed_limits'")
        if line.keyword == "end_speed_limits":
            cur.arity(line, 0)
            break
        if len(line.tokens) != 3:
            raise cur.fail(line, f"a speed limit is 'id min_mph max_mph', found {len(line.tokens)} value(s)")
        area = cur.integer(line, line.tokens[0], "speed limit segment/zone id", 1)
        lo = cur.number(line, line.tokens[1], "minimum speed (mph)", 0.0, 200.0)
        hi = cur.number(line, line.tokens[2], "maximum speed (mph)", 0.0, 200.0)
        read_limits += 1
        if hi > 0 and lo > hi:
            cur.problem(line, f"minimum speed {lo} mph exceeds maximum {hi} mph for id {area}")
        if area in mdf.speed_limits:
            cur.problem(line, f"duplicate speed limit for id {area} (first on line {mdf.speed_limits[area].line})")
            continue
        mdf.speed_limits[area] = MdfSpeedLimit(area, lo, hi, line.number)
    if read_limits != num_limits:
        cur.problem(limits_line, f"num_speed_limits says {num_limits}, the file lists {read_limits}")


def check_mission(mdf: Mdf, rndf: Rndf, strict: bool = True) -> None:
    """Check an MDF's ids against its RNDF (see the module docstring)."""
    cur = LineCursor([], mdf.source, MdfError, MdfWarning, strict)
    # An Mdf built in code may carry no line numbers: those checkpoints are reported at line 0.
    lines = mdf.checkpoint_lines + [0] * (len(mdf.checkpoints) - len(mdf.checkpoint_lines))
    for cid, line in zip(mdf.checkpoints, lines, strict=False):
        if cid not in rndf.checkpoints:
            raise MdfError(mdf.source, line, f"checkpoint {cid} is not defined in RNDF {rndf.source}")
    known = set(rndf.segments) | set(rndf.zones)
    for area in list(mdf.speed_limits):
        if area not in known:
            cur.problem(mdf.speed_limits[area].line,
                        f"speed limit for id {area}, which is no segment or zone of RNDF {rndf.source}")
            del mdf.speed_limits[area]
    mdf.problems += cur.problems
