"""`vabh paper` and `vabh study` end to end: files written, physics visible."""

import json
import subprocess
import sys

import numpy as np
import pytest

from vabh_core.workflows import paper

from ...conftest import run_doc_line


def test_paper_json_and_figures(tmp_path):
    """docs/guides/design.md's line as written: its report printed, and in out/paper the
    figures, report.md and paper.json."""
    r = run_doc_line("docs/guides/design.md", "paper --out", cwd=tmp_path, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    out = tmp_path / "out" / "paper"
    j = json.loads((out / "paper.json").read_text())
    assert r.stdout.strip() == (out / "report.md").read_text().strip()
    assert j["feedback_equivalence_error"] < 1e-5  # as test_formulation (coarse mesh, 1.8e-6)
    fcut = j["cut_on_hz"]
    for name in ("full ABH", "VABH"):
        f = np.array(j["systems"][name]["frequency_hz"])
        xi = np.array(j["systems"][name]["damping_ratio"])
        # below f_cut the ABH hardly damps; above it the layer in the thin wedge does
        assert xi[f < fcut][0] < 0.5 * np.median(xi[f > fcut])
    no = np.array(j["systems"]["no ABH"]["damping_ratio"])
    assert np.median(np.array(j["systems"]["full ABH"]["damping_ratio"])[2:]) > 2 * np.median(no)
    for png in ("fig7_frf.png", "fig8_reflection.png", "fig9_damping.png",
                "fig10_energy_ratio.png", "fig14_open_loop.png", "study_n_cb_200us.png",
                "study_n_cb_10us.png", "design/attenuation_vs_delay.png"):
        assert (out / png).stat().st_size > 1000
    report = (out / "report.md").read_text()
    assert "Parametric studies" in report
    q = {row["name"]: row for row in j["quantities"]}
    for mm in (10, 1000, 2000):  # f_cut of the paper's three lengths, eq. (5): 1 / L^2
        assert q[f"f_cut, L_ABH = {mm} mm"]["ours"] == pytest.approx(fcut / (mm / 1000) ** 2)
    # every figure the paper states, from vabh_core's table of them, ours beside it
    assert "[withheld]" not in report and len(j["quantities"]) == len(paper.PAPER)
    for row, fig in zip(j["quantities"], paper.PAPER, strict=True):
        assert row["name"] == fig.name and row["name"] in report
        assert row["paper"] == fig.value and row["printed"] in report
        if isinstance(row["ours"], float):  # the reported gap is that subtraction
            assert row["difference"] == pytest.approx(row["ours"] - row["paper"], abs=1e-15)
        else:  # no figure of ours: the reason, never a blank
            assert row["difference"] is None and len(row["ours"]) > 10
    # both delays: the short one lets the paper's stiff wedge run; the bench refuses it
    stiff = {k: j["studies"][k]["abh.youngs_modulus_pa"]["values"][2] for k in ("short", "bench")}
    assert stiff["short"]["stable"] and not stiff["bench"]["stable"]
    assert stiff["bench"]["max_stable_delay_s"] < 2e-4  # and says up to what delay it runs


def test_study_reports_unstable_values(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "study", "--param", "f_lp_hz",
                        "--values", "400,800,60000", "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, check=True)
    j = json.loads(r.stdout)
    assert [v["stable"] for v in j["values"]] == [True, True, False]
    assert "Nyquist" in j["values"][2]["reason"]


def test_paper_figures_are_quoted_as_printed():
    """Each of the paper's figures is its printed number (parsed to SI units), found in the
    paper's own words quoted beside it; a table's row gives one figure per column."""
    import re

    assert len(paper.PAPER) >= 80
    for fig in paper.PAPER:
        number, _, unit = fig.printed.partition(" ")
        assert re.search(rf"(?<![\d.]){re.escape(number)}(?![\d])", fig.quote), fig
        assert fig.value == pytest.approx(float(number) * paper._UNITS[unit][0])
    t3 = [f for f in paper.PAPER if f.where == "Table 3"]
    assert [f.value for f in t3[:7]] == [3, 17.4, 23.9, 15.9, 10.3, 10.3, 6.2]
    assert [f.value for f in t3[7:]] == [8, 17.1, 15.4, 11.8, 12.1, 9.7, 5.8]
    t2 = [f.value for f in paper.PAPER if f.key.startswith("plant_mode_hz")]
    assert t2 == [16.5, 31, 42.5, 81, 161.5, 249.5, 268, 311.5, 367, 408.5, 458]
    assert {f.printed for f in paper.PAPER if f.key.startswith("f_cut_hz:")} == \
        {"86 kHz", "8.6 Hz", "2.15 Hz"}
