"""The README and docs/ hold together: every relative link (and its anchor) resolves,
every `vabh` command line a page shows is run as written by a named test or, where
none runs it, parsed by `vabh`'s own parser, and the README stays short, with its two
commands first."""

from __future__ import annotations

import ast
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

import vabh_core
from vabh.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
SHELLS = ("", "sh", "bash", "shell", "console")
# Shell operators that end one command on a line.
ENDS = {"|", "&", ";", "&&", "||", ">", "2>", ">>"}

# The command lines that a test runs as written, read from their page (page, command as
# it parses, comment dropped) -> the test ids that run it. Every other `vabh` line of
# docs/ is parsed by build_parser() (test_every_other_command_parses).
RUN_BY_TEST: dict[tuple[str, str], tuple[str, ...]] = {
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh analyze bags/nominal_off_on --params bags/short_multisine.yaml "
     "--out out/shipped"): (
        "tests/vabh_core/workflows/test_analysis.py::"
        "test_shipped_bag_recipe_ends_with_attenuation_and_without_params_says_what_is_missing",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh bench --loop rt --pace realtime --schedule params/realtime_schedule.yaml "
     "--out out/rt3"): (
        "tests/vabh_ros/test_recipes.py::"
        "test_readme_realtime_recipe_as_written_ends_with_attenuation",),
    ("README.md",
     ".venv/bin/vabh design --params params/nominal.yaml"): (
        "tests/vabh/cli/test_design.py::"
        "test_design_as_the_guide_and_the_readme_write_it",),
    ("README.md",
     ".venv/bin/vabh design --params params/nominal.yaml --out out/design"): (
        "tests/vabh/cli/test_design.py::"
        "test_design_as_the_guide_and_the_readme_write_it",),
    ("docs/guides/design.md",
     ".venv/bin/vabh design --params params/nominal.yaml"): (
        "tests/vabh/cli/test_design.py::"
        "test_design_as_the_guide_and_the_readme_write_it",),
    ("docs/guides/design.md",
     ".venv/bin/vabh design --params params/nominal.yaml --json"): (
        "tests/vabh/cli/test_design.py::"
        "test_design_as_the_guide_and_the_readme_write_it",),
    ("docs/guides/design.md",
     ".venv/bin/vabh design --params params/nominal.yaml --out out/design"): (
        "tests/vabh/cli/test_design.py::"
        "test_design_as_the_guide_and_the_readme_write_it",),
    ("docs/guides/microcontroller-export.md",
     ".venv/bin/vabh export --params params/nominal.yaml --format c --out out/export"): (
        "tests/vabh_core/control/test_export.py::"
        "test_the_guides_c_and_json_exports_as_written",),
    ("docs/guides/microcontroller-export.md",
     ".venv/bin/vabh export --params params/nominal.yaml --format json --out out/export"): (
        "tests/vabh_core/control/test_export.py::"
        "test_the_guides_c_and_json_exports_as_written",),
    ("docs/guides/microcontroller-export.md",
     ".venv/bin/vabh export --format c --float32 --out out/export32"): (
        "tests/vabh_core/control/test_export.py::"
        "test_float32_error_is_measured_and_warned",),
    ("docs/guides/microcontroller-export.md",
     ".venv/bin/vabh export --target cortex-m4f --out out/m4f"): (
        "tests/vabh_core/control/test_targets.py::"
        "test_vabh_export_target_reports_the_as_built_loop",),
    ("docs/guides/microcontroller-export.md",
     ".venv/bin/vabh export --target cortex-m7 --precision float32 --out out/m7f"): (
        "tests/vabh_core/control/test_targets.py::"
        "test_vabh_export_target_reports_the_as_built_loop",),
    ("README.md",
     ".venv/bin/vabh bench --loop rt --params params/nominal.yaml --out out/rt1"): (
        "tests/vabh_ros/test_vabh_rt.py::test_bench_rt_attenuation_is_the_one_sample_design",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh bench --loop rt --params params/nominal.yaml --out out/rt1"): (
        "tests/vabh_ros/test_vabh_rt.py::test_bench_rt_attenuation_is_the_one_sample_design",),
    ("docs/guides/identify.md",
     ".venv/bin/vabh simulate --params params/identify.yaml "
     "--schedule params/identify_schedule.yaml --out out/id"): (
        "tests/vabh_core/signals/test_identify.py::"
        "test_the_guides_recipe_as_written_identifies_and_designs_like_the_truth",),
    ("README.md", ".venv/bin/vabh identify out/id/bag --out out/id/identify"): (
        "tests/vabh_core/signals/test_identify.py::"
        "test_the_guides_recipe_as_written_identifies_and_designs_like_the_truth",),
    ("docs/guides/identify.md",
     ".venv/bin/vabh identify out/id/bag --out out/id/identify"): (
        "tests/vabh_core/signals/test_identify.py::"
        "test_the_guides_recipe_as_written_identifies_and_designs_like_the_truth",),
    ("docs/ros/two-hosts.md",
     ".venv/bin/vabh bench --topology two-hosts --link-down-at 1.0 --link-down-s 30 "
     "--link-timeout-s 5 --out out/cut"): (
        "tests/vabh_ros/rig/test_hosts.py::"
        "test_the_pages_cut_link_line_as_written_stops_and_names_the_plant_host",),
    ("docs/guides/identify.md",
     ".venv/bin/vabh identify daq_bag --force-topic /daq/force --acceleration-topic /daq/accel "
     "--sample-rate 51200 --band 5:1000 --out out/daq"): (
        "tests/vabh_core/signals/test_identify.py::"
        "test_the_guides_daq_line_as_written_identifies_the_plant_it_recorded",),
    ("docs/guides/identify.md",
     ".venv/bin/vabh design --params out/id/identify/plant.yaml"): (
        "tests/vabh_core/signals/test_identify.py::"
        "test_the_guides_recipe_as_written_identifies_and_designs_like_the_truth",),
    ("docs/guides/robust-and-optimize.md",
     ".venv/bin/vabh robust --params out/id/identify/plant.yaml "
     "--identified out/id/identify/identify.json --out out/robust_id"): (
        "tests/vabh_core/signals/test_identify.py::"
        "test_the_guides_recipe_as_written_identifies_and_designs_like_the_truth",),
    ("docs/guides/robust-and-optimize.md",
     ".venv/bin/vabh robust --params params/nominal.yaml --samples 1000 --out out/robust"): (
        "tests/vabh_core/workflows/test_robust.py::"
        "test_the_guides_nominal_run_and_its_worst_sample_as_written",),
    ("docs/guides/robust-and-optimize.md",
     ".venv/bin/vabh design --params out/robust/worst.yaml"): (
        "tests/vabh_core/workflows/test_robust.py::"
        "test_the_guides_nominal_run_and_its_worst_sample_as_written",),
    ("README.md", ".venv/bin/vabh watch --params params/nominal.yaml"): (
        "tests/vabh_ros/tools/test_watch.py::"
        "test_the_nominal_watch_line_as_written_shows_the_attenuation_one_period_after_a_set",),
    ("docs/guides/watch.md", ".venv/bin/vabh watch --params params/nominal.yaml"): (
        "tests/vabh_ros/tools/test_watch.py::"
        "test_the_nominal_watch_line_as_written_shows_the_attenuation_one_period_after_a_set",),
    ("docs/guides/watch.md", ".venv/bin/vabh bench --live --record-monitor --out out/live"): (
        "tests/vabh_ros/test_vabh_monitor.py::"
        "test_the_guides_live_bench_line_as_written_records_the_monitor_beside_the_analysis",),
    ("docs/guides/identify.md",
     ".venv/bin/vabh bench --params params/identify.yaml "
     "--schedule params/identify_schedule.yaml --out out/id_ros"): (
        "tests/vabh_ros/test_identify_ros.py::"
        "test_the_guides_identification_bench_line_as_written_is_its_simulate_line",),
    ("docs/guides/robust-and-optimize.md",
     ".venv/bin/vabh optimize --robust-samples 50 --out out/opt_robust"): (
        "tests/vabh_core/workflows/test_optimize.py::"
        "test_the_guides_robust_optimize_line_as_written_holds_every_constraint_on_50_plants",),
    ("docs/guides/robust-and-optimize.md",
     ".venv/bin/vabh optimize --params params/nominal.yaml --out out/opt"): (
        "tests/vabh_core/workflows/test_optimize.py::test_the_guides_optimize_lines_as_written",),
    ("docs/guides/robust-and-optimize.md",
     ".venv/bin/vabh design --params out/opt/optimum.yaml"): (
        "tests/vabh_core/workflows/test_optimize.py::test_the_guides_optimize_lines_as_written",),
    ("docs/guides/design.md",
     ".venv/bin/vabh optimize --params params/nominal.yaml --out out/opt"): (
        "tests/vabh_core/workflows/test_optimize.py::test_the_guides_optimize_lines_as_written",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh bench --loop rt --schedule params/sets_schedule.yaml --out out/rt2"): (
        "tests/vabh_ros/test_vabh_rt.py::test_bench_rt_equals_simulate_rt_and_lands_on_the_plan",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh simulate --loop rt --schedule params/sets_schedule.yaml --out out/rt_sim"): (
        "tests/vabh_core/workflows/test_analysis.py::"
        "test_simulate_rt_recipe_as_written_carries_its_params_and_analyzes_alone",
        "tests/vabh_ros/test_vabh_rt.py::test_bench_rt_equals_simulate_rt_and_lands_on_the_plan",),
    ("docs/guides/design.md", ".venv/bin/vabh paper --out out/paper"): (
        "tests/vabh_core/workflows/test_paper.py::test_paper_json_and_figures",),
    ("docs/guides/design.md",
     ".venv/bin/vabh study --param abh.length_m"): (
        "tests/vabh/cli/test_design.py::"
        "test_the_guides_delay_and_study_lines_as_written",),
    ("docs/guides/design.md",
     ".venv/bin/vabh study --param n_cb --values 5,10,20,40 --out out/study --json"): (
        "tests/vabh/cli/test_design.py::"
        "test_the_guides_delay_and_study_lines_as_written",),
    ("docs/guides/design.md",
     ".venv/bin/vabh study --param abh.youngs_modulus_pa --delay-s 1e-5"): (
        "tests/vabh/cli/test_design.py::"
        "test_the_guides_delay_and_study_lines_as_written",),
    ("docs/guides/design.md",
     ".venv/bin/vabh design --delay-s 1e-5 --out out/design_short"): (
        "tests/vabh/cli/test_design.py::"
        "test_the_guides_delay_and_study_lines_as_written",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh design --delay-s 1e-5"): (
        "tests/vabh/cli/test_design.py::"
        "test_the_guides_delay_and_study_lines_as_written",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh lifecycle get vabh_rt"): (
        "tests/vabh_ros/tools/test_lifecycle.py::"
        "test_the_guides_lifecycle_lines_as_written_say_what_the_node_waits_for",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh lifecycle set vabh_rt configure"): (
        "tests/vabh_ros/tools/test_lifecycle.py::"
        "test_the_guides_lifecycle_lines_as_written_say_what_the_node_waits_for",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh lifecycle set vabh_rt activate"): (
        "tests/vabh_ros/tools/test_lifecycle.py::"
        "test_the_guides_lifecycle_lines_as_written_say_what_the_node_waits_for",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh param set vabh_rt abh.length_m 2.0"): (
        "tests/vabh_ros/tools/test_lifecycle.py::"
        "test_the_guides_lifecycle_lines_as_written_say_what_the_node_waits_for",),
    ("docs/guides/hard-loop-and-daq-backend.md",
     ".venv/bin/vabh lifecycle set vabh_rt deactivate"): (
        "tests/vabh_ros/tools/test_lifecycle.py::"
        "test_the_guides_lifecycle_lines_as_written_say_what_the_node_waits_for",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh param list vabh_controller"): (
        "tests/vabh_ros/tools/test_param.py::test_param_list_get_set",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh param get vabh_controller n_cb"): (
        "tests/vabh_ros/tools/test_param.py::test_param_list_get_set",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh param set vabh_controller abh.length_m 2.0"): (
        "tests/vabh_ros/tools/test_param.py::test_param_list_get_set",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh param set vabh_controller abh.youngs_modulus_pa 2.1e+13"): (
        "tests/vabh_ros/tools/test_param.py::test_param_list_get_set",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh param set vabh_controller min_gain_margin_db 0"): (
        "tests/vabh_ros/tools/test_param.py::test_param_list_get_set",),
    ("README.md",
     ".venv/bin/vabh param set vabh_controller gain 0.5"): (
        "tests/vabh_ros/tools/test_param.py::test_param_list_get_set",),
    ("README.md",
     ".venv/bin/vabh param describe vabh_controller abh.length_m"): (
        "tests/vabh_ros/tools/test_param.py::test_param_list_get_set",),
    ("docs/guides/watch.md",
     ".venv/bin/vabh param set vabh_controller gain 0.5"): (
        "tests/vabh_ros/tools/test_param.py::test_param_list_get_set",),
    ("docs/guides/watch.md",
     ".venv/bin/vabh watch --params my.yaml --settle-s 1 --plot frf.png"): (
        "tests/vabh_ros/tools/test_watch.py::"
        "test_watch_in_tmux_follows_param_sets_and_matches_the_analysis",),
    ("docs/guides/watch.md", ".venv/bin/vabh watch --attach vabh_monitor"): (
        "tests/vabh_ros/tools/test_watch_screen.py::"
        "test_the_guides_attach_line_shows_a_monitor_node_of_its_own",),
    ("README.md",
     ".venv/bin/vabh simulate --schedule params/sets_schedule.yaml --out out/sim1"): (
        "tests/vabh_core/workflows/test_analysis.py::"
        "test_simulate_block_loop_recipe_as_written_is_the_rt_loop_at_one_block",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh simulate --schedule params/sets_schedule.yaml --out out/sim1"): (
        "tests/vabh_core/workflows/test_analysis.py::"
        "test_simulate_block_loop_recipe_as_written_is_the_rt_loop_at_one_block",
        "tests/vabh_ros/test_recipes.py::"
        "test_the_sets_schedule_bench_as_written_is_the_simulate_line_s_run"),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh bench --schedule params/sets_schedule.yaml --out out/bench3"): (
        "tests/vabh_ros/test_recipes.py::"
        "test_the_sets_schedule_bench_as_written_is_the_simulate_line_s_run",),
    ("docs/guides/robust-and-optimize.md",
     ".venv/bin/vabh bench --params out/opt/optimum.yaml --out out/opt_bench"): (
        "tests/vabh_core/workflows/test_optimize.py::test_the_guides_optimize_lines_as_written",),
    ("docs/ros/two-hosts.md",
     ".venv/bin/vabh bench --topology two-hosts --link-loss 10 --out out/loss10"): (
        "tests/vabh_ros/rig/test_hosts.py::"
        "test_the_pages_link_fault_lines_as_written_record_the_discrete_loop",),
    ("docs/ros/two-hosts.md",
     ".venv/bin/vabh bench --topology two-hosts --link-rate 10M --out out/slow"): (
        "tests/vabh_ros/rig/test_hosts.py::"
        "test_the_pages_link_fault_lines_as_written_record_the_discrete_loop",),
    ("docs/ros/two-hosts.md",
     ".venv/bin/vabh bench --topology two-hosts --link-down-at 1.0 --link-down-s 2 "
     "--out out/down"): (
        "tests/vabh_ros/rig/test_hosts.py::"
        "test_the_pages_link_fault_lines_as_written_record_the_discrete_loop",),
    ("README.md",
     ".venv/bin/vabh analyze bags/nominal_off_on --params bags/short_multisine.yaml "
     "--out out/shipped"): (
        "tests/vabh_core/workflows/test_analysis.py::"
        "test_shipped_bag_recipe_ends_with_attenuation_and_without_params_says_what_is_missing",),
    ("README.md", ".venv/bin/vabh bench --params params/nominal.yaml --out out/bench1"): (
        "tests/vabh_ros/test_recipes.py::"
        "test_the_nominal_bench_as_written_is_the_discrete_loop_and_lands_on_its_plan",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh bench --params params/nominal.yaml --out out/bench1"): (
        "tests/vabh_ros/test_recipes.py::"
        "test_the_nominal_bench_as_written_is_the_discrete_loop_and_lands_on_its_plan",),
    ("README.md", ".venv/bin/vabh analyze out/bench1/bag --out out/analysis"): (
        "tests/vabh_ros/test_recipes.py::"
        "test_the_analyze_lines_of_its_bag_as_written_give_the_benchs_figures",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh analyze out/bench1/bag --params params/nominal.yaml --out out/analysis"): (
        "tests/vabh_ros/test_recipes.py::"
        "test_the_analyze_lines_of_its_bag_as_written_give_the_benchs_figures",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh bench --params params/nominal.yaml --out out/bench2 --composed"): (
        "tests/vabh_ros/test_recipes.py::test_the_composed_line_as_written_records_the_same_bag",),
    ("docs/guides/bench-and-simulate.md",
     ".venv/bin/vabh replay out/bench1/bag --topics acceleration --rate 0 --lockstep "
     "control_force --from-sample 1100000 --out out/echo"): (
        "tests/vabh_ros/test_recipes.py::test_the_replay_block_as_written_answers_as_recorded",),
    ("docs/guides/bench-and-simulate.md", ".venv/bin/vabh analyze out/echo"): (
        "tests/vabh_ros/test_recipes.py::test_the_replay_block_as_written_answers_as_recorded",),
    ("docs/ros/nodes-by-hand.md",
     ".venv/bin/vabh analyze out/hand1/bag --out out/hand1/analysis"): (
        "tests/vabh_ros/test_recipes.py::"
        "test_readme_by_hand_recipe_as_written_ends_with_attenuation",
        "tests/vabh_ros/test_recipes.py::"
        "test_the_by_hand_block_on_a_short_run_is_the_discrete_loop"),
}


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _split(text: str) -> tuple[list[str], list[tuple[str, str]]]:
    """The lines of ``text`` outside fenced blocks, and each block's (language, body)."""
    prose, blocks, lang, body = [], [], None, []
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            if lang is None:
                lang, body = line.strip()[3:].strip(), []
            else:
                blocks.append((lang, "\n".join(body)))
                lang = None
        elif lang is None:
            prose.append(line)
        else:
            body.append(line)
    return prose, blocks


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = heading.lstrip("#").strip().lower()
    return "".join(c for c in text if c.isalnum() or c in " -_").replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    prose, _ = _split(path.read_text())
    return {_slug(line) for line in prose if re.match(r"#+ ", line)}


