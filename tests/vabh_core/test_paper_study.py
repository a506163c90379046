"""`vabh paper` and `vabh study` end to end: files written, physics visible."""

import json
import subprocess
import sys

import numpy as np


def test_paper_json_and_figures(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "paper", "--out", str(tmp_path),
                        "--json"], capture_output=True, text=True, check=True)
    j = json.loads(r.stdout)
    assert j["feedback_equivalence_error"] < 1e-5
    fcut = j["cut_on_hz"]
    for name in ("full ABH", "VABH"):
        f = np.array(j["systems"][name]["frequency_hz"])
        xi = np.array(j["systems"][name]["damping_ratio"])
        # below f_cut the ABH hardly damps; above it the layer in the thin wedge does
        assert xi[f < fcut][0] < 0.5 * np.median(xi[f > fcut])
    no = np.array(j["systems"]["no ABH"]["damping_ratio"])
    assert np.median(np.array(j["systems"]["full ABH"]["damping_ratio"])[2:]) > 2 * np.median(no)
    for png in ("fig7_frf.png", "fig8_reflection.png", "fig9_damping.png",
                "fig10_energy_ratio.png", "fig14_open_loop.png", "study_n_cb.png"):
        assert (tmp_path / png).stat().st_size > 1000
    assert "Parametric studies" in (tmp_path / "report.md").read_text()


def test_study_reports_unstable_values(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "study", "--param", "f_lp_hz",
                        "--values", "400,800,60000", "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, check=True)
    j = json.loads(r.stdout)
    assert [v["stable"] for v in j["values"]] == [True, True, False]
    assert "Nyquist" in j["values"][2]["reason"]
