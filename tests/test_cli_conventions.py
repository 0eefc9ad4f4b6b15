"""Every registered command (mwsim.cli.COMMANDS, nested subcommands too) follows one
convention: ``-o/--output`` for its main output (file or folder, said in the help),
``--json`` where it has a result, ``--quiet`` where it shows progress; old spellings stay
as aliases; help renders as plain text with usage and description apart."""

import argparse
import re

import pytest

from mwsim.cli import COMMANDS, build_parser

#: What each command takes. A new command must be added here, which makes its author
#: decide whether it has a main output, a result and progress.
CONVENTIONS = {
    "capillary": {"json"},
    "run": {"output", "json", "quiet"},
    "info": {"json"},
    "compare": {"json"},
    "experiment": {"output", "json", "quiet"},
    "evolver": set(),
    "evolver export": {"output"},
    "evolver run": {"json", "quiet"},
    "evolver cell": {"json", "quiet"},
    "analyze": {"output", "json"},
    "render-experiment": {"output", "json"},
    "render": {"output"},
    "view": set(),
    "export": {"output"},
    "sweep": {"output", "json", "quiet"},
    "bench": {"output", "quiet"},
}

#: Spellings older than the convention, still accepted: (command, old, new).
ALIASES = [
    ("experiment", "--output-dir", "--output"),
    ("analyze", "--out", "--output"),
    ("export", "--outdir", "--output"),
    ("bench", "--no-progress", "--quiet"),
]

OPTIONS = {"output": ("-o", "--output"), "json": ("--json",), "quiet": ("--quiet",)}


def walk(parser, path=()):
    """(name, parser) of every subcommand below *parser*, nested ones included."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield " ".join((*path, name)), sub
                yield from walk(sub, (*path, name))


PARSERS = dict(walk(build_parser()))


def action_of(parser, option):
    return next((a for a in parser._actions if option in a.option_strings), None)


def test_every_command_is_listed_here():
    top = {name for name in PARSERS if " " not in name}
    assert len(top) == len(COMMANDS)
    assert set(PARSERS) == set(CONVENTIONS)


@pytest.mark.parametrize("name", sorted(CONVENTIONS))
def test_command_follows_the_convention(name):
    parser = PARSERS[name]
    for key in ("output", "json", "quiet"):
        actions = [action_of(parser, o) for o in OPTIONS[key]]
        if key in CONVENTIONS[name]:
            assert all(actions), f"mwsim {name}: needs {'/'.join(OPTIONS[key])}"
            assert len({id(a) for a in actions}) == 1, f"mwsim {name}: -o is not --output"
        else:
            assert not any(actions), f"mwsim {name}: {OPTIONS[key]} is not in CONVENTIONS"
    out = action_of(parser, "--output")
    if out is not None:
        assert re.search(r"\b(file|folder)\b", out.help), (name, out.help)
    # no other spelling of a main output (extra outputs have their own names: --movie, --plot)
    for action in parser._actions:
        for o in action.option_strings:
            if o in ("--out", "--outdir", "--output-dir", "--no-progress"):
                assert action is out or action is action_of(parser, "--quiet"), (name, o)


@pytest.mark.parametrize("name,old,new", ALIASES)
def test_old_spellings_are_aliases(name, old, new):
    parser = PARSERS[name]
    assert action_of(parser, old) is action_of(parser, new) is not None


def test_render_experiment_takes_its_image_as_o_or_positional():
    base = ["render-experiment", "--width", "1", "--radius", "0.5", "--tilt-deg", "0"]
    p = build_parser()
    assert p.parse_args([*base, "-o", "a.png"]).output == "a.png"
    assert p.parse_args([*base, "b.png"]).image == "b.png"


RST = re.compile(r"``|:(func|class|meth|mod|attr|data|exc|ref|doc):`|::\n")


@pytest.mark.parametrize("name", sorted(CONVENTIONS))
def test_help_is_plain_text_with_usage_apart(name):
    parser = PARSERS[name]
    text = parser.format_help()
    assert not RST.search(text), f"mwsim {name} --help:\n{text}"
    blocks = text.split("\n\n")
    assert blocks[0].startswith("usage: "), text
    if parser.description:
        first = parser.description.split()[0].strip("`")
        assert first not in blocks[0].replace(f"mwsim {name}", ""), text
        assert blocks[1].strip(), text


def test_top_level_help_is_plain_text():
    text = build_parser().format_help()
    assert not RST.search(text)
    assert text.startswith("usage: mwsim") and "\n\n" in text


def test_render_experiment_and_analyze_print_json(tmp_path, capsys):
    import json

    from mwsim.cli import main

    img = tmp_path / "train.png"
    rc = main(["render-experiment", "-o", str(img), "--count", "5", "--width", "0.9",
               "--radius", "0.5", "--tilt-deg", "20", "--pixel-size", "0.01", "--json"])
    assert rc == 0
    truth = json.loads(capsys.readouterr().out)
    assert truth["image"] == str(img) and len(truth["bubbles"]) == 5 and img.is_file()
    rc = main(["analyze", str(img), "--width", "0.9", "--pixel-size", "0.01", "--tilt-deg",
               "20", "--radius", "0.5", "-o", str(tmp_path / "res"), "--no-plots", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["R0_source"] and len(res["bubbles"]) >= 3
    assert (tmp_path / "res" / "train_analysis.json").is_file()


def test_render_experiment_without_an_image_file_is_an_input_error(capsys):
    from mwsim.cli import main

    rc = main(["render-experiment", "--width", "0.9", "--radius", "0.5", "--tilt-deg", "0"])
    assert rc == 2 and "-o/--output" in capsys.readouterr().err