def _links() -> list[tuple[str, str]]:
    out = []
    for page in PAGES:
        prose, _ = _split(page.read_text())
        for line in prose:
            line = re.sub(r"`[^`]*`", "", line)  # code spans hold no links
            out += [(_rel(page), target) for target in LINK.findall(line)]
    return out


@pytest.mark.parametrize(("page", "target"), _links(), ids=lambda x: x)
def test_every_relative_link_resolves(page, target):
    if re.match(r"[a-z]+:", target):  # http(s), mailto: not ours to check
        return
    path, _, anchor = target.partition("#")
    dest = (ROOT / page).parent / path if path else ROOT / page
    assert dest.resolve().exists(), f"{page}: link {target} names no file"
    assert ROOT in dest.resolve().parents, f"{page}: {target} leaves the repository"
    if anchor and dest.suffix == ".md":
        assert anchor in _anchors(dest), f"{page}: link {target}: no heading #{anchor} there"


def _commands() -> list[tuple[str, str, list[str]]]:
    """(page, command, argv) of every `vabh` command line in a shell block of a page:
    continuation lines joined, the comment dropped, cut at a shell operator."""
    out = []
    for page in PAGES:
        for lang, body in _split(page.read_text())[1]:
            if lang not in SHELLS:
                continue
            for line in re.sub(r"\\\n\s*", " ", body).splitlines():
                try:
                    words = shlex.split(line, comments=True)
                except ValueError:
                    continue
                for i, w in enumerate(words):
                    if w.endswith("bin/vabh") or (w == "vabh" and words[i - 1:i] == ["vabh_ros"]):
                        argv = words[i:]
                        cut = next((k for k, a in enumerate(argv) if a in ENDS), len(argv))
                        argv = argv[:cut]
                        out.append((_rel(page), " ".join(argv), argv))
                        break
    return out


