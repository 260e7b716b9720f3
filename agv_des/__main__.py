"""The program: ``agv-des`` (the console script) and ``python -m agv_des``.

:func:`main` wraps everything the program does, the imports of the command line included
(the numba kernels take a while to load), so Ctrl-C at any moment is one line and exit code
130. Only the interpreter's own start, before this module runs, is out of its reach.
"""

from __future__ import annotations

import sys  # nothing else at the top: an import here is time outside main's reach

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run ``agv-des`` with ``argv`` (default ``sys.argv[1:]``); the process's entry point."""
    try:
        from agv_des.cli import main as cli_main

        return cli_main(argv)
    except KeyboardInterrupt:
        _exiting()
        print("agv-des: interrupted", file=sys.stderr)
        return 130
    finally:
        _exiting()


def _exiting() -> None:
    # the work is over: a Ctrl-C while the interpreter shuts down must not print a traceback
    import _signal  # the C module, loaded at start-up: importing it cannot be interrupted

    try:
        _signal.signal(_signal.SIGINT, _signal.SIG_IGN)
    except ValueError:  # not the main thread
        pass


if __name__ == "__main__":
    sys.exit(main())
