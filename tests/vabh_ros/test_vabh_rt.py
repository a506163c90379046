"""The hard loop over ROS 2: vabh_rt (a lifecycle node) supervising the C loop, with the
recorder, as `vabh bench --loop rt` runs it and as a user drives it."""

import json
import shlex
import signal
import subprocess
import sys
import time

import numpy as np
import yaml

from vabh_core import params
from vabh_core.model.structures import experimental_plant
from vabh_core.records import bags
from vabh_core.workflows.schedule import load_schedule, segment_samples

from ..conftest import doc_line, run_doc_line
from .conftest import ROOT, run_cli, started

BIN = __import__("pathlib").Path(sys.executable).parent
def test_bench_rt_equals_simulate_rt_and_lands_on_the_plan(tmp_path):
    """docs/guides/hard-loop-and-daq-backend.md's `vabh bench --loop rt --schedule
    params/sets_schedule.yaml` and its "same run, no ROS" `vabh simulate --loop rt`, as
    written: the runtime sets land on their planned samples, nothing is dropped, and the
    two bags are equal sample for sample."""
    page = "docs/guides/hard-loop-and-daq-backend.md"
    for words in (("bench --loop rt --schedule",), ("simulate --loop rt --schedule",)):
        r = run_doc_line(page, *words, cwd=tmp_path, timeout=900)
        assert r.returncode == 0, (words, r.stdout[-2000:], r.stderr[-2000:])
    s = json.loads((tmp_path / "out" / "rt2" / "bench.json").read_text())
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    plan = load_schedule(ROOT / "params" / "sets_schedule.yaml", cfg)
    starts = np.cumsum([0] + [segment_samples(seg, cfg) for seg in plan]).tolist()
    assert s["loop"] == "rt" and s["loop_delay_samples"] == 1 and s["pace"] == "free"
    assert s["status"] == "completed" and s["samples"] == s["planned"]["samples"] == starts[-1]
    sets = s["events"]["sets"]
    assert len(sets) == len(plan) - 1
    for e in sets:
        assert e["accepted"] and e["effective_from_sample"] == e["planned_sample"]
    assert s["loop_stats"]["samples"] == starts[-1] and s["loop_stats"]["ring_drops"] == 0
    ros = bags.read_run(tmp_path / "out" / "rt2" / "bag")
    sim = bags.read_run(tmp_path / "out" / "rt_sim" / "bag")
    assert [x.effective_from_sample for x in ros.states] == starts[:-1]
    assert [x.effective_from_sample for x in sim.states] == starts[:-1]
    for t in ("excitation", "acceleration", "control_force"):
        a, b = ros.signals[t], sim.signals[t]
        assert a.first_sample == 0 and not a.gaps and a.duplicates == 0
        ref = b.data
        # the same C loop on both sides: equal to the last bit, bound as the issue asks
        assert np.max(np.abs(a.data - ref)) <= 1e-9 * np.sqrt(np.mean(ref**2)), t
    assert ros.loop_delay_samples == 1