COMMANDS = _commands()


def test_the_pages_show_vabh_commands():
    pages = {p for p, _, _ in COMMANDS}
    assert len(COMMANDS) > 60 and {"README.md", "docs/guides/design.md"} <= pages


def test_each_command_run_by_a_test_is_on_its_page_and_its_test_reads_that_page():
    shown = {(p, c) for p, c, _ in COMMANDS}
    for (page, command), test_ids in RUN_BY_TEST.items():
        assert (page, command) in shown, f"{page} no longer shows `{command}`: update RUN_BY_TEST"
        for test_id in test_ids:
            path, _, name = test_id.partition("::")
            source = (ROOT / path).read_text()
            defined = {n.name for n in ast.walk(ast.parse(source))
                       if isinstance(n, ast.FunctionDef)}
            assert name in defined, f"{test_id} does not exist"
            assert page in source.replace('" / "', "/").replace('ROOT / "', ""), \
                f"{test_id} does not read {page}"


def _synopsis(argv: list[str]) -> list[str]:
    """A synopsis line as one command: optional groups ``[...]`` taken, ``a|b`` as ``a``,
    ``...`` dropped, a placeholder in capitals (``N``) as 1."""
    out = []
    for word in argv:
        word = word.strip("[]")
        if word in ("...", ""):
            continue
        if "|" in word and not word.startswith("-"):
            word = word.split("|")[0]
        out.append("1" if re.fullmatch(r"[A-Z]", word) else word)
    return out


