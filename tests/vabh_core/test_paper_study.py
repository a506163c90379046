"""`vabh paper` and `vabh study` end to end: files written, physics visible."""

import json
import subprocess
import sys

import numpy as np
import pytest


def test_paper_json_and_figures(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "paper", "--out", str(tmp_path),
                        "--json"], capture_output=True, text=True, check=True)
    j = json.loads(r.stdout)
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
        assert (tmp_path / png).stat().st_size > 1000
    report = (tmp_path / "report.md").read_text()
    assert "Parametric studies" in report
    q = {row["name"]: row for row in j["quantities"]}
    for mm in (10, 1000, 2000):  # f_cut of the paper's three lengths, eq. (5): 1 / L^2
        assert q[f"f_cut, L_ABH = {mm} mm"]["ours"] == pytest.approx(fcut / (mm / 1000) ** 2)
    for row in j["quantities"]:
        assert row["name"] in report
        if isinstance(row["paper"], float):  # printed by the paper: ours beside it, and the gap
            # the reported gap is that subtraction (JSON round-trips doubles)
            assert row["difference"] == pytest.approx(row["ours"] - row["paper"], abs=1e-15)
        else:
            assert row["paper"] == "[withheld]"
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