def test_bench_rt_in_q31_equals_simulate_bit_for_bit(small_params, tmp_path):
    """`--arithmetic q31`: the hard loop runs the microcontroller's arithmetic (the
    coupled form in fixed point, as `vabh export --target cortex-m3` runs it), over ROS as
    offline, equal to the last bit with a change of design mid-run; not the float64
    loop's force, within q31's error of it."""
    sched = tmp_path / "s.yaml"
    sched.write_text(yaml.safe_dump([
        {"name": "vabh", "set": {"enabled": True}, "settle_s": 0.0, "periods": 2},
        {"name": "longer", "set": {"abh.length_m": 2.0}, "settle_s": 0.0, "periods": 1}]))
    common = ["--loop", "rt", "--params", str(small_params), "--schedule", str(sched),
              "--json"]
    r = run_cli("bench", *common, "--arithmetic", "q31", "--out", str(tmp_path / "run"),
                "--no-analyze", timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["arithmetic"] == "q31" and s["status"] == "completed"
    assert [e["effective_from_sample"] for e in s["events"]["sets"]] == [20000]
    for arith in ("q31", "float64"):
        r = run_cli("simulate", *common, "--arithmetic", arith, "--out",
                    str(tmp_path / arith))
        assert r.returncode == 0, r.stderr[-3000:]
    ros = bags.read_run(tmp_path / "run" / "bag")
    sim, f64 = (bags.read_run(tmp_path / a / "bag") for a in ("q31", "float64"))
    assert [x.effective_from_sample for x in ros.states] == [0, 20000]
    for t in ("excitation", "acceleration", "control_force"):
        assert not ros.signals[t].gaps and np.array_equal(ros.signals[t].data,
                                                           sim.signals[t].data), t
    # q31's error is its rounding floor (full scale: twice the force limit): within 4x the
    # predicted rounding noise of each segment's controller (1.3x and 2.1x measured, the
    # loop's feedback colouring it; the second segment starts from zero state)
    from vabh_core.control import realization as rz
    from vabh_core.control.controller import synthesize
    from vabh_core.rt import hardloop

    cfg = params.load(small_params)
    safety = hardloop.safety_of(cfg.raw["vabh_controller"])
    a, b = ros.signals["control_force"].data, f64.signals["control_force"].data
    acc = f64.signals["acceleration"].data
    for (i, j), length in (((0, 20000), 1.0), ((20000, 30000), 2.0)):
        q = synthesize(cfg.with_controller(**{"abh.length_m": length}))
        pred = rz.predict(hardloop.realization_of(q, "q31", safety),
                          float(np.sqrt(np.mean(acc[i:j] ** 2))))
        err = float(np.sqrt(np.mean((a[i:j] - b[i:j]) ** 2)))
        assert 0 < err < 4 * pred.rounding_n, (length, err, pred.rounding_n)


def test_bench_rt_attenuation_is_the_one_sample_design(tmp_path):
    """The README's hard-loop line as written (the guide's too): params/nominal.yaml on
    the default schedule, measured against `vabh design --delay-s 1e-5` (the paper's
    real-time loop) on the multisine's 0.1 Hz lines."""
    readme = doc_line("README.md", "bench --loop rt --params params/nominal.yaml")
    guide = doc_line("docs/guides/hard-loop-and-daq-backend.md",
                     "bench --loop rt --params params/nominal.yaml")
    assert shlex.split(guide, comments=True) == shlex.split(readme, comments=True)
    r = run_doc_line("README.md", "bench --loop rt --params params/nominal.yaml", cwd=tmp_path,
                     timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    s = json.loads((tmp_path / "out" / "rt1" / "bench.json").read_text())
    assert s["status"] == "completed" and s["loop_delay_samples"] == 1
    assert [seg["enabled"] for seg in s["analysis"]["segments"]] == [False, True]
    att = s["analysis"]["segments"][1]["attenuation"]
    # the exact discrete loop at one sample of delay, on the same lines, in steady state:
    # the default schedule settles 1 s, and the 17 Hz mode (2.65 % damping, 1 / (ζω) =
    # 0.35 s) keeps e^-2.8 = 6 % of its start-up transient at the baseline's first sample
    # (0.08 dB here; every other mode within 0.01)
    for a in att:
        assert abs(a["attenuation_db"] - a["predicted_db"]) < (0.15 if a["mode"] == 1 else 0.03), a
    pf = ROOT / "params" / "nominal.yaml"
    line_hz = 1 / params.load(pf).excitation.period_s
    d = run_cli("design", "--params", str(pf), "--delay-s", "1e-5", "--json")
    design = json.loads(d.stdout)["attenuation"]
    plant = experimental_plant(params.load(pf))
    checked = 0
    for m in design:
        # the design's figure is the peak of the continuous response; lines 0.1 Hz apart
        # see it where one falls within a tenth of the mode's half-power band
        xi = plant.xi[np.argmin(np.abs(plant.frequency_hz - m["frequency_hz"]))]
        line = round(m["frequency_hz"] / line_hz) * line_hz
        if abs(line - m["frequency_hz"]) > 0.1 * 2 * xi * m["frequency_hz"]:
            continue
        a = min(att, key=lambda x: abs(x["frequency_hz"] - m["frequency_hz"]))
        if abs(a["frequency_hz"] - m["frequency_hz"]) > 1.0:
            continue  # no peak in the baseline to find (mode 7: 7.4 % damping)
        assert abs(a["attenuation_db"] - m["attenuation_db"]) < 0.2, (a, m)
        checked += 1
    assert checked >= 3


def _wait(cond, timeout_s=60.0):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end
        time.sleep(0.2)


# 5 messages/s: rclpy's default keeps the last 10, which a Python subscriber stalled for
# under 2 s still takes whole (at 20/s, one stalled 0.5 s under a loaded suite and lost two)
USER_SPM = 20000


def test_lifecycle_by_its_services_and_a_default_subscriber(small_params, tmp_path):
    """configure, activate, deactivate (the loop pauses), activate, cleanup, as a user does
    with `vabh lifecycle`; a user's monitor with rclpy's default QoS gets the blocks; a
    refused set leaves the running controller untouched."""
    mon = tmp_path / "mon.json"
    with started([sys.executable, str(ROOT / "tests" / "vabh_ros" / "user_nodes" / "monitor.py"),
                  str(mon), "--idle", "60"], tmp_path / "mon.log") as m, \
         started([str(BIN / "vabh_rt"), "--ros-args", "--params-file", str(small_params),
                  "-p", "autostart:=false", "-p", "wait_for_subscribers:=1",
                  "-p", "pace:=realtime", "-p", f"samples_per_message:={USER_SPM}"],
                 tmp_path / "rt.log"):
        _wait(lambda: run_cli("lifecycle", "get", "vabh_rt").stdout.startswith("unconfigured"))
        r = run_cli("lifecycle", "set", "vabh_rt", "configure")
        assert r.returncode == 0 and "now inactive" in r.stdout, r.stdout + r.stderr
        r = run_cli("lifecycle", "set", "vabh_rt", "activate")
        assert r.returncode == 0 and "now active" in r.stdout, r.stdout + r.stderr
        # refused at the loop's own delay: the gain beyond the 31.7 dB margin
        r = run_cli("param", "set", "vabh_rt", "gain", "50.0")
        assert r.returncode == 1 and "closed loop unstable" in r.stdout, r.stdout
        assert "1 sample (10 µs)" in r.stdout
        r = run_cli("param", "set", "vabh_rt", "abh.length_m", "1.5")
        assert r.returncode == 0, r.stdout + r.stderr
        time.sleep(1.0)
        r = run_cli("lifecycle", "set", "vabh_rt", "deactivate")
        assert r.returncode == 0 and "now inactive" in r.stdout
        r = run_cli("lifecycle", "set", "vabh_rt", "cleanup")
        assert r.returncode == 0 and "now unconfigured" in r.stdout
        m.send_signal(signal.SIGINT)
        m.wait(timeout=20)
    got = json.loads(mon.read_text())
    acc = got["blocks"]["acceleration"]
    assert len(acc) >= 10 and acc == list(range(0, USER_SPM * len(acc), USER_SPM))  # all
    assert got["counts"]["controller_state"] >= 2  # config 0, then the longer wedge
    log = (tmp_path / "rt.log").read_text()
    assert "configured: realtime pace" in log


def test_a_set_on_vabh_rt_is_held_to_the_margin_bounds_at_one_sample(small_params, tmp_path):
    """Through vabh_rt's parameter service (`vabh param`): gain 25 is stable at one sample
    but leaves 3.8 dB and 5.5 µs; refused with vabh_core's verdict at one sample, accepted
    once both bounds are 0. The node waits for a subscriber: configured, never started."""
    from vabh_core.control.design import check
    from vabh_core.control.loop import discretize_plant

    cfg = params.load(small_params)
    pd = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    v = check(cfg.with_controller(gain=25.0), pd, delay_samples=1)[1]
    assert v.stable and v.violated == ("gain_margin", "delay_margin")
    with started([str(BIN / "vabh_rt"), "--ros-args", "--params-file", str(small_params)],
                 tmp_path / "rt.log"):
        _wait(lambda: "configured:" in (tmp_path / "rt.log").read_text())
        _wait(lambda: run_cli("param", "get", "vabh_rt", "gain").returncode == 0)
        r = run_cli("param", "set", "vabh_rt", "gain", "25.0")
        assert r.returncode == 1 and f"refused: {v.reason()} (asked: gain=25;" in r.stdout, \
            r.stdout + r.stderr
        for name in ("min_gain_margin_db", "min_delay_margin_s"):
            r = run_cli("param", "set", "vabh_rt", name, "0.0")
            assert r.returncode == 0, r.stdout + r.stderr
        r = run_cli("param", "set", "vabh_rt", "gain", "25.0")
        assert r.returncode == 0, r.stdout + r.stderr


def test_supervisor_killed_stops_the_loop_and_the_bench_says_what_ran(small_params, tmp_path):
    sched = tmp_path / "s.yaml"
    sched.write_text(yaml.safe_dump([{"name": "on", "set": {"enabled": True}, "settle_s": 0.0,
                                      "periods": 400}]))
    p = subprocess.Popen([sys.executable, "-m", "vabh.cli", "bench", "--loop", "rt",
                          "--params", str(small_params), "--schedule", str(sched), "--out",
                          str(tmp_path / "run"), "--json"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    rtpid = None
    end = time.monotonic() + 120
    while rtpid is None and time.monotonic() < end:
        r = subprocess.run(["pgrep", "-f", f"vabh_ros.vabh_rt .*{tmp_path}"],
                           capture_output=True, text=True)
        files = list((tmp_path / "run" / "bag").glob("*.mcap"))
        if r.stdout.strip() and files and files[0].stat().st_size > 500_000:
            rtpid = int(r.stdout.split()[0])  # the loop has run a while, recorded
        time.sleep(0.2)
    assert rtpid is not None
    subprocess.run(["kill", "-9", str(rtpid)], check=True)
    out, err = p.communicate(timeout=180)
    s = json.loads(out.strip().splitlines()[-1])
    assert p.returncode == 1 and s["status"] == "failed"
    assert "node vabh_rt exited with code -9" in s["reason"]
    run = bags.read_run(tmp_path / "run" / "bag")  # closed and readable
    n = len(run.signals["acceleration"].data)
    assert 0 < n < s["planned"]["samples"] and s["samples"] == n
    gone = subprocess.run(["pgrep", "-f", f"vabh_ros.vabh_rt .*{tmp_path}"],
                          capture_output=True, text=True)
    assert not gone.stdout.strip()  # no orphan: the loop's thread died with its process


def test_a_backend_that_does_not_open_is_named(small_params, tmp_path):
    r = subprocess.run([str(BIN / "vabh_rt"), "--ros-args", "--params-file", str(small_params),
                        "-p", "backend:=/nonexistent/libdaq.so"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    assert "/nonexistent/libdaq.so: cannot load it" in r.stderr + r.stdout
    assert params.load(small_params)  # the params file stays valid for the block loop