def _marked(decorators: list[ast.expr]) -> bool:
    return any(ast.unparse(d).startswith("pytest.mark.guides") for d in decorators)


def _guides_tier() -> set[str]:
    """Every test of tests/ marked ``pytest.mark.guides`` (``path::name``, path from
    tests/); a module's ``pytestmark`` of it is refused: each test says so itself."""
    out = set()
    for f in sorted((ROOT / "tests").rglob("test_*.py")):
        tree = ast.parse(f.read_text())
        assert not any(isinstance(n, ast.Assign) and "guides" in ast.unparse(n.value)
                       and "pytestmark" in ast.unparse(n.targets[0]) for n in tree.body), f
        out |= {f"{f.relative_to(ROOT / 'tests')}::{n.name}" for n in ast.walk(tree)
                if isinstance(n, ast.FunctionDef) and _marked(n.decorator_list)}
    return out


GUIDES = _guides_tier()


def in_guides_tier(test_id: str) -> bool:
    """Whether the test ``test_id`` (``tests/path::name``) is marked ``pytest.mark.guides``
    (run by ``make test-guides``, left out of ``make test``)."""
    return test_id.removeprefix("tests/") in GUIDES


# parsed here: the lines no test runs, and those only the guides tier runs
OTHERS = [(p, c, a) for p, c, a in COMMANDS
          if not any(not in_guides_tier(t) for t in RUN_BY_TEST.get((p, c), ()))]


