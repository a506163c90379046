"""vabh design: its JSON report and files, a bad params file refused in one line."""

import json
import subprocess
import sys

import pytest

from vabh_core.model import indicators as ind

from ...conftest import ROOT, doc_command, run_doc_line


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


def test_the_guides_delay_and_study_lines_as_written(tmp_path):
    """docs/guides/design.md's study lines and its one-sample design, and the hard-loop
    guide's prediction, as written: each study row is the design at that value and delay."""
    from vabh_core import params
    from vabh_core.control.design import design, to_json

    page = "docs/guides/design.md"
    r = run_doc_line(page, "design --delay-s 1e-5 --out out/design_short", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    short = json.loads((tmp_path / "out" / "design_short" / "design.json").read_text())
    assert short["controller"]["loop_delay_s"] == pytest.approx(1e-5)
    assert short["controller"]["stable"]
    r = run_doc_line("docs/guides/hard-loop-and-daq-backend.md", "design --delay-s 1e-5",
                     cwd=tmp_path)
    assert r.returncode == 0 and "delay 1 sample (10 µs)" in r.stdout, r.stdout + r.stderr
    table = {tuple(ln.split()) for ln in r.stdout.splitlines()}
    for a in short["attenuation"]:  # the summary's table is the files' design
        assert (str(a["mode"]), f"{a['frequency_hz']:.2f}", f"{a['attenuation_db']:.2f}") \
            in table, a

    r = run_doc_line(page, "study --param n_cb --values 5,10,20,40 --out out/study --json",
                     cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = {row["value"]: row for row in json.loads(r.stdout)["values"]}
    assert sorted(rows) == [5, 10, 20, 40]
    for row in rows.values():  # stable at 200 µs exactly when it stays so beyond 200 µs
        assert row["stable"] == (row["max_stable_delay_s"] >= 2e-4), row
    nominal = to_json(design(params.load(ROOT / "params" / "nominal.yaml"), delay_search=False))
    assert [a["attenuation_db"] for a in rows[20]["attenuation"]] == pytest.approx(
        [a["attenuation_db"] for a in nominal["attenuation"]], abs=1e-9)

    r = run_doc_line(page, "study --param abh.youngs_modulus_pa --delay-s 1e-5", cwd=tmp_path)
    assert r.returncode == 0 and "at a loop delay of 10 µs" in r.stdout, r.stderr
    nominal_row = next(ln for ln in r.stdout.splitlines() if "2.1e+11" in ln)
    after = r.stdout.splitlines()[r.stdout.splitlines().index(nominal_row) + 1]
    assert after.split(", ")[0].strip() == \
        f"attenuation {short['attenuation'][0]['attenuation_db']:.1f} dB at " \
        f"{short['attenuation'][0]['frequency_hz']:.1f} Hz"
    r = run_doc_line(page, "study --param abh.length_m ", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "study" / "study_abh.length_m_200us.png").exists()
    assert r.stdout.count("f_cut") == 3  # the paper's three lengths
