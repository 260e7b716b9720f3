"""Overrides: ``KEY=VALUE`` pairs (``--param``, :meth:`Scenario.with_overrides`) applied to
the parsed TOML document before validation."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from collections.abc import Iterable, Mapping
from typing import Any

from agv_des.config.checks import _show
from agv_des.config.scenario import _State
from agv_des.config.source import _Source
from agv_des.config.tomlpos import KeyPath, dotted, parse_dotted
from agv_des.errors import ScenarioError, UsageError

__all__ = ["parse_param"]

def parse_param(text: str) -> tuple[str, str]:
    """``"fleet.speed_mps=1.2"`` -> ``("fleet.speed_mps", "1.2")`` (for ``--param``)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise UsageError(f"--param: expected KEY=VALUE (e.g. fleet.speed_mps=1.2), got {text!r}")
    return key.strip(), value.strip()


def _param_items(params: Mapping[str, object] | Iterable[str] | None) -> list[tuple[str, object]]:
    if params is None:
        return []
    if isinstance(params, Mapping):
        return list(params.items())
    if isinstance(params, str):
        return [parse_param(params)]
    return [parse_param(p) for p in params]


def _param_value(value: object) -> object:
    if not isinstance(value, str):
        return value
    if "\n" in value or "\r" in value:
        return value
    try:
        doc = tomllib.loads(f"v = {value}")
    except (ValueError, RecursionError):
        return value
    return doc["v"] if list(doc) == ["v"] else value


def _with_items(state: _State, path: str, items: list[tuple[str, object]]) -> _State:
    raw = copy.deepcopy(state.raw)
    overridden = set(state.overridden)
    src = _Source(path, state.positions, frozenset())
    for key, value in items:
        keypath = parse_dotted(key) if isinstance(key, str) else None
        if not keypath:
            raise ScenarioError(path, "expected a dotted key like fleet.speed_mps or "
                                      "tasks.flow[0].rate_per_h (from an override)",
                                key=str(key) or "''")
        _set_path(raw, keypath, _param_value(value), src)
        overridden.add(keypath)
    return dataclasses.replace(state, raw=raw, overridden=frozenset(overridden))


def _set_path(raw: dict, keypath: KeyPath, value: object, src: _Source) -> None:
    def fail(k: int, message: str) -> ScenarioError:
        return ScenarioError(src.path, f"{message} (from an override)", key=dotted(keypath[:k]))

    node: Any = raw
    for k, part in enumerate(keypath):
        last = k == len(keypath) - 1
        if isinstance(part, int):
            if not isinstance(node, list):
                raise fail(k, "expected an array here, got a table or a value")
            if not 0 <= part < len(node):
                raise fail(k + 1, f"expected an index below {len(node)} "
                                  f"({dotted(keypath[:k])} has {len(node)} elements), got {part}")
        elif not isinstance(node, dict):
            raise fail(k, f"expected a table here, got {_show(node)}")
        if last:
            node[part] = value
            return
        nxt = keypath[k + 1]
        if isinstance(part, str) and part not in node:
            node[part] = [] if isinstance(nxt, int) else {}
        node = node[part]

