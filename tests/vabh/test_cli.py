"""The ``vabh`` command as a user meets it: help for everything, clear refusals."""

import argparse
import subprocess
import sys

from vabh.cli import build_parser


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    act = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(act.choices)


def test_every_option_has_a_help_line():
    p = build_parser()
    missing = []
    for name, sp in {"vabh": p, **_subparsers(p)}.items():
        for a in sp._actions:
            if isinstance(a, argparse._SubParsersAction | argparse._HelpAction):
                continue
            if not a.help or a.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}")
    assert not missing, missing


def test_top_level_help_is_plain_text_and_version_answers():
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "--help"], capture_output=True,
                       text=True)
    assert r.returncode == 0 and "``" not in r.stdout
    v = subprocess.run([sys.executable, "-m", "vabh.cli", "--version"], capture_output=True,
                       text=True)
    assert v.returncode == 0 and v.stdout.startswith("vabh ")
