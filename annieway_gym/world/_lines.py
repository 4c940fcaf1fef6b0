"""Tokenised lines of a DARPA RNDF/MDF text, shared by both readers.

Real files use tabs or spaces, CRLF, trailing tabs and ``/* ... */`` comments anywhere (even
across lines), so a line is whatever remains after comments are blanked, split on any whitespace.
Comments are blanked character by character so every token keeps its line number.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

_COMMENT = re.compile(r"/\*.*?\*/", re.DOTALL)
_UNCLOSED = re.compile(r"/\*.*\Z", re.DOTALL)
_MAX_STRING = 128


@dataclass(frozen=True, slots=True)
class Line:
    """One non-empty line: its 1-based number and its whitespace-separated tokens."""

    number: int
    tokens: tuple[str, ...]

    @property
    def keyword(self) -> str:
        return self.tokens[0]


def _blank(match: re.Match[str]) -> str:
    return "".join("\n" if c == "\n" else " " for c in match.group(0))


def tokenise(text: str) -> list[Line]:
    """Split a file's text into non-empty token lines, comments removed."""
    text = _COMMENT.sub(_blank, text)
    text = _UNCLOSED.sub(_blank, text)  # an unclosed comment runs to the end of the file
    lines = []
    for number, raw in enumerate(text.splitlines(), start=1):
        tokens = tuple(raw.split())
        if tokens:
            lines.append(Line(number, tokens))
    return lines


def read_text(path: Path, error: Callable[[str], Exception]) -> str:
    """Read a file as text; a missing or unreadable file is the format's own error, not an OSError."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"cannot read file: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


class LineCursor:
    """A forward-only cursor over token lines with the format's error type and strictness.

    ``fail`` always raises; ``problem`` raises in strict mode and warns in lenient mode (for
    inconsistencies the reader can safely continue past: header counts, dangling references).
    """

    def __init__(self, lines: list[Line], source: str, error_type: type[FormatError],
                 warning_type: type[Warning], strict: bool) -> None:
        self._lines = lines
        self._index = 0
        self.source = source
        self.error_type = error_type
        self.warning_type = warning_type
        self.strict = strict
        self.problems: list[str] = []

    # --- navigation -------------------------------------------------------------------------
    def peek(self) -> Line | None:
        return self._lines[self._index] if self._index < len(self._lines) else None

    def peek_keyword(self) -> str | None:
        line = self.peek()
        return None if line is None else line.keyword

    def next(self, what: str) -> Line:
        line = self.peek()
        if line is None:
            last = self._lines[-1].number if self._lines else 0
            raise self.error_type(self.source, last, f"unexpected end of file, expected {what}")
        self._index += 1
        return line

    @property
    def last_line_number(self) -> int:
        return self._lines[-1].number if self._lines else 0

    # --- errors -----------------------------------------------------------------------------
    def fail(self, line: Line | int, message: str) -> FormatError:
        number = line if isinstance(line, int) else line.number
        return self.error_type(self.source, number, message)

    def problem(self, line: Line | int, message: str) -> None:
        err = self.fail(line, message)
        if self.strict:
            raise err
        self.problems.append(str(err))
        warnings.warn(str(err), self.warning_type, stacklevel=4)

    # --- typed token readers ----------------------------------------------------------------
    def expect(self, keyword: str, nargs: int) -> Line:
        """Next line must be ``keyword`` followed by exactly ``nargs`` tokens."""
        line = self.next(f"'{keyword}'")
        if line.keyword != keyword:
            raise self.fail(line, f"expected '{keyword}', found '{line.keyword}'")
        self.arity(line, nargs)
        return line

    def arity(self, line: Line, nargs: int) -> None:
        if len(line.tokens) - 1 != nargs:
            raise self.fail(line, f"'{line.keyword}' takes {nargs} value(s), found {len(line.tokens) - 1}")

    def integer(self, line: Line, token: str, what: str, minimum: int = 0) -> int:
        try:
            value = int(token)
        except ValueError:
            raise self.fail(line, f"{what} must be a whole number, found '{token}'") from None
        if value < minimum:
            raise self.fail(line, f"{what} must be >= {minimum}, found {value}")
        return value

    def number(self, line: Line, token: str, what: str, low: float, high: float) -> float:
        try:
            value = float(token)
        except ValueError:
            raise self.fail(line, f"{what} must be a number, found '{token}'") from None
        if not low <= value <= high:  # also rejects NaN
            raise self.fail(line, f"{what} must be within [{low}, {high}], found '{token}'")
        return value

    def ident(self, line: Line, token: str, parts: int, what: str) -> tuple[int, ...]:
        """Parse an id of the form M, M.N or M.N.P with ``parts`` positive integers."""
        pieces = token.split(".")
        if len(pieces) != parts or not all(p.isdigit() for p in pieces):
            form = ".".join("MNP"[:parts])
            raise self.fail(line, f"{what} must have the form {form}, found '{token}'")
        return tuple(int(p) for p in pieces)

    def header_text(self, line: Line) -> str:
        """The value of a free-text header field (name, date): the rest of the line, may be empty.

        Team-generated files leave names empty and write dates with spaces, so any token count
        is accepted here.
        """
        return self.string(line, " ".join(line.tokens[1:]), line.keyword)

    def string(self, line: Line, token: str, what: str) -> str:
        if len(token) > _MAX_STRING:
            self.problem(line, f"{what} longer than {_MAX_STRING} characters")
        return token


class FormatError(ValueError):
    """Base of the readers' errors: names the file, the line and what was expected."""

    def __init__(self, source: str, line: int, message: str) -> None:
        self.source = source
        self.line = line
        self.message = message
        super().__init__(f"{source}:{line}: {message}")
