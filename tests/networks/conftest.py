"""Shared helpers of the networks tests: tiny maps, cached builds, a libsumo session."""

from __future__ import annotations

import contextlib
import pathlib

import pytest

from networks import build_network

ROOT = pathlib.Path(__file__).resolve().parents[2]
MAPS = ROOT / "scenarios" / "maps"
WAREHOUSE = ROOT / "tests" / "fixtures" / "movingai" / "maps" / "warehouse-10-20-10-2-1.map"
STEP = 0.1


@contextlib.contextmanager
def sumo_session(net, *extra: str):
    """Start libsumo on a built network and always close it (one simulation per process)."""
    import libsumo

    libsumo.start(["sumo", *net.sumo_args(), "--step-length", str(STEP), "--no-step-log",
                   "--no-warnings", "--seed", "1", *extra])
    try:
        yield libsumo
    finally:
        libsumo.close()


@pytest.fixture(scope="module")
def make_net(tmp_path_factory):
    """``make_net(grid, **kw)``: build_network into a fresh directory of this test module."""
    def _build(grid, **kw):
        out = tmp_path_factory.mktemp("net")
        return build_network(grid, out_dir=out, **kw)
    return _build