def test_the_testing_page_names_each_test_of_the_guides_tier():
    """`make test` leaves them out; the page's table names exactly them (its first
    column), with what holds their lines in `make test`."""
    page = (ROOT / "docs" / "dev" / "testing.md").read_text()
    table = page[page.index("## The guides tier"):].split("\n## ")[0]
    named = {m.group(1) for m in re.finditer(r"^\| `([^`]+)`", table, re.M)}
    assert named == GUIDES != set(), named ^ GUIDES


@pytest.mark.parametrize(("page", "command", "argv"), OTHERS,
                         ids=[f"{p}:{c}" for p, c, _ in OTHERS])
def test_every_other_command_parses(page, command, argv):
    """Not run here (a bench, a cluster, a node to reach) or only by the guides tier:
    `vabh`'s own parser takes it as written (a synopsis with its optional groups in)."""
    try:
        build_parser().parse_args(_synopsis(argv[1:]))
    except SystemExit as e:
        pytest.fail(f"{page}: `{command}` does not parse (exit {e.code})")


def test_no_page_runs_a_bare_vabh():
    """`make setup` installs the command in .venv/bin, not on PATH: a line that starts
    with a bare `vabh` fails for a new user as written."""
    bare = [(_rel(p), ln) for p in PAGES for lang, b in _split(p.read_text())[1]
            if lang in SHELLS for ln in b.splitlines() if ln.lstrip().startswith("vabh ")]
    assert not bare, bare


