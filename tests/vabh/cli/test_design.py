"""vabh design: its JSON report and files, a bad params file refused in one line."""

import json
import subprocess
import sys

import pytest

from vabh_core.model import indicators as ind


def test_design_json_cli(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "design", "--params",
                        "params/nominal.yaml", "--json", "--out", str(tmp_path)],
                       capture_output=True, text=True, check=True)
    j = json.loads(r.stdout)
    assert j["controller"]["stable"] and j["controller"]["order"] == 42
    assert j["controller"]["loop_delay_s"] == pytest.approx(2e-4)
    assert {"mode", "frequency_hz", "attenuation_db"} <= set(j["attenuation"][0])
    assert j["cut_on_hz"] == pytest.approx(ind.f_cut(0.006, 1.0, 210e9, 7800.0))
    ctrl = json.loads((tmp_path / "controller.json").read_text())
    assert len(ctrl["sections"]) == 21 and ctrl["sample_rate_hz"] == 100000.0
    assert (tmp_path / "frf.png").stat().st_size > 1000


def test_design_of_a_bad_params_file_exits_2_naming_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    beam:\n      colour: red\n")
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "design", "--params", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "beam.colour" in r.stderr
