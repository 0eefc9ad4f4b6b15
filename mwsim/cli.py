"""The ``mwsim`` command: one subcommand per user task, each a thin layer over the API.

Each subcommand lives in its own module under ``mwsim/commands/`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (a callable taking
the parsed arguments and returning the exit code). Add a module name to ``COMMANDS``
to make it available.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from mwsim.errors import MwsimError

#: Subcommand modules under mwsim.commands, in the order ``mwsim --help`` lists them.
COMMANDS = [
    "capillary",
    "run", "info", "compare", "experiment",
    "evolver",
    "analyze", "render_experiment",
    "render", "view", "export",
    "sweep", "bench",
]


def build_parser() -> argparse.ArgumentParser:
    """The ``mwsim`` argument parser, one subparser per module in ``COMMANDS``."""
    parser = argparse.ArgumentParser(
        prog="mwsim",
        description="Bubbles and droplets with non-pairwise Morse-Witten contacts.")
    from mwsim import __version__
    parser.add_argument("--version", action="version", version=f"mwsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"mwsim.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``mwsim`` on *argv* (default ``sys.argv[1:]``); returns the exit status.

    0 on success, the subcommand's own status otherwise; 2 for no subcommand or an
    :class:`~mwsim.errors.MwsimError` (printed as one line on stderr).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except MwsimError as exc:
        print(f"mwsim {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
