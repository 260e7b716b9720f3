"""Suite-wide guard: a test must leave the process's signal dispositions as it found them.

A SIGINT left ignored (``SIG_IGN``) is inherited by every subprocess a later test starts, so a
Ctrl-C test far away would fail (this happened: a test ran ``agv_des.__main__.main`` in-process,
whose exit path ignores SIGINT). The guard names the test that leaked it instead."""

from __future__ import annotations

import signal

import pytest

_WATCHED = (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD)


@pytest.fixture(autouse=True)
def _signal_dispositions_restored():
    before = {sig: signal.getsignal(sig) for sig in _WATCHED}
    yield
    changed = [sig.name for sig in _WATCHED if signal.getsignal(sig) is not before[sig]]
    for sig in _WATCHED:
        signal.signal(sig, before[sig])
    assert not changed, f"the test left the handlers of {', '.join(changed)} changed"
