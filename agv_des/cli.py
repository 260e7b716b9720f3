"""The ``agv-des`` command line.

``build_parser()`` builds the parser; ``main(argv) -> int`` runs a command and turns every
expected error into a one-line message on stderr and exit code 2 (1 when a planner gave up,
130 on Ctrl-C, 128 + the signal when a child such as netconvert was stopped by SIGTERM).
Each subcommand lives in ``agv_des/commands/<name>.py`` with ``add_parser(subparsers)`` and
``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import Sequence

__all__ = ["build_parser", "main", "COMMANDS"]

#: Subcommand modules under ``agv_des.commands``, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = ("plan", "mapf", "net", "run", "sweep")


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="agv-des", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log more (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"agv_des.commands.{name}").add_parser(sub)
    return parser


def _expected_errors() -> tuple[type[BaseException], ...]:
    """The exception roots of our packages: an error of one of them is one line, exit 2."""
    from agv_des.errors import AgvDesError
    from networks.errors import NetworksError
    from planner.errors import PlannerError
    from reports.errors import ReportsError

    return (AgvDesError, PlannerError, NetworksError, ReportsError)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    logging.basicConfig(level=(logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)],
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.handler(args))
    except _expected_errors() as exc:
        signum = getattr(exc, "signum", None)  # a child stopped by SIGTERM: we were asked to end
        if isinstance(signum, int):
            print(f"agv-des: interrupted: {exc}", file=sys.stderr)
            return 128 + signum
        print(f"agv-des: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("agv-des: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
