"""Ctrl-C or SIGTERM to the process group while netconvert runs: exit 130 / 143 and one
line, as anywhere else (not "netconvert failed with exit code -2")."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from networks.build import run_netconvert
from networks.errors import NetconvertError, NetconvertInterrupted

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _ctrl_c_as_at_a_terminal():
    """A shell starts its background jobs with SIGINT ignored, and every child inherits
    that: netconvert, the fake ones and ``agv-des`` would then not see Ctrl-C at all (``make
    test &`` failed these tests). They test Ctrl-C, so it gets its usual meaning here; a
    Python handler becomes the default action in the processes they start."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def _netconvert_child(pid: int) -> int | None:
    """The pid of a netconvert process whose parent is ``pid``, if one runs."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        ppid = int(stat[stat.rindex(")") + 2:].split()[1])
        if ppid == pid and comm.startswith("netconvert"):
            return int(entry)
    return None


def _big_map(tmp_path: pathlib.Path) -> pathlib.Path:
    path = tmp_path / "hall.map"  # netconvert runs for a few seconds
    path.write_text("type octile\nheight 80\nwidth 80\nmap\n" + ("." * 80 + "\n") * 80)
    return path


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to see netconvert")
@pytest.mark.parametrize("command", ["net", "run"])
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_a_signal_to_the_group_while_netconvert_runs(tmp_path, command, sig, code):
    if command == "net":
        argv = ["net", str(_big_map(tmp_path)), "--out", str(tmp_path / "o")]
    else:
        big = _big_map(tmp_path)
        (tmp_path / "hall.sites.toml").write_text(
            '[stations]\nA = [0, 0]\nB = [79, 79]\n[chargers.C1]\ncells = [[0, 79]]\n'
            '[depots]\nD1 = [40, 40]\n')
        (tmp_path / "s.toml").write_text(
            f'[layout]\nmap = "{big.name}"\n[fleet]\ncount = 1\n'
            '[tasks]\n[[tasks.flow]]\nfrom = "A"\nto = "B"\nrate_per_h = 1\n')
        argv = ["run", str(tmp_path / "s.toml"), "--hours", "0.01", "--out", str(tmp_path / "o")]
    proc = subprocess.Popen([sys.executable, "-m", "agv_des", *argv], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while _netconvert_child(proc.pid) is None:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "netconvert never started"
        time.sleep(0.02)
    os.killpg(proc.pid, sig)
    _, stderr = proc.communicate(timeout=120)
    if command == "net" and sig == signal.SIGTERM and proc.returncode == -sig:
        return  # net keeps Python's default: ended by the signal itself, no output (shell: 143)
    assert proc.returncode == code, stderr
    lines = [l for l in stderr.splitlines() if l.strip()]
    assert "Traceback" not in stderr and len(lines) == 1, stderr
    assert "exit code -" not in stderr, stderr
    assert not [p for p in (tmp_path / "o").rglob(".*build-*")], "half-built network left"


def _fake_netconvert(tmp_path: pathlib.Path, signum: int) -> str:
    exe = tmp_path / "netconvert"
    exe.write_text(f"#!/bin/sh\nkill -{signum} $$\n")
    exe.chmod(0o755)
    return str(exe)


def test_a_netconvert_killed_by_a_signal_is_an_interruption_or_a_named_failure(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        run_netconvert([], binary=_fake_netconvert(tmp_path, signal.SIGINT))
    with pytest.raises(NetconvertInterrupted) as info:
        run_netconvert([], binary=_fake_netconvert(tmp_path, signal.SIGTERM))
    assert info.value.signum == signal.SIGTERM and "SIGTERM" in str(info.value)
    with pytest.raises(NetconvertError) as info:  # a crash is still a failure
        run_netconvert([], binary=_fake_netconvert(tmp_path, signal.SIGKILL))
    assert not isinstance(info.value, NetconvertInterrupted) and "SIGKILL" in str(info.value)
