"""Line numbers of keys in TOML text, which :mod:`tomllib` does not report.

:class:`TomlPositions` scans TOML text that :func:`tomllib.loads` has already accepted and
records, for every key path, the 1-based line where it is defined. A key path is a tuple of
table keys (``str``) and array indices (``int``, 0-based), the same path that reaches the value
in the parsed document::

    [fleet]                      ("fleet",)                  line 1
    count = 4                    ("fleet", "count")          line 2
    soc.low = 20                 ("fleet", "soc", "low")     line 3
    [[tasks.flow]]               ("tasks", "flow", 0)        line 4
    cells = [[1, 2],             ("tasks", "flow", 0, "cells", 0)
             [3, 4]]             ("tasks", "flow", 0, "cells", 1)   line 6

Tables, dotted keys, arrays of tables (nested too), inline tables, multi-line arrays and every
string form are handled. The scanner never raises: on text it does not understand it records
less, and :meth:`TomlPositions.line` falls back to the nearest enclosing key it knows.

:func:`dotted` renders a key path for messages (``tasks.flow[2].rate_per_h``) and
:func:`parse_dotted` reads one back (for ``--param KEY=VALUE``).
"""

from __future__ import annotations

import json
import re
from typing import Sequence

__all__ = ["KeyPath", "TomlPositions", "dotted", "parse_dotted"]

KeyPath = tuple  # tuple[str | int, ...]

_BARE = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")
_BARE_RE = re.compile(r"[A-Za-z0-9_-]+\Z")
_DATE_RE = re.compile(r"\d{4}-\d{2}-\d{2}\Z")
_SCALAR_END = frozenset(" \t\r\n,]}#")
_ESCAPES = {"b": "\b", "t": "\t", "n": "\n", "f": "\f", "r": "\r", '"': '"', "\\": "\\",
            "e": "\x1b"}


