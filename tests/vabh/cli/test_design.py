"""vabh design: its JSON report and files, a bad params file refused in one line."""

import json
import subprocess
import sys

import pytest

from vabh_core.model import indicators as ind

from ...conftest import doc_command, run_doc_line


def test_design_as_the_guide_and_the_readme_write_it(tmp_path):
    """docs/guides/design.md's three `vabh design` lines as written: the summary, `--json`,
    `--out out/design` (the README shows the first and the last)."""
    page = "docs/guides/design.md"
    plain = "design --params params/nominal.yaml "
    r = run_doc_line(page, plain, "# summary", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = r.stdout
    r = run_doc_line(page, plain, "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["controller"]["stable"] and j["controller"]["order"] == 42
    assert j["controller"]["loop_delay_s"] == pytest.approx(2e-4)
    assert {"mode", "frequency_hz", "attenuation_db"} <= set(j["attenuation"][0])
    assert j["cut_on_hz"] == pytest.approx(ind.f_cut(0.006, 1.0, 210e9, 7800.0))
    r = run_doc_line(page, plain, "--out out/design", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out" / "design"
    ctrl = json.loads((out / "controller.json").read_text())
    assert len(ctrl["sections"]) == 21 and ctrl["sample_rate_hz"] == 100000.0
    assert (out / "frf.png").stat().st_size > 1000
    assert summary in r.stdout  # the same summary, then where the files went
    assert doc_command("README.md", plain, "# text") == doc_command(page, plain, "# summary")
    assert doc_command("README.md", plain, "--out") == doc_command(page, plain, "--out")


def test_design_of_a_bad_params_file_exits_2_naming_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    beam:\n      colour: red\n")
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "design", "--params", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "beam.colour" in r.stderr
