"""The program: ``agv-des`` (the console script) and ``python -m agv_des``.

:func:`main` wraps everything the program does, the imports of the command line included
(the numba kernels take a while to load), so Ctrl-C at any moment is one line and exit code
130. Only the interpreter's own start, before this module runs, is out of its reach.

A Ctrl-C does not always arrive as :class:`KeyboardInterrupt`: when it lands while a C
extension imports a module of its own (numpy's ``PyCapsule_Import`` of ``datetime``), the
extension turns the interrupt into an :class:`ImportError` with a page of advice about a
broken install. So :func:`main` notes every SIGINT in a flag (its handler then raises
:class:`KeyboardInterrupt` exactly as Python's own does), and any error after a SIGINT is
reported as the interruption it is. The commands install their own handlers later (a
graceful stop mid-run); the flag only covers the time before.

Nor can a :class:`KeyboardInterrupt` leave every place it is raised in: in a callback such as
the weak-reference one of an import's module lock, or a ``__del__``, Python prints it as
"Exception ignored in ..." with a traceback and carries on (seen once in a CI run: the shift
then ran to its end with exit code 0). :func:`main` silences those (the flag has noted the
SIGINT) and, once the command returns, reports the interruption: exit 130 and one line.
"""

from __future__ import annotations

import sys  # nothing else at the top: an import here is time outside main's reach

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run ``agv-des`` with ``argv`` (default ``sys.argv[1:]``); the process's entry point."""
    interrupted = []

    def _on_sigint(signum: int, frame: object) -> None:
        interrupted.append(signum)
        raise KeyboardInterrupt

    hook = sys.unraisablehook

    def _unraisable(info: object) -> None:
        if not (isinstance(info.exc_type, type) and issubclass(info.exc_type, KeyboardInterrupt)):
            hook(info)   # a Ctrl-C that could not be raised is noted: main reports it below

    try:
        _watch_sigint(_on_sigint)
        sys.unraisablehook = _unraisable
        from agv_des.cli import main as cli_main

        code = cli_main(argv)
        if interrupted and code != 130:   # swallowed where Python cannot raise (module doc)
            return _interrupted()
        return code
    except KeyboardInterrupt:
        return _interrupted()
    except Exception:
        if interrupted:  # a C extension turned the Ctrl-C into another error
            return _interrupted()
        raise
    finally:
        sys.unraisablehook = hook
        _exiting()


def _watch_sigint(handler: object) -> None:
    import _signal

    try:
        if _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler:
            _signal.signal(_signal.SIGINT, handler)
    except ValueError:  # not the main thread: it receives no signals
        pass


def _interrupted() -> int:
    _exiting()
    print("agv-des: interrupted", file=sys.stderr)
    return 130


def _exiting() -> None:
    # the work is over: a Ctrl-C while the interpreter shuts down must not print a traceback
    import _signal  # the C module, loaded at start-up: importing it cannot be interrupted

    try:
        _signal.signal(_signal.SIGINT, _signal.SIG_IGN)
    except ValueError:  # not the main thread
        pass
    # The exit status is main's to give. CPython notes a KeyboardInterrupt that left any
    # exec or eval of a source string (dataclasses and namedtuple build their methods so, on
    # import) even when a caller caught it, and under ``python -m`` it then ends the process
    # by SIGINT instead of our 130 (seen in 3 of 80 Ctrl-Cs at 0.2-0.35 s). Evaluating a
    # string clears that note: it is reset when any such evaluation starts.
    eval("0")


if __name__ == "__main__":
    sys.exit(main())
