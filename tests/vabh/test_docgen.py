"""docs/reference/ is generated (vabh.docgen): the committed pages are what the parser
and the Spec tables render today, and they name every option of every command and
every parameter of every node."""

from __future__ import annotations

import argparse
import difflib

from vabh import docgen
from vabh.cli import build_parser
from vabh_core import params as vp

ROOT = docgen.ROOT


def test_the_committed_reference_is_current():
    for rel, text in docgen.pages().items():
        path = ROOT / rel
        committed = path.read_text() if path.exists() else ""
        diff = "".join(list(difflib.unified_diff(
            committed.splitlines(True), text.splitlines(True), str(rel), "generated"))[:40])
        assert committed == text, (f"{rel} is out of date: regenerate it with "
                                   f"`{docgen.COMMAND}`\n{diff}")


def _parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(command path, parser) of ``parser`` and of every subcommand below it."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def _section(text: str, heading: str) -> str:
    start = text.index(heading + "\n")
    end = text.find("\n#", start + len(heading))
    return text[start:end if end > 0 else None]


def test_the_cli_page_names_every_command_and_option_with_its_default():
    page = docgen.render_cli(build_parser())
    commands = list(_parsers(build_parser()))
    assert len(commands) >= 15  # vabh and its 14 commands
    for path, parser in commands[1:]:
        level = "#" * min(len(path) + 1, 4)
        section = _section(page, f"{level} `vabh {' '.join(path)}`")
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
                continue
            name = action.option_strings[0] if action.option_strings else (
                action.metavar or action.dest)
            assert f"`{name}" in section, (path, name)
            if action.default not in (None, False, argparse.SUPPRESS, []) and \
                    action.option_strings:
                row = next(ln for ln in section.splitlines() if ln.startswith(f"| `{name}"))
                assert f"`{action.default}`" in row, (path, name, row)


def _num(text: str) -> float:
    try:
        return int(text)
    except ValueError:
        return float(text)


def test_the_parameter_page_names_every_parameter_of_every_node():
    page = docgen.render_parameters()
    for node, specs in vp.NODE_SPECS.items():
        heading = "## `/**` (shared by every node)" if node == vp.SHARED else f"## `{node}`"
        section = _section(page, heading)
        for name, spec in specs.items():
            row = next(ln for ln in section.splitlines() if ln.startswith(f"| `{name}` |"))
            cells = [c.strip() for c in row.split(" | ")]
            assert cells[3] == spec.unit, (node, name, row)
            assert " ".join(spec.description.split()).replace("|", "\\|") in row
            if spec.lo is not None:
                assert _num(cells[4].split(" … ")[0]) == spec.lo, (node, name, row)
            if spec.hi is not None:
                assert _num(cells[4].split(" … ")[1]) == spec.hi, (node, name, row)
            if isinstance(spec.default, float) and not isinstance(spec.default, bool):
                assert float(cells[2].strip("`")) == spec.default, (node, name, row)


def test_check_names_a_stale_page_and_writing_makes_it_current(tmp_path, capsys):
    assert docgen.main(["--check", "--root", str(tmp_path)]) == 1
    assert not (tmp_path / "docs").exists()  # --check writes nothing
    assert docgen.COMMAND in capsys.readouterr().err
    assert docgen.main(["--root", str(tmp_path)]) == 0
    assert docgen.main(["--check", "--root", str(tmp_path)]) == 0
