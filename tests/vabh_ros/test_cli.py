"""`vabh param` against a running controller; `vabh simulate` against the bench."""

import sys
import time

import numpy as np

from vabh_core import bags

from .conftest import run_cli, started


def test_param_list_get_set(small_params, tmp_path):
    with started([sys.executable, "-m", "vabh_ros.vabh_controller", "--ros-args",
                  "--params-file", str(small_params)], tmp_path / "ctrl.log"):
        deadline = time.monotonic() + 60
        while True:
            r = run_cli("param", "list", "vabh_controller")
            if r.returncode == 0 or time.monotonic() > deadline:
                break
        assert r.returncode == 0, r.stderr
        assert "abh.length_m" in r.stdout.split() and "n_cb" in r.stdout.split()
        r = run_cli("param", "get", "vabh_controller", "n_cb")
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
        assert "abh.length_m" in r.stderr.split() and "n_cb" in r.stderr.split()
        r = run_cli("param", "describe", "vabh_controller", "abh.length_m")
        assert r.returncode == 0, r.stderr
        assert "type: double" in r.stdout and "range: 0.001 .. 100" in r.stdout
        assert "virtual wedge length L_ABH [m]" in r.stdout
        r = run_cli("param", "set", "vabh_controller", "abh.damping_ratio", "nan")
        assert r.returncode == 1 and "nan" in r.stdout  # the descriptor range refuses NaN
        r = run_cli("param", "set", "vabh_controller", "n_cb", "10")
        assert r.returncode == 0, r.stdout + r.stderr
        assert run_cli("param", "get", "vabh_controller", "n_cb").stdout.strip() == "10"


def test_simulate_bag_equals_bench_bag(separate_run, small_params, schedule_file, tmp_path):
    """12: the offline run writes the same samples as the nodes (same configurations)."""
    r = run_cli("simulate", "--params", str(small_params), "--schedule", str(schedule_file),
                "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    sim, ros = bags.read_run(tmp_path / "bag"), bags.read_run(separate_run["bag"])
    k = min(ros.states[1].effective_from_sample, sim.states[1].effective_from_sample)
    for topic in ("acceleration", "control_force", "excitation"):
        assert np.array_equal(sim.signals[topic].data[:k], ros.signals[topic].data[:k])
    assert [s.parameters for s in sim.states] == [s.parameters for s in ros.states]
