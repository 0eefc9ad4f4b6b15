"""The ``mwsim`` command: one subcommand per user task, each a thin layer over the API.

Each subcommand lives in its own module under ``mwsim/commands/`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (a callable taking
the parsed arguments and returning the exit code). Add a module name to ``COMMANDS``
to make it available.

Every outcome ends in an exit status and, under ``--json``, one JSON object on stdout: a
command's result, or ``{"error": message}`` for bad input (exit 2; usage errors included)
and Ctrl-C (exit 130). A command may set ``error_json`` (a callable of the message) to give
its error objects the shape of its results (``mwsim run`` does).
"""

from __future__ import annotations

import argparse
import importlib
import re
import json
import sys
import textwrap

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


_RST_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")
_RST_LITERAL = re.compile(r"``([^`]+)``")


def plain_text(text: str) -> str:
    """*text* (a docstring or help string) without reStructuredText markup.

    ``:func:`~a.b``` becomes ``b``, ``:class:`a.B``` ``a.B``, a double-backquoted literal
    its content, and a paragraph ending in ``::`` ends in ``:``.
    """
    def role(m):
        name = m.group(1)
        return name.rsplit(".", 1)[-1] if m.group(0).startswith(":") and "`~" in m.group(0) \
            else name
    text = _RST_ROLE.sub(role, text)
    text = _RST_LITERAL.sub(r"\1", text)
    return re.sub(r"::(\s*(\n|$))", r":\1", text)


class PlainHelpFormatter(argparse.HelpFormatter):
    """Help as plain text: no reStructuredText markup; paragraphs of the description are
    filled, indented blocks (usage examples, layouts) kept line by line."""

    def _format_text(self, text):
        if "%(prog)" in text:
            text = text % dict(prog=self._prog)
        width = max(self._width - self._current_indent, 11)
        indent = " " * self._current_indent
        blocks = []
        for para in re.split(r"\n\s*\n", textwrap.dedent(plain_text(text)).strip("\n")):
            lines = para.splitlines()
            if all(line.startswith((" ", "\t")) for line in lines if line.strip()):
                blocks.append("\n".join(indent + line.rstrip() for line in lines))
            else:
                blocks.append(textwrap.fill(" ".join(line.strip() for line in lines), width,
                                            initial_indent=indent, subsequent_indent=indent))
        return "\n\n".join(blocks) + "\n\n"

    def _expand_help(self, action):
        return plain_text(super()._expand_help(action))


def _plain_help_everywhere(parser: argparse.ArgumentParser) -> None:
    """Give *parser* and all its subparsers (nested ones too) the plain-text formatter."""
    parser.formatter_class = PlainHelpFormatter
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _plain_help_everywhere(sub)
#: exit status of a run stopped by Ctrl-C (128 + SIGINT, as shells report it)
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """A command line argparse rejects; ``parser`` is the (sub)parser that rejected it."""

    def __init__(self, message: str, parser: argparse.ArgumentParser):
        super().__init__(message)
        self.parser = parser


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors raise :class:`UsageError` (so that ``--json``
    can report them as JSON) instead of exiting."""

    def error(self, message):
        """Raise UsageError (argparse would print the usage and exit 2 here)."""
        raise UsageError(message, self)


def build_parser() -> argparse.ArgumentParser:
    """The ``mwsim`` argument parser, one subparser per module in ``COMMANDS``."""
    parser = Parser(
        prog="mwsim",
        description="Bubbles and droplets with non-pairwise Morse-Witten contacts.")
    from mwsim import __version__
    parser.add_argument("--version", action="version", version=f"mwsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"mwsim.commands.{name}").register(sub)
    _plain_help_everywhere(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``mwsim`` on *argv* (default ``sys.argv[1:]``); returns the exit status.

    0 on success, the subcommand's own status otherwise; 2 for no subcommand or an
    :class:`~mwsim.errors.MwsimError` (printed as one line on stderr, and as a JSON
    object on stdout under ``--json``); 130 for Ctrl-C. A usage error raises
    ``SystemExit(2)`` as argparse does (after the JSON object under ``--json``).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        exc.parser.print_usage(sys.stderr)
        print(f"{exc.parser.prog}: error: {exc}", file=sys.stderr)
        if "--json" in argv:
            print(json.dumps({"error": str(exc)}))
        raise SystemExit(2) from None       # as argparse itself leaves
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except MwsimError as exc:
        report_error(args, f"mwsim {args.command}: error: {exc}", str(exc))
        if getattr(exc, "unclosed", False):
            _leave_without_hdf5_shutdown(2)
        return 2
    except KeyboardInterrupt:
        report_error(args, f"mwsim {args.command}: interrupted", "interrupted")
        return EXIT_INTERRUPTED


def _leave_without_hdf5_shutdown(status: int) -> None:
    """End the process now: HDF5 holds a file it could not close (TrajectoryWriteError's
    ``unclosed``) and would crash retrying it at exit; the file on disk is complete."""
    import os

    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def report_error(args, line: str, message: str) -> None:
    """Print ``line`` on stderr and, under ``--json``, the error object of ``message``."""
    print(line, file=sys.stderr)
    if getattr(args, "json", False):
        make = getattr(args, "error_json", None)
        print(json.dumps(make(message) if make else {"error": message}, allow_nan=False))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
