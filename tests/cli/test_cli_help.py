"""Every flag of every command says what it does (``autorobotist COMMAND --help``)."""

import argparse

from autorobotist.cli.main import build_parser


def test_every_flag_of_every_command_has_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = [(name, a.option_strings) for name, p in sorted(sub.choices.items()) for a in p._actions
               if a.option_strings and not (a.help and a.help.strip()) and a.help != argparse.SUPPRESS]
    assert missing == []
    assert len(sub.choices) > 10  # the commands were found
