"""Where a value came from: the TOML file being validated, its key positions, and file reading."""

from __future__ import annotations

import os
import re
import stat
import tomllib

from agv_des.config.tomlpos import KeyPath, TomlPositions, dotted
from agv_des.errors import ScenarioError

__all__ = ["MAX_FILE_BYTES"]

#: Largest scenario, map, sites or schedule file read (bytes): a 2000 x 2000 map is 4 MB.
MAX_FILE_BYTES = 64 * 2**20

# sources: where a value came from, for messages
# ----------------------------------------------------------------------------------------
class _Source:
    """A TOML file being validated: its display path, key positions and overridden keys."""

    def __init__(self, path: str, positions: TomlPositions,
                 overridden: frozenset = frozenset()) -> None:
        self.path = path
        self.positions = positions
        self.overridden = overridden

    def error(self, key: KeyPath, message: str) -> ScenarioError:
        if any(key[:len(p)] == p for p in self.overridden):
            return ScenarioError(self.path, f"{message} (from an override)",
                                 key=dotted(key) or None)
        return ScenarioError(self.path, message, key=dotted(key) or None,
                             line=self.positions.line(key))

    def where(self, key: KeyPath) -> str:
        line = self.positions.line(key)
        return f"{self.path}:{line}" if line is not None else self.path


def _parse_toml(text: str, path: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)\s*$", msg)
        line = None
        if m:
            line = int(m.group(1))
            msg = msg[:m.start()] + f" (column {m.group(2)})"
        elif msg.endswith("(at end of document)"):
            line = max(1, text.count("\n") + (0 if text.endswith("\n") else 1))
            msg = msg[:-len("(at end of document)")].rstrip() + " (at end of file)"
        msg = msg[:1].lower() + msg[1:]
        raise ScenarioError(path, f"invalid TOML: {msg}", line=line) from None
    except RecursionError:
        raise ScenarioError(path, "invalid TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise ScenarioError(path, f"invalid TOML: {exc}") from None


def _join(base_dir: str, rel: str) -> str:
    return os.path.normpath(os.path.join(base_dir, rel)) if base_dir else os.path.normpath(rel)


class _FileProblem(Exception):
    """A referenced file cannot be read; ``short`` says why without naming it."""

    def __init__(self, path: str, short: str) -> None:
        self.short = short
        super().__init__(f"{short}: {path}" if short == "file not found" else f"{path}: {short}")


def _read_text(files: dict, path: str) -> str:
    """The text of a regular file of at most :data:`MAX_FILE_BYTES` (a FIFO or a device such
    as ``/dev/zero`` would block or never end: refused before it is opened)."""
    if path in files:
        return files[path]
    try:
        info = os.stat(path)
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError(path)
        if not stat.S_ISREG(info.st_mode):
            raise _FileProblem(path, "expected a regular file, got a pipe, socket or device")
        if info.st_size > MAX_FILE_BYTES:
            raise _FileProblem(path, f"expected a file of at most {MAX_FILE_BYTES // 2**20} MiB, "
                                     f"got {info.st_size / 2**20:.0f} MiB")
        with open(path, encoding="utf-8-sig") as fh:
            text = fh.read(MAX_FILE_BYTES + 1)
        if len(text) > MAX_FILE_BYTES:
            raise _FileProblem(path, f"expected a file of at most {MAX_FILE_BYTES // 2**20} MiB")
    except FileNotFoundError:
        raise _FileProblem(path, "file not found") from None
    except IsADirectoryError:
        raise _FileProblem(path, "expected a file, got a directory") from None
    except UnicodeDecodeError:
        raise _FileProblem(path, "not UTF-8 text") from None
    except _FileProblem:
        raise
    except (OSError, ValueError) as exc:
        raise _FileProblem(path, f"cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    files[path] = text
    return text


# ----------------------------------------------------------------------------------------
