"""The ``mwsim`` command: one subcommand per user task, each a thin layer over the API.

Each subcommand lives in its own module under ``mwsim/commands/`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (a callable taking
the parsed arguments and returning the exit code). Add a module name to ``COMMANDS``
to make it available.
"""

from __future__ import annotations

import argparse
import importlib
import re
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
    _plain_help_everywhere(parser)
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
