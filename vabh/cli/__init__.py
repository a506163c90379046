"""The ``vabh`` command: design, study, bench over ROS 2, analyze, replay and export a VABH.

``vabh design --params FILE [--delay-s S] [--json] [--out DIR]``
``vabh paper --out DIR [--json]``
``vabh study --param NAME --values V1,V2,... [--params FILE] [--delay-s S] [--out DIR] [--json]``
``vabh optimize [--params FILE] [--free NAME[=LO:HI[:log]] ...] [--objective ...] --out DIR``
``vabh robust --params FILE [--samples N] [--seed S] [--scheduler ADDRESS] [--out DIR]``
``vabh export --params FILE --format c|json --out DIR [--float32] [--target T [--precision P]]``
``vabh bench [--params FILE] [--schedule FILE] [--out DIR] [--composed] [--loop block|rt]``
``vabh simulate [--params FILE] [--schedule FILE] [--out DIR] [--loop block|rt]``
``vabh analyze BAG [--out DIR] [--json]``
``vabh identify BAG [--band LO:HI] [--max-order N] [--modes N] [--out DIR] [--json]``
``vabh param list|get|set|describe NODE [NAME [VALUE]]``
``vabh lifecycle get|list|set NODE [TRANSITION]``
``vabh replay BAG [--topics ...] [--rate R] [--lockstep TOPIC]``

Each command's parser sits beside its handler (``add_NAME(sub)`` registers it,
``run_NAME(args)`` runs it), grouped by what the commands share:

- :mod:`vabh.cli.common`: the params file, argument types, shared options, the executor
- :mod:`vabh.cli.design`: ``design``, ``export``
- :mod:`vabh.cli.study`: ``paper``, ``study``, ``optimize``, ``robust``
- :mod:`vabh.cli.bench`: ``bench``, ``simulate``
- :mod:`vabh.cli.analyze`: ``analyze``, ``identify``, ``replay``
- :mod:`vabh.cli.tools`: ``param``, ``watch``, ``lifecycle``

Every report is formatted in the core (each workflow's ``summary``); a handler prints
it and where it wrote.
"""

from __future__ import annotations

import argparse
import os
import sys

from vabh_core.errors import VabhError

from . import analyze, bench, design, study, tools
from .common import ARITHMETICS, DEFAULT_PARAMS, Parser

__all__ = ["ARITHMETICS", "COMMANDS", "DEFAULT_PARAMS", "build_parser", "main"]

# every command's add_NAME, in the order `vabh --help` lists them
COMMANDS = (design.add_design, study.add_paper, study.add_study, study.add_optimize,
            bench.add_bench, bench.add_simulate, analyze.add_analyze, study.add_robust,
            analyze.add_identify, tools.add_param, tools.add_watch, tools.add_lifecycle,
            analyze.add_replay, design.add_export)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vabh")
    except PackageNotFoundError:
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    """The ``vabh`` command's parser: every command's, each with its handler as ``func``."""
    first = (__doc__ or "vabh").splitlines()[0]
    p = argparse.ArgumentParser(prog="vabh", description=first.replace("``", "'"))
    p.add_argument("--version", action="version", version=f"vabh {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND",
                           parser_class=Parser)
    for add in COMMANDS:
        add(sub)
    return p


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--values -1,1``: argparse would read ``-1,1`` as an option; join it to its flag."""
    out: list[str] = []
    for a in argv:
        if out and out[-1] == "--values" and a.startswith("-") and a[1:2].isdigit():
            out[-1] = f"--values={a}"
        else:
            out.append(a)
    return out


def _in_options(exc: VabhError, parser: argparse.ArgumentParser, argv: list[str]) -> str:
    """The core's error in the command's words: the argument it is about (``delay_s``)
    named by its option (``--delay-s``), at the start of the message or after it."""
    text, about = str(exc), exc.about
    command = next((a for a in argv if not a.startswith("-")), None)
    sub = next((a.choices.get(command) for a in parser._actions
                if isinstance(a, argparse._SubParsersAction)), None) if command else None
    flag = next((a.option_strings[-1] for a in (sub._actions if sub else [])
                 if a.dest == about and a.option_strings), None)
    if about is None or flag is None:
        return text
    return flag + text[len(about):] if text.startswith(about) else f"{text} (see {flag})"


def main(argv: list[str] | None = None) -> int:
    """``vabh ARGV``: its exit code (2 and one line for a refused input, 130 on Ctrl-C,
    141 when stdout's reader has gone)."""
    argv = _join_negative_values(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)  # (argparse's own output ends quietly)
        args.argv = argv
        code: int = args.func(args)
        sys.stdout.flush()  # here, where a reader gone is caught, not at the exit
        return code
    except VabhError as exc:
        print(f"vabh: error: {_in_options(exc, parser, argv)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return _reader_gone()
    except KeyboardInterrupt:  # Ctrl-C outside a command's own handling: no traceback
        print("vabh: interrupted", file=sys.stderr)
        return 130


def _reader_gone() -> int:
    """stdout's reader has gone (``vabh ... | head -1``): end quietly with the exit code
    of a command ended by SIGPIPE (128 + 13), as a shell pipeline expects. What is still
    buffered goes to /dev/null, so that the interpreter's exit does not fail on it."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # a stdout without a file descriptor: nothing to flush
        pass
    return 128 + 13