def dotted(path: Sequence[str | int]) -> str:
    """``("tasks", "flow", 2, "from")`` -> ``tasks.flow[2].from``; odd names are quoted."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            name = part if _BARE_RE.match(part) else json.dumps(part, ensure_ascii=False)
            out += f".{name}" if out else name
    return out


_PART_RE = re.compile(r'([A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*")((?:\[\d+\])*)')


def parse_dotted(text: str) -> KeyPath | None:
    """Inverse of :func:`dotted`: ``"tasks.flow[0].rate_per_h"`` -> a key path, or None."""
    parts: list[str | int] = []
    pos = 0
    text = text.strip()
    while True:
        m = _PART_RE.match(text, pos)
        if m is None:
            return None
        name = m.group(1)
        if name.startswith('"'):
            try:
                name = json.loads(name)
            except ValueError:
                return None
        parts.append(name)
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
        pos = m.end()
        if pos == len(text):
            return tuple(parts)
        if text[pos] != ".":
            return None
        pos += 1


class TomlPositions:
    """Where each key of a TOML document is defined (see the module docstring)."""

    def __init__(self, text: str) -> None:
        self._lines: dict[KeyPath, int] = {}
        scanner = _Scanner(text, self._lines)
        try:
            scanner.document()
        except RecursionError:  # absurdly nested arrays: keep what was found so far
            pass

    def line(self, path: Sequence[str | int]) -> int | None:
        """Line of ``path``, else of its nearest recorded ancestor, else None."""
        path = tuple(path)
        for k in range(len(path), 0, -1):
            found = self._lines.get(path[:k])
            if found is not None:
                return found
        return None

    def exact(self, path: Sequence[str | int]) -> int | None:
        """Line of ``path`` itself, or None when it is not in the text."""
        return self._lines.get(tuple(path))

    def __len__(self) -> int:
        return len(self._lines)


class _Scanner:
    """A forgiving single-pass reader of TOML syntax that records key lines."""

    def __init__(self, text: str, out: dict[KeyPath, int]) -> None:
        self.s = text
        self.n = len(text)
        self.i = 0
        self.line = 1
        self.out = out
        self.aot: dict[KeyPath, int] = {}  # array-of-tables path -> number of elements

    # -- characters -------------------------------------------------------------------
    def peek(self, k: int = 0) -> str:
        j = self.i + k
        return self.s[j] if j < self.n else ""

    def advance(self, k: int = 1) -> None:
        end = min(self.i + k, self.n)
        self.line += self.s.count("\n", self.i, end)
        self.i = end

    def skip_space(self) -> None:
        while self.peek() in (" ", "\t"):
            self.i += 1

    def skip_comment(self) -> None:
        if self.peek() == "#":
            end = self.s.find("\n", self.i)
            self.i = self.n if end < 0 else end

    def skip_blank(self) -> None:
        """Spaces, comments and newlines (inside arrays, and between statements)."""
        while True:
            c = self.peek()
            if c in (" ", "\t", "\r"):
                self.i += 1
            elif c == "\n":
                self.advance()
            elif c == "#":
                self.skip_comment()
            else:
                return

    def skip_line(self) -> None:
        end = self.s.find("\n", self.i)
        self.advance((self.n if end < 0 else end) - self.i)

    def record(self, path: KeyPath, line: int) -> None:
        for k in range(1, len(path) + 1):
            self.out.setdefault(path[:k], line)

    # -- statements -------------------------------------------------------------------
    def document(self) -> None:
        table: KeyPath = ()
        while True:
            self.skip_blank()
            c = self.peek()
            if not c:
                return
            start = self.i
            if c == "[":
                table = self.header()
            else:
                self.keyval(table)
            self.skip_space()
            self.skip_comment()
            if self.peek() not in ("\n", ""):
                self.skip_line()  # something we did not understand: resynchronise
            if self.i == start:
                self.advance()

    def header(self) -> KeyPath:
        line = self.line
        many = self.peek(1) == "["
        self.advance(2 if many else 1)
        self.skip_space()
        keys = self.key()
        self.skip_space()
        self.advance(2 if many else 1)  # "]]" or "]"
        path: KeyPath = ()
        for k, name in enumerate(keys):
            path += (name,)
            last = k == len(keys) - 1
            if last and many:
                count = self.aot.get(path, 0)
                self.aot[path] = count + 1
                self.out.setdefault(path, line)
                path += (count,)
            elif path in self.aot:
                path += (self.aot[path] - 1,)
        self.record(path, line)
        return path

    def keyval(self, table: KeyPath) -> None:
        line = self.line
        keys = self.key()
        if not keys:
            return
        path = table + tuple(keys)
        self.record(path, line)
        self.skip_space()
        if self.peek() != "=":
            return
        self.advance()
        self.skip_space()
        self.value(path)

    def key(self) -> list[str]:
        parts: list[str] = []
        while True:
            self.skip_space()
            c = self.peek()
            if c == '"':
                parts.append(self.basic_string())
            elif c == "'":
                parts.append(self.literal_string())
            elif c in _BARE:
                j = self.i
                while self.peek() in _BARE and self.peek():
                    self.i += 1
                parts.append(self.s[j:self.i])
            else:
                return parts
            self.skip_space()
            if self.peek() != ".":
                return parts
            self.i += 1

    # -- values -----------------------------------------------------------------------
    def value(self, path: KeyPath) -> None:
        c = self.peek()
        if c == '"':
            if self.s.startswith('"""', self.i):
                self.multiline('"""')
            else:
                self.basic_string()
        elif c == "'":
            if self.s.startswith("'''", self.i):
                self.multiline("'''")
            else:
                self.literal_string()
        elif c == "[":
            self.array(path)
        elif c == "{":
            self.inline_table(path)
        else:
            self.scalar()

    def scalar(self) -> None:
        j = self.i
        while self.peek() and self.peek() not in _SCALAR_END:
            self.i += 1
        # a local date-time may use a space between date and time
        if _DATE_RE.match(self.s[j:self.i]) and self.peek() == " " and self.peek(1).isdigit():
            self.i += 1
            while self.peek() and self.peek() not in _SCALAR_END:
                self.i += 1
        if self.i == j and self.peek():
            self.advance()

    def array(self, path: KeyPath) -> None:
        self.advance()  # "["
        index = 0
        while True:
            self.skip_blank()
            c = self.peek()
            if c in ("]", ""):
                self.advance()
                return
            if c == ",":
                self.advance()
                continue
            start = self.i
            self.record(path + (index,), self.line)
            self.value(path + (index,))
            index += 1
            if self.i == start:
                self.advance()

    def inline_table(self, path: KeyPath) -> None:
        self.advance()  # "{"
        while True:
            self.skip_blank()
            c = self.peek()
            if c in ("}", ""):
                self.advance()
                return
            if c == ",":
                self.advance()
                continue
            start = self.i
            line = self.line
            keys = self.key()
            if keys:
                self.record(path + tuple(keys), line)
                self.skip_space()
                if self.peek() == "=":
                    self.advance()
                    self.skip_space()
                    self.value(path + tuple(keys))
            if self.i == start:
                self.advance()

    # -- strings ----------------------------------------------------------------------
    def basic_string(self) -> str:
        self.i += 1  # opening quote
        out: list[str] = []
        while True:
            c = self.peek()
            if c in ("", "\n"):
                return "".join(out)
            self.i += 1
            if c == '"':
                return "".join(out)
            if c == "\\":
                e = self.peek()
                self.i += 1
                if e in ("u", "U"):
                    digits = self.s[self.i:self.i + (4 if e == "u" else 8)]
                    self.i += len(digits)
                    try:
                        out.append(chr(int(digits, 16)))
                    except ValueError:
                        pass
                else:
                    out.append(_ESCAPES.get(e, e))
            else:
                out.append(c)

    def literal_string(self) -> str:
        self.i += 1
        j = self.i
        while self.peek() not in ("'", "\n", ""):
            self.i += 1
        text = self.s[j:self.i]
        if self.peek() == "'":
            self.i += 1
        return text

    def multiline(self, quote: str) -> None:
        self.advance(3)
        while True:
            c = self.peek()
            if not c:
                return
            if c == "\\" and quote == '"""':
                self.advance(2)
            elif self.s.startswith(quote, self.i):
                run = 0
                while self.peek() == quote[0] and run < 5:
                    self.advance()
                    run += 1
                return
            else:
                self.advance()
