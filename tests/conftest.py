"""Suite-wide set-up.

The network store (:func:`agv_des.sumo.start.network_store`) is a fresh folder for each test
session, named in the environment so that the runs tests start in subprocesses use it too:
tests never read or fill the user's store, and every session builds its networks once.

Guard: a test must leave the process's signal dispositions as it found them.

A SIGINT left ignored (``SIG_IGN``) is inherited by every subprocess a later test starts, so a
Ctrl-C test far away would fail (this happened: a test ran ``agv_des.__main__.main`` in-process,
whose exit path ignores SIGINT). The guard names the test that leaked it instead."""

from __future__ import annotations

import os
import shutil
import signal
import tempfile

import pytest

_STORE = tempfile.mkdtemp(prefix="agv-des-test-networks-")
os.environ["AGV_DES_NET_STORE"] = _STORE


def pytest_unconfigure(config):
    shutil.rmtree(_STORE, ignore_errors=True)


_WATCHED = (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD)


@pytest.fixture(autouse=True)
def _signal_dispositions_restored():
    before = {sig: signal.getsignal(sig) for sig in _WATCHED}
    yield
    changed = [sig.name for sig in _WATCHED if signal.getsignal(sig) is not before[sig]]
    for sig in _WATCHED:
        signal.signal(sig, before[sig])
    assert not changed, f"the test left the handlers of {', '.join(changed)} changed"
