"""Every flag and argument of every heactv command has help text."""
from __future__ import annotations

import argparse

from heactv.system.cli import build_parser


def test_every_cli_flag_has_help():
    missing = []

    def walk(parser, prefix):
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sub in a.choices.items():
                    walk(sub, [*prefix, name])
            elif not isinstance(a, argparse._HelpAction) and not a.help:
                missing.append(f"{' '.join(prefix)} {'/'.join(a.option_strings) or a.dest}")

    walk(build_parser(), ["heactv"])
    assert not missing, missing
    assert len(build_parser()._subparsers._group_actions[0].choices) == 12   # the commands walked
