"""Tokenised lines of a DARPA RNDF/MDF text, shared by both readers.

Real files use tabs or spaces, CRLF, trailing tabs and ``/* ... */`` comments anywhere (even
across lines), so a line is whatever remains after comments are blanked, split on any whitespace.
Comments are blanked keeping their line breaks so every token keeps its line number. Only
``\n`` (or ``\r\n``, or a lone ``\r`` in a file with no ``\n`` at all) ends a line; other
characters that Python counts as line breaks (form feed, NEL, ...) are plain whitespace, so
line numbers are the ones an editor shows.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

_MAX_STRING = 128
_ID_PART = re.compile(r"[0-9]{1,9}")  # ASCII digits only: str.isdigit() also accepts '²'
_INTEGER = re.compile(r"[+-]?[0-9]{1,18}")
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]{1,6})?")


@dataclass(frozen=True, slots=True)
class Line:
    """One non-empty line: its 1-based number and its whitespace-separated tokens."""

    number: int
    tokens: tuple[str, ...]

    @property
    def keyword(self) -> str:
        return self.tokens[0]


def _normalise_breaks(text: str) -> str:
    text = text.replace("\r\n", "\n")
    return text if "\n" in text else text.replace("\r", "\n")


def _strip_comments(text: str) -> str:
    """Blank every ``/* ... */`` (an unclosed one runs to the end), keeping its line breaks.

    A linear scan: comments do not nest and ``/*/`` does not close a comment, as in C.
    """
    out: list[str] = []
    pos = 0
    while (start := text.find("/*", pos)) >= 0:
        end = text.find("*/", start + 2)
        stop = len(text) if end < 0 else end + 2
        out.append(text[pos:start])
        out.append(" " + "\n " * text.count("\n", start, stop))
        pos = stop
    out.append(text[pos:])
    return "".join(out)


def tokenise(text: str) -> list[Line]:
    """Split a file's text into non-empty token lines, comments removed."""
    text = text.removeprefix("\ufeff")  # a byte order mark is no token
    lines = []
    for number, raw in enumerate(_strip_comments(_normalise_breaks(text)).split("\n"), start=1):
        tokens = tuple(raw.split())
        if tokens:
            lines.append(Line(number, tokens))
    return lines


def count_lines(text: str) -> int:
    """The number of the file's last line as an editor shows it (1 for an empty file)."""
    text = _normalise_breaks(text)
    return max(1, text.count("\n") + (0 if text.endswith("\n") else 1))


def read_text(path: Path, error: Callable[[str], Exception]) -> str:
    """Read a file as text; a missing or unreadable file is the format's own error, not an OSError."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"cannot read file: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8-sig")  # a byte order mark is no token
    except UnicodeDecodeError:
        return data.decode("latin-1")


class LineCursor:
    """A forward-only cursor over token lines with the format's error type and strictness.

    ``fail`` always raises; ``problem`` raises in strict mode and warns in lenient mode (for
    inconsistencies the reader can safely continue past: header counts, dangling references).
    """

    def __init__(self, lines: list[Line], source: str, error_type: type[FormatError],
                 warning_type: type[Warning], strict: bool, end_line: int = 0) -> None:
        self._lines = lines
        self._end_line = end_line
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
            raise self.error_type(self.source, self.last_line_number, f"unexpected end of file, expected {what}")
        self._index += 1
        return line

    @property
    def last_line_number(self) -> int:
        """The file's last line (``end_line``), at least the last line with a token."""
        return max(self._end_line, self._lines[-1].number if self._lines else 0)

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
        if not _INTEGER.fullmatch(token):
            raise self.fail(line, f"{what} must be a whole number, found '{token}'")
        value = int(token)
        if value < minimum:
            raise self.fail(line, f"{what} must be >= {minimum}, found {value}")
        return value

    def number(self, line: Line, token: str, what: str, low: float, high: float) -> float:
        if not _DECIMAL.fullmatch(token):  # float() would also take 'nan', 'inf', '1_0', '١'
            raise self.fail(line, f"{what} must be a number, found '{token}'")
        value = float(token)
        if not low <= value <= high:
            raise self.fail(line, f"{what} must be within [{low}, {high}], found '{token}'")
        return value

    def ident(self, line: Line, token: str, parts: int, what: str,
              zero_ok: tuple[int, ...] = ()) -> tuple[int, ...]:
        """Parse an id of the form M, M.N or M.N.P with ``parts`` positive whole numbers.

        ``zero_ok`` lists the positions that may be 0 (the 0 of a perimeter ``x.0`` / ``x.0.p``).
        """
        pieces = token.split(".")
        form = ".".join("MNP"[:parts])
        if len(pieces) != parts or not all(_ID_PART.fullmatch(p) for p in pieces):
            raise self.fail(line, f"{what} must have the form {form}, found '{token}'")
        values = tuple(int(p) for p in pieces)
        if any(v == 0 and i not in zero_ok for i, v in enumerate(values)):
            raise self.fail(line, f"{what} must have the form {form} of positive numbers, found '{token}'")
        return values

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

    def __reduce__(self) -> tuple[type[FormatError], tuple[str, int, str]]:
        # rebuilt from its three fields, so it survives pickling (worker processes, multiprocessing)
        return (type(self), (self.source, self.line, self.message))
