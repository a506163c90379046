"""Faults and bad input with real nodes: the loop stays safe and says what happened."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
import rclpy.executors
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from vabh_msgs.msg import ControllerState, SignalBlock

from vabh_core import params
from vabh_core.control.controller import synthesize
from vabh_core.control.design import check
from vabh_core.control.loop import controller_filter, discretize_plant
from vabh_core.model.structures import experimental_plant
from vabh_core.records import bags
from vabh_ros.blocks import block
from vabh_ros.clients import parameters_answer
from vabh_ros.qos import BLOCK_QOS, BLOCK_SUB_QOS, STATE_QOS

from .conftest import ROOT, started


class Probe:
    """A test node that feeds the controller blocks and listens to what it says."""

    def __init__(self):
        rclpy.init()
        self.node = Node("fault_probe")
        self.ex = rclpy.executors.SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.pub = self.node.create_publisher(SignalBlock, "acceleration", BLOCK_QOS)
        self.forces: dict[int, np.ndarray] = {}
        self.states: list = []
        self.node.create_subscription(SignalBlock, "control_force", lambda m: self.forces.
                                      __setitem__(int(m.first_sample), np.array(m.data)),
                                      BLOCK_SUB_QOS)
        self.node.create_subscription(ControllerState, "controller_state", self.states.append,
                                      STATE_QOS)
        self.params = AsyncParameterClient(self.node, "vabh_controller")

    def spin_until(self, cond, timeout=30.0):
        end = time.monotonic() + timeout
        while not cond() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)
        return cond()

    def send(self, first, a, *, answered=True):
        self.pub.publish(block(first, 1e5, np.asarray(a, float)))
        if answered:
            assert self.spin_until(lambda: first in self.forces), f"no answer to {first}"
        return self.forces.get(first)

    def set(self, **values):
        fut = self.params.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        assert self.spin_until(fut.done)
        return fut.result().results[0]

    def close(self):
        self.node.destroy_node()
        rclpy.try_shutdown()


@pytest.fixture
def controller(small_params, tmp_path):
    doc = yaml.safe_load(small_params.read_text())
    doc["vabh_controller"]["ros__parameters"].update(enabled=True, watchdog_s=0.3)
    pf = tmp_path / "p.yaml"
    pf.write_text(yaml.safe_dump(doc))
    with started([sys.executable, "-m", "vabh_ros.vabh_controller", "--ros-args",
                  "--params-file", str(pf)], tmp_path / "ctrl.log") as p:
        probe = Probe()
        try:
            assert probe.spin_until(lambda: probe.pub.get_subscription_count() > 0
                                    and probe.params.services_are_ready(), 60)
            # as vabh's tools do: a read answered before the first set (common.answered)
            assert parameters_answer(probe.ex, probe.params)
            yield probe, params.load(pf)
        finally:
            probe.close()
    assert p.returncode == 0  # a clean stop on SIGINT


def test_input_faults_zero_force_reset_latch_and_recover(controller):
    probe, cfg = controller
    q = synthesize(cfg)
    rng = np.random.default_rng(0)
    a = [rng.standard_normal(20) for _ in range(6)]
    fresh = lambda x: -controller_filter(q).step(x)  # noqa: E731 - zero initial state
    assert np.array_equal(probe.send(0, a[0]), fresh(a[0]))
    bad = a[1].copy()
    bad[7] = np.nan
    assert np.array_equal(probe.send(20, bad), np.zeros(20))
    assert probe.spin_until(lambda: any("non-finite" in s.status for s in probe.states))
    # recovery rule: the next clean block starts again from zero state
    assert np.array_equal(probe.send(40, a[2]), fresh(a[2]))
    inf = a[3].copy()
    inf[0] = np.inf
    assert np.array_equal(probe.send(60, inf), np.zeros(20))
    huge = a[3] * 1e6  # beyond acceleration_limit_m_s2
    assert np.array_equal(probe.send(80, huge), np.zeros(20))
    # a gap restarts the filter; a duplicate is never answered nor merged
    assert np.array_equal(probe.send(200, a[4]), fresh(a[4]))
    probe.forces.pop(200)
    probe.send(200, a[5], answered=False)
    assert not probe.spin_until(lambda: 200 in probe.forces, timeout=1.0)
    assert all(np.all(np.isfinite(f)) for f in probe.forces.values())


def test_a_set_is_held_to_the_margin_bounds_and_0_turns_a_bound_off(controller):
    """The sets of docs/guides/bench-and-simulate.md over the parameter service: L_ABH = 2 m
    is refused by its margins
    (the reason is vabh_core's verdict: each margin, its value, bound and crossing), the
    stiff wedge as unstable, and the running controller is untouched; 0 turns a bound off,
    and a bound the running configuration misses is refused."""
    probe, cfg = controller
    pd = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    long = {"abh.length_m": 2.0}
    v = check(cfg.with_controller(**long), pd)[1]
    assert v.stable and v.violated == ("gain_margin", "delay_margin")
    r = probe.set(**long)
    assert not r.successful and r.reason.startswith(v.reason() + " (asked: abh.length_m=2;")
    r = probe.set(**{"abh.youngs_modulus_pa": 2.1e13})
    assert not r.successful and "closed loop unstable" in r.reason
    a = np.random.default_rng(1).standard_normal(20)
    assert np.array_equal(probe.send(0, a), -controller_filter(synthesize(cfg)).step(a))
    assert probe.set(min_gain_margin_db=0.0).successful
    r = probe.set(**long)  # the delay margin's bound alone now
    assert not r.successful and "min_delay_margin_s" in r.reason
    assert "min_gain_margin_db" not in r.reason
    assert probe.set(min_delay_margin_s=0.0).successful and probe.set(**long).successful
    r = probe.set(min_gain_margin_db=6.0)  # the wedge that runs keeps 0.23 dB
    assert not r.successful and "gain margin 0.233 dB" in r.reason, r.reason
    probe.send(20, a)
    assert probe.spin_until(lambda: any(s.config_id == 1 and json.loads(s.parameters)[
        "abh.length_m"] == 2.0 for s in probe.states))


def test_force_limit_saturates(controller):
    probe, cfg = controller
    assert probe.set(force_limit_n=1e-4).successful
    y = probe.send(0, 50 * np.ones(20))
    assert np.max(np.abs(y)) <= 1e-4 and np.max(np.abs(y)) == pytest.approx(1e-4)  # clipped
    r = probe.set(force_limit_n=float("nan"))
    assert not r.successful and "nan" in r.reason


def test_watchdog(controller):
    probe, _ = controller
    probe.send(0, np.zeros(20))
    assert probe.spin_until(lambda: any("watchdog" in s.status for s in probe.states), 5.0)


def test_divergence_guard_disables_a_loop_beyond_its_delay_margin(small_params, tmp_path):
    """Extra blocks of delay in the plant, two blocks beyond the largest stable delay."""
    from vabh_core.control.design import design
    from vabh_ros import rig

    cfg = params.load(small_params)
    k_max = design(cfg).max_stable_delay_samples
    extra = -(-(k_max - cfg.block_size) // cfg.block_size) + 2  # ceil, then two more blocks
    doc = yaml.safe_load(small_params.read_text())
    doc["plant_simulator"] = {"ros__parameters": {"extra_delay_blocks": extra}}
    pf = tmp_path / "p.yaml"
    pf.write_text(yaml.safe_dump(doc))
    sf = tmp_path / "s.yaml"
    # the guard trips within 0.1 s, the plant rings down to the excitation's level in the
    # 0.4 s after: 0.8 s holds both and the last 0.2 s to compare
    sf.write_text(yaml.safe_dump([{"name": "vabh", "set": {"enabled": True}, "settle_s": 0.0,
                                   "periods": 8}]))
    # composed: the guard is the point, not the processes (one process, less CPU)
    s = rig.run(pf, schedule_file=sf, out=tmp_path / "run", composed=True, progress=False,
                analyze=False)
    assert "error" not in s
    run = bags.read_run(s["bag"])
    off = [st for st in run.states if "diverging" in st.status]
    assert off and not off[0].enabled
    k = off[0].effective_from_sample
    f = run.signals["control_force"].data
    assert np.all(f[k:] == 0) and np.any(f[:k] != 0)
    a = run.signals["acceleration"].data
    assert np.all(np.isfinite(a)) and np.abs(a[-20000:]).max() < np.abs(a[:k]).max()


def test_bad_params_file_exits_naming_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant_simulator:\n  ros__parameters:\n    duration: 3.0\n")
    r = subprocess.run([sys.executable, "-m", "vabh_ros.plant_simulator", "--ros-args",
                        "--params-file", str(bad)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "duration" in r.stderr
    bad.write_text("vabh_controller:\n  ros__parameters:\n    f_lp_hz: -5.0\n")
    r = subprocess.run([sys.executable, "-m", "vabh_ros.vabh_controller", "--ros-args",
                        "--params-file", str(bad)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "f_lp_hz" in r.stderr


def _bench_proc(tmp_path, small_params, periods=60):
    sf = tmp_path / "s.yaml"
    sf.write_text(yaml.safe_dump([{"name": "vabh", "set": {"enabled": True}, "settle_s": 0.0,
                                   "periods": periods}]))
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "vabh.cli", "bench", "--params",
                          str(small_params), "--schedule", str(sf), "--out", str(out),
                          "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=ROOT)
    end = time.monotonic() + 90
    # running for real: the recorder has flushed a few hundred kB of blocks
    while time.monotonic() < end:
        files = list((out / "bag").glob("*.mcap"))
        if files and files[0].stat().st_size > 300_000:
            break
        time.sleep(0.2)
    return p, out


def _child_pid(out, module):
    r = subprocess.run(["pgrep", "-f", f"{module} --ros-args --params-file {out}/run_params"],
                       capture_output=True, text=True)
    return int(r.stdout.split()[0])


def test_node_death_stops_the_bench_and_keeps_the_bag(tmp_path, small_params):
    p, out = _bench_proc(tmp_path, small_params)
    import os

    os.kill(_child_pid(out, "vabh_ros.vabh_controller"), signal.SIGKILL)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 1
    assert "vabh_controller" in stderr and "-9" in stderr
    s = json.loads(stdout)
    assert s["exit_codes"]["vabh_controller"] == -9
    run = bags.read_run(s["bag"])
    assert len(run.signals["acceleration"].data) > 0 and not run.warnings
    _check_reported_against_bag(s, run, small_params, "failed")
    assert "node vabh_controller exited with code -9" in s["reason"]


def _check_reported_against_bag(s, run, params_file, status):
    """The figures of a run cut short are those of the bag, not of the plan."""
    fs = params.load(params_file).sample_rate_hz
    n = len(run.signals["acceleration"].data)
    assert s["status"] == status and s["samples"] == n and s["reached_from"] == "bag"
    assert s["simulated_s"] == n / fs and s["planned"]["samples"] > n
    assert abs(s["wall_real_time_factor"] - s["simulated_s"] / s["wall_s"]) < 1e-12  # one division
    assert f"at {s['simulated_s']:.3f} s simulated" in s["reason"]


def test_sigint_stops_cleanly_with_a_closed_bag(tmp_path, small_params):
    p, out = _bench_proc(tmp_path, small_params)
    p.send_signal(signal.SIGINT)
    stdout, _ = p.communicate(timeout=60)
    s = json.loads(stdout)
    assert s["events"].get("interrupted") and p.returncode == 130
    assert (out / "bag" / "metadata.yaml").exists()
    run = bags.read_run(out / "bag")
    assert not run.warnings and len(run.signals["acceleration"].data) > 0
    _check_reported_against_bag(s, run, small_params, "interrupted")


def test_recorder_sigkill_leaves_a_readable_bag(tmp_path, small_params):
    p, out = _bench_proc(tmp_path, small_params)
    import os

    os.kill(_child_pid(out, "vabh_ros.bag_recorder"), signal.SIGKILL)
    p.communicate(timeout=60)
    run = bags.read_run(out / "bag")
    assert any("cut short" in w or "not closed" in w for w in run.warnings)
    acc = run.signals["acceleration"]
    assert len(acc.data) > 0 and not acc.gaps
