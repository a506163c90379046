"""`vabh param` against a running controller; `vabh simulate` against the bench."""

import sys
import time

import numpy as np

from vabh_core.records import bags

from ...conftest import doc_line, run_doc_line
from ..conftest import ROOT, configurations, run_cli, started

GUIDE = "docs/guides/bench-and-simulate.md"


def test_param_list_get_set(small_params, tmp_path):
    """With the guide's lines (and the README's) as written, against a running controller
    of the nominal VABH."""
    def doc(*words: str, page: str = GUIDE):
        return run_doc_line(page, *words, cwd=tmp_path, timeout=120)

    with started([sys.executable, "-m", "vabh_ros.vabh_controller", "--ros-args",
                  "--params-file", str(small_params)], tmp_path / "ctrl.log"):
        deadline = time.monotonic() + 60
        while True:
            r = doc("param list vabh_controller")
            if r.returncode == 0 or time.monotonic() > deadline:
                break
        assert r.returncode == 0, r.stderr
        assert "abh.length_m" in r.stdout.split() and "n_cb" in r.stdout.split()
        r = doc("param get vabh_controller n_cb")
        assert r.stdout.strip() == "20"
        r = run_cli("param", "set", "vabh_controller", "f_lp_hz", "60000")
        assert r.returncode == 1 and "Nyquist" in r.stdout  # converted, then refused
        assert "60000 converted to 60000.0 (double)" in r.stdout
        r = run_cli("param", "set", "vabh_controller", "f_lp_hz", "900")
        assert r.returncode == 0 and "converted" in r.stdout, r.stdout + r.stderr
        assert run_cli("param", "get", "vabh_controller", "f_lp_hz").stdout.strip() == "900.0"
        r = run_cli("param", "set", "vabh_controller", "n_cb", "2.5")
        assert r.returncode == 1 and "converted" not in r.stdout  # not exact: the node refuses
        r = run_cli("param", "set", "vabh_controller", "f_lp_hz_typo", "900")
        assert r.returncode == 1 and "has no parameter 'f_lp_hz_typo'" in r.stderr
        assert "did you mean f_lp_hz?" in r.stderr
        r = doc("param describe vabh_controller abh.length_m", page="README.md")
        assert r.returncode == 0, r.stderr
        assert "type: double" in r.stdout and "range: 0.001 .. 100" in r.stdout
        assert "virtual wedge length L_ABH [m]" in r.stdout
        r = run_cli("param", "set", "vabh_controller", "abh.damping_ratio", "nan")
        assert r.returncode == 1 and "nan" in r.stdout  # the descriptor range refuses NaN
        # (10 modes leave 1.9 dB of gain margin at 900 Hz: refused by min_gain_margin_db)
        r = run_cli("param", "set", "vabh_controller", "n_cb", "30")
        assert r.returncode == 0, r.stdout + r.stderr
        assert run_cli("param", "get", "vabh_controller", "n_cb").stdout.strip() == "30"
        # said as the params file says it: range and type in the loader's words, a near
        # miss named, an unknown node at once with the nodes seen, an unstable refusal
        # with the settings it was computed for
        r = run_cli("param", "set", "vabh_controller", "abh.length_m", "-1")
        assert r.returncode == 1
        assert "refused: abh.length_m: -1.0 is below the minimum 0.001 m" in r.stdout
        r = run_cli("param", "set", "vabh_controller", "abh.length_m", "abc")
        assert r.returncode == 1 and "expected a number, got 'abc'" in r.stdout
        assert "Type." not in r.stdout  # not rclpy's raw text
        r = run_cli("param", "get", "vabh_controller", "abh.lenght_m")
        assert r.returncode == 1 and "did you mean abh.length_m?" in r.stderr
        t = time.monotonic()
        r = run_cli("param", "list", "vabh_controler")
        print(f"unknown node reported in {time.monotonic() - t:.1f} s")
        assert r.returncode == 2 and "no node vabh_controler" in r.stderr
        assert "did you mean vabh_controller?" in r.stderr and "Traceback" not in r.stderr
        assert run_cli("param", "set", "vabh_controller", "n_cb", "20").returncode == 0
        assert run_cli("param", "set", "vabh_controller", "f_lp_hz", "800.0").returncode == 0
        # the guide's two refusals from the nominal configuration, each as it says
        r = doc("param set vabh_controller abh.length_m 2.0")
        said = doc_line(GUIDE, "param set vabh_controller abh.length_m 2.0")
        text = (ROOT / GUIDE).read_text()
        shown = text[text.index(said) + len(said):].split("\n.venv")[0]
        shown = " ".join(ln.strip("# ") for ln in shown.strip().splitlines()).split(" ...")[0]
        assert r.returncode == 1 and " ".join(r.stdout.split()).startswith(shown), \
            (shown, r.stdout)
        r = doc("param set vabh_controller abh.youngs_modulus_pa 2.1e+13")
        assert r.returncode == 1 and r.stdout.startswith("refused: closed loop unstable")
        assert "asked: abh.youngs_modulus_pa=2.1e+13; with abh.length_m=1" in r.stdout
        assert "n_cb=20" in r.stdout and "f_lp_hz=800" in r.stdout and "gain=1" in r.stdout
        assert run_cli("param", "get", "vabh_controller", "abh.length_m").stdout.strip() \
            == "1.0"  # both refused: the nominal runs on
        r = doc("param set vabh_controller min_gain_margin_db 0")
        assert r.returncode == 0, r.stdout + r.stderr
        assert run_cli("param", "get", "vabh_controller",
                       "min_gain_margin_db").stdout.strip() == "0.0"
        for page in ("README.md", "docs/guides/watch.md"):
            r = doc("param set vabh_controller gain 0.5", page=page)
            assert r.returncode == 0 and r.stdout.strip() == "set", r.stdout + r.stderr
        assert run_cli("param", "get", "vabh_controller", "gain").stdout.strip() == "0.5"


def test_replay_with_nothing_listening_says_so(tmp_path):
    bag = ROOT / "bags" / "nominal_off_on"
    r = run_cli("replay", str(bag), "--topics", "acceleration", "--lockstep", "control_force",
                "--rate", "0", "--wait-s", "2")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[0].startswith("replay: waiting up to 2 s for a subscriber on acceleration "
                               "and a publisher of control_force")
    assert "nobody listened in 2 s: no subscriber on acceleration, no publisher of " \
           "control_force" in lines[-1]
    assert "network namespace" in lines[-1]


def test_simulate_bag_equals_bench_bag(separate_run, small_params, schedule_file, tmp_path):
    """12: the offline run writes the same samples as the nodes, bit for bit (every set
    landed on its planned sample)."""
    r = run_cli("simulate", "--params", str(small_params), "--schedule", str(schedule_file),
                "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    sim, ros = bags.read_run(tmp_path / "bag"), bags.read_run(separate_run["bag"])
    for topic in ("acceleration", "control_force"):
        assert np.array_equal(sim.signals[topic].data, ros.signals[topic].data)
    n = len(sim.signals["excitation"].data)
    assert np.array_equal(sim.signals["excitation"].data, ros.signals["excitation"].data[:n])
    assert configurations(sim) == configurations(ros)
