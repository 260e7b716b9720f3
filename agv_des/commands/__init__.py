"""Subcommands of ``agv-des``; each module has ``add_parser(subparsers)`` and ``run(args)``."""
