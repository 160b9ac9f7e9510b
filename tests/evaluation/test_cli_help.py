"""``aloha-gpa --help`` and every subcommand's ``--help``: each flag says its default (or that it
is required), and the renamed flags show under their new names."""

import argparse

import pytest

from aloha_gpa.cli import build_parser, main

COMMANDS = ("generate", "inspect", "export-lerobot", "train", "pretrain-grasp", "eval", "view", "fps")


def subcommands():
    """The top-level parser and its subparsers by command name."""
    parser = build_parser()
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return parser, action.choices


def flags(parser):
    """The optional arguments of ``parser`` except -h/--help."""
    return [a for a in parser._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]


def test_top_level_help_lists_every_command(capsys):
    parser, commands = subcommands()
    assert sorted(commands) == sorted(COMMANDS) and flags(parser) == []
    text = parser.format_help()
    assert all(name in text for name in COMMANDS)
    with pytest.raises(SystemExit) as exit:
        main(["--help"])
    assert exit.value.code == 0 and capsys.readouterr().out == text


@pytest.mark.parametrize("command", COMMANDS)
def test_every_flag_states_its_default_or_that_it_is_required(command, capsys):
    parser = subcommands()[1][command]
    text = parser.format_help()
    formatter = parser._get_formatter()
    helps = {action.option_strings[0]: formatter._expand_help(action) for action in flags(parser)}
    assert all(flag in text for flag in helps)
    assert {f: h for f, h in helps.items() if "default" not in h and "required" not in h} == {}
    with pytest.raises(SystemExit) as exit:
        main([command, "--help"])
    assert exit.value.code == 0 and capsys.readouterr().out == text


@pytest.mark.parametrize(
    ("command", "new", "old"),
    [("fps", "--n-cameras", "--cameras"), ("train", "--loader-workers", "--workers")],
)
def test_renamed_flags_show_under_their_new_names(command, new, old):
    parser = subcommands()[1][command]
    options = {option for action in flags(parser) for option in action.option_strings}
    text = parser.format_help()
    assert new in options and new in text
    assert old not in options and old not in text
