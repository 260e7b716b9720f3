"""Signals at any moment: Ctrl-C while the program starts (imports, numba kernels) is one
line and exit 130, as it is mid-run (tests/agv_des/test_reliability.py)."""

from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"
SCRIPT = pathlib.Path(sys.executable).parent / "agv-des"


def _ours(stderr: str) -> bool:
    """Whether a traceback went through :func:`agv_des.__main__.main`: from its first line
    on, everything runs inside it, so a Ctrl-C is ours to turn into one line. Before it the
    interrupt is Python's: the interpreter's start (site, .pth files, the editable install's
    finder) and the console script importing the package (seen at 30 ms on this machine,
    3 times in 90 interrupts, tracebacks through the finder's ``os.stat``)."""
    return re.search(r'agv_des[/\\]__main__\.py", line \d+, in main\b', stderr) is not None


@pytest.mark.skipif(not SCRIPT.exists(), reason="the console script is not installed")
@pytest.mark.parametrize("delay", [0.0, 0.05, 0.1, 0.2, 0.4])
def test_ctrl_c_while_starting_is_one_line_and_130(tmp_path, delay):
    proc = subprocess.Popen([str(SCRIPT), "run", str(SCEN / "paper_avoidance.toml"), "--hours",
                             "0.01", "--out", str(tmp_path / "r")], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)  # the moment is the point of this test
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    lines = [l for l in stderr.splitlines() if l.strip()]
    if proc.returncode == 0:  # finished before the signal
        return
    if proc.returncode == 130:
        assert "Traceback" not in stderr and len(lines) == 1, stderr
        assert lines[0].startswith("agv-des: "), stderr
        return
    # only before agv-des's first line runs (the interpreter itself starting) is Ctrl-C
    # Python's: killed by the signal, or its start-up traceback; never one of ours
    assert delay < 0.2, (proc.returncode, stderr)
    assert proc.returncode in (-signal.SIGINT, 1) and not _ours(stderr), (proc.returncode, stderr)


def test_python_dash_m_has_the_same_entry(tmp_path):
    from agv_des.__main__ import main as entry

    assert entry.__module__ == "agv_des.__main__"
    proc = subprocess.Popen([sys.executable, "-m", "agv_des", "run",
                             str(SCEN / "paper_avoidance.toml"), "--hours", "0.01", "--out",
                             str(tmp_path / "r")], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(0.2)  # mid-import on this machine; the moment is the point, as above
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    if proc.returncode in (-signal.SIGINT, 1) and "agv-des:" not in stderr:
        assert not _ours(stderr), stderr  # a slow start: runpy was still importing agv_des
        return
    assert proc.returncode in (0, 130) and "Traceback" not in stderr, (proc.returncode, stderr)


@pytest.fixture
def main_with_cli(monkeypatch):
    """:func:`agv_des.__main__.main` with a stand-in for the command line, under Python's
    own SIGINT handler (restored afterwards: ``main`` ignores SIGINT when it ends)."""
    import types

    from agv_des.__main__ import main

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)

    def run(cli_main):
        monkeypatch.setitem(sys.modules, "agv_des.cli", types.SimpleNamespace(main=cli_main))
        return main(["run"])

    yield run
    signal.signal(signal.SIGINT, previous)


def test_a_ctrl_c_that_an_extension_turns_into_an_import_error_is_still_130(main_with_cli,
                                                                           capsys):
    """numpy's C import of ``datetime`` turns a KeyboardInterrupt into an ImportError (the
    flaky case of the test above, seen 3 times in 48 at 30-80 ms): it is still one line."""
    def cli_main(argv):  # what numpy's C code does with the interrupt
        try:
            signal.getsignal(signal.SIGINT)(signal.SIGINT, None)
        except KeyboardInterrupt as exc:
            raise ImportError('PyCapsule_Import could not import module "datetime"') from exc
        return 0

    assert main_with_cli(cli_main) == 130
    assert capsys.readouterr().err == "agv-des: interrupted\n"


def test_a_ctrl_c_that_python_cannot_raise_is_still_130(main_with_cli, capsys):
    """A Ctrl-C handled inside a ``__del__`` (or an import lock's weak-reference callback, the
    flaky case of the ``python -m`` test above, seen once in a CI run) cannot propagate:
    Python printed "Exception ignored" with a traceback and the command went on to exit 0.
    Now the command's own code is returned only when no SIGINT was noted."""
    class Dropped:
        def __del__(self):
            signal.getsignal(signal.SIGINT)(signal.SIGINT, None)

    def cli_main(argv):
        Dropped()   # collected at once: the handler's KeyboardInterrupt is unraisable
        return 0

    assert main_with_cli(cli_main) == 130
    assert capsys.readouterr().err == "agv-des: interrupted\n"


def test_an_import_error_without_a_ctrl_c_is_not_hidden(main_with_cli):
    def cli_main(argv):
        raise ImportError("a broken install")

    with pytest.raises(ImportError, match="a broken install"):
        main_with_cli(cli_main)


def test_a_ctrl_c_inside_generated_code_is_still_130_under_python_dash_m(tmp_path):
    """dataclasses and namedtuple build their methods with exec and eval of source text, so a
    Ctrl-C while the command line imports often lands in such code (the flaky case of the
    ``python -m`` test above: 3 times in 80 at 0.2-0.35 s). CPython keeps a note of that
    interrupt after it was caught, and under ``python -m`` ended the process by SIGINT (-2)
    after our one line instead of exiting 130."""
    (tmp_path / "ctrl_c_in_exec.py").write_text(
        "import sys, types\n"
        "from agv_des.__main__ import main\n"
        "def cli_main(argv):  # the interrupt raised in generated code, as the handler does\n"
        "    exec('raise KeyboardInterrupt', {})\n"
        "sys.modules['agv_des.cli'] = types.SimpleNamespace(main=cli_main)\n"
        "sys.exit(main(['run']))\n")
    proc = subprocess.run([sys.executable, "-m", "ctrl_c_in_exec"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert (proc.returncode, proc.stderr) == (130, "agv-des: interrupted\n")
