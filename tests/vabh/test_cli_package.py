"""The ``vabh`` command as a package (vabh/cli/): each command's parser is defined in the
module of its handler, ``vabh --help`` lists every command, and a report the command
prints is the core's ``summary``."""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vabh.cli import build_parser, main

# every command, in the order `vabh --help` lists them
COMMANDS = ["design", "paper", "study", "optimize", "bench", "simulate", "analyze", "robust",
            "identify", "param", "watch", "lifecycle", "replay", "export"]


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    act = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(act.choices)


def test_every_command_s_parser_is_defined_in_the_module_of_its_handler(monkeypatch):
    """The module that registers each subparser (the caller of ``add_parser``) is the
    module its handler (``func``) is defined in, one of vabh.cli's command modules."""
    where: dict[str, str] = {}
    add_parser = argparse._SubParsersAction.add_parser

    def recording(self, name, **kwargs):
        where[name] = sys._getframe(1).f_globals["__name__"]
        return add_parser(self, name, **kwargs)

    monkeypatch.setattr(argparse._SubParsersAction, "add_parser", recording)
    subs = _subparsers(build_parser())
    assert list(subs) == list(where) == COMMANDS
    for name, sp in subs.items():
        func = sp.get_default("func")
        assert func is not None, name
        assert func.__module__ == where[name], (name, func.__module__, where[name])
        assert where[name].startswith("vabh.cli.") and where[name] != "vabh.cli.common", name


def _listed(help_text: str) -> list[str]:
    """The commands a ``vabh --help`` lists: the first word of each entry under COMMAND."""
    block = help_text.split("COMMAND\n", 1)[1].split("\n\n", 1)[0]
    return [ln.split()[0] for ln in block.splitlines() if ln.startswith("    ") and
            not ln.startswith("     ")]


def test_vabh_help_lists_every_command_with_its_help_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert _listed(text) == COMMANDS
    flat = " ".join(text.split())
    act = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in act._choices_actions}
    assert list(helps) == COMMANDS
    for name, line in helps.items():  # each with its one-line help
        assert line and " ".join(line.split()) in flat, name


def test_the_console_script_and_python_m_print_the_same_help():
    """``vabh`` (the console script of pyproject.toml) and ``python -m vabh.cli``."""
    script = Path(sys.executable).parent / "vabh"
    if not script.exists():
        pytest.skip("the vabh console script is not installed beside this interpreter")
    env = {**os.environ, "COLUMNS": "100"}
    a = subprocess.run([str(script), "--help"], capture_output=True, text=True, env=env)
    b = subprocess.run([sys.executable, "-m", "vabh.cli", "--help"], capture_output=True,
                       text=True, env=env)
    assert a.returncode == b.returncode == 0
    assert a.stdout == b.stdout and _listed(a.stdout) == COMMANDS


def test_robust_prints_the_core_s_summary_and_where_it_wrote(tmp_path, capsys):
    """The text ``vabh robust`` prints is :func:`vabh_core.workflows.robust.summary` of the
    figures it wrote (robust.json), then the files."""
    from vabh_core.workflows import robust

    out = tmp_path / "rob"
    assert main(["robust", "--samples", "2", "--workers", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    s = json.loads((out / "robust.json").read_text())
    text = robust.summary(s, where="in-process, 1 worker(s)", out=out)
    assert isinstance(text, str)
    assert printed == (f"{text}\nwrote {out}/robust.json, robust.md, margins.png, "
                       "attenuation.png, worst.yaml\n")
    assert text.startswith("robust: 2 plant samples (seed 0) on in-process, 1 worker(s)")
    assert f"worst sample {s['worst']['sample']} ({s['why_worst']}): {out / 'worst.yaml'}" \
        in text