def test_the_readme_is_short_and_starts_with_the_two_commands():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    first = text.index("```")
    assert text.index("make demo") > first and text.index("make test") > first
    assert text.index("make test") < text.index("\n## ")


def test_the_architecture_page_maps_every_layer_and_module():
    page = (ROOT / "docs" / "dev" / "architecture.md").read_text()
    assert "tests/vabh_core/test_layers.py" in page
    for layer in vabh_core.__all__:
        mod = __import__(f"vabh_core.{layer}", fromlist=["__all__"])
        modules = getattr(mod, "__all__", []) if hasattr(mod, "__path__") else []
        for name in [layer, *modules]:
            assert f"`{name}`" in page, f"docs/dev/architecture.md does not name {name}"


def test_the_guide_s_daq_backend_builds_as_written_against_the_loop_s_header(tmp_path):
    """docs/guides/hard-loop-and-daq-backend.md: its C backend and its cc line, as written,
    against vabh_core/rt's header (the card's own calls and gains stubbed: they are the
    reader's); the library exports the symbol the loop looks up."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    page = ROOT / "docs" / "guides" / "hard-loop-and-daq-backend.md"
    blocks = _split(page.read_text())[1]
    source = next(b for lang, b in blocks if lang == "c")
    line = next(ln for lang, b in blocks if lang in SHELLS for ln in b.splitlines()
                if ln.startswith("cc "))
    (tmp_path / "my_daq.c").write_text(source + "\n")
    (tmp_path / "card.h").write_text("double read_adc_volts(void);\nvoid write_dac_volts(double);\n"
                                     "#define SENSITIVITY 1.0\n#define FORCE_GAIN 1.0\n")
    (tmp_path / "vabh_core").symlink_to(ROOT / "vabh_core")
    argv = [*shlex.split(line), "-include", "card.h", "-Werror=implicit-function-declaration",
            "-Werror=incompatible-pointer-types"]
    r = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lib = tmp_path / argv[argv.index("-o") + 1]
    symbols = subprocess.run(["nm", "-D", "--defined-only", lib], capture_output=True,
                             text=True, check=True).stdout
    assert " T vabh_io_backend" in symbols
