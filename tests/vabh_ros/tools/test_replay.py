"""Replay into a fresh controller; analysis of real bench bags; cut and foreign bags."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core import params
from vabh_core.model.structures import experimental_plant
from vabh_core.records import bags
from vabh_core.workflows import simulate
from vabh_core.workflows.analysis import analyze_bag, table
from vabh_core.workflows.schedule import load_schedule
from vabh_ros import rig
from vabh_ros.tools.replay import replay

from ..conftest import configurations


def test_replay_acceleration_into_fresh_controller(separate_run, small_params, tmp_path):
    run = bags.read_run(separate_run["bag"])
    # the nominal VABH, from zero state at its first sample, to the next configuration
    # (each once: a state published again, e.g. by the watchdog in a hold, is not one)
    (_, _, off), (_, lo, on), (_, hi, _) = configurations(run)[:3]
    assert on == {**off, "enabled": True}
    doc = yaml.safe_load(small_params.read_text())
    doc["vabh_controller"]["ros__parameters"]["enabled"] = True
    pf = tmp_path / "p.yaml"
    pf.write_text(yaml.safe_dump(doc))
    with open(tmp_path / "ctrl.log", "w") as log:
        ctrl = subprocess.Popen([sys.executable, "-m", "vabh_ros.vabh_controller", "--ros-args",
                                 "--params-file", str(pf)], stdout=log, stderr=log)
    try:
        r = replay(separate_run["bag"], topics=["acceleration"], rate=0, lockstep="control_force",
                   from_sample=lo, to_sample=hi, out=tmp_path / "echo", timeout_s=60)
    finally:
        ctrl.terminate()
        ctrl.wait(timeout=20)
    got = np.concatenate([r["answers"][s] for s in sorted(r["answers"])])
    want = run.signals["control_force"].data[lo:hi]
    assert len(got) == hi - lo and np.array_equal(got, want)
    echo = bags.read_run(tmp_path / "echo", require=("control_force",))
    assert np.array_equal(echo.signals["control_force"].data, want)
    assert r["compared"]["max_abs_difference"] == 0.0 and r["compared"]["samples"] == hi - lo
    # the echo is the run as recorded over those samples (the bag's own params, its
    # configurations, the recorded excitation and acceleration) with the fresh answers:
    # vabh analyze takes it with nothing else, and ends with the attenuation of the
    # configuration replayed (no configuration off in it: against the model's plant)
    assert echo.params == run.params and echo.params is not None
    for t in ("excitation", "acceleration"):
        assert np.array_equal(echo.signals[t].data[:hi - lo],
                              run.signals[t].data[lo - run.signals[t].first_sample:][:hi - lo])
    a = analyze_bag(tmp_path / "echo")
    seg = next(s for s in a["segments"] if s["start_sample"] >= lo)
    assert a["params_from"] == "recorded with the run" and a["baseline"] == "model"
    assert seg["attenuation"] or "0 whole periods" in seg["note"]


BASELINE_SETTLE_S = 2.0


def _closed_loop_settling(params_file: Path) -> float:
    """How long ``params_file``'s closed loop takes for a set's transient to decay as much
    as the plant's does in the baseline's ``BASELINE_SETTLE_S``: its slowest pole against
    the plant's slowest resonance below 500 Hz (79 Hz at 0.28 %: 0.72 s; the nominal VABH's
    slowest pole 0.53 s: 1.5 s), rounded up to 0.1 s. A set's transient starts from the
    loop's previous steady state, up to |P / T| times the attenuated one it is measured
    against, so the rule is checked, not derived: `vabh simulate` of this schedule gives
    the same attenuation errors to 1e-3 dB as one settling 2 s after each set."""
    from vabh_core.control.design import design

    cfg = params.load(params_file)
    d = design(cfg, delay_search=False)
    assert d.max_pole_magnitude < 1, d.max_pole_magnitude
    low = d.plant.frequency_hz < 500
    tau_plant = float(np.max(1 / (d.plant.xi[low] * d.plant.omega[low])))
    tau_loop = -1 / (cfg.sample_rate_hz * np.log(d.max_pole_magnitude))
    return float(np.ceil(10 * BASELINE_SETTLE_S * tau_loop / tau_plant) / 10)  # YAML: a float


@pytest.fixture(scope="session")
def long_run(tmp_path_factory, small_params, optimum):
    """Baseline, settled (2 s), then the nominal VABH, over 4 multisine periods each; then
    `vabh optimize`'s optimum set at runtime, over 2 periods; each set settled until its
    transient has decayed as much as the baseline's in 2 s (:func:`_closed_loop_settling`).
    One run for all: the baseline is the same plant. Noise off. The nodes composed in one
    process: the analysis is the point here, and the composed bench's samples are the
    separate processes' (tests/vabh_ros/rig/test_runs.py), for less CPU (measured with
    its first test: 60 against 109 CPU-s)."""
    out, j = optimum
    sched = tmp_path_factory.mktemp("long") / "s.yaml"
    sched.write_text(yaml.safe_dump([
        {"name": "plant", "set": {"enabled": False}, "settle_s": BASELINE_SETTLE_S,
         "periods": 4},
        {"name": "vabh", "set": {"enabled": True},
         "settle_s": _closed_loop_settling(small_params), "periods": 4},
        {"name": "optimum", "set": dict(j["optimum"]["values"]),
         "settle_s": _closed_loop_settling(out / "optimum.yaml"), "periods": 2}]))
    run_out = tmp_path_factory.mktemp("long_run")
    s = rig.run(small_params, schedule_file=sched, out=run_out, composed=True, progress=False,
                analyze=False)
    assert "error" not in s, s
    return s


# Measured against predicted attenuation, noise-free: the estimate is exact on the lines
# but a resonance's attenuation is read on the 10 Hz line grid, where the prediction is
# evaluated on the same lines; what is left is the transient that the settling leaves
# (e^-(2 pi f xi t): 0.28 % at 79 Hz after 2 s gives 6 % of a line's amplitude in the worst
# case, 0.5 dB; each set is settled as long as its slowest pole takes to decay as much).
ATTENUATION_DB = 0.5


def test_analysis_recovers_predicted_attenuation(long_run, small_params, tmp_path):
    run = bags.read_run(long_run["bag"])
    r = analyze_bag(long_run["bag"], out=tmp_path, cfg=params.load(small_params), run=run)
    assert r["settle_from"] == "recorded with the run"
    assert [s["settle_s"] for s in r["segments"]] == \
        [seg["settle_s"] for seg in run.schedule]  # each segment its own
    seg = [s for s in r["segments"] if s["attenuation"]]
    assert len(seg) == 2 and seg[0]["periods"] == 4  # the nominal VABH, then the optimum
    att = seg[0]["attenuation"]
    _check_resonances_found(att, small_params)
    for a in att:
        assert abs(a["attenuation_db"] - a["predicted_db"]) < ATTENUATION_DB, a
    assert (tmp_path / "frf.png").exists() and (tmp_path / "report.md").exists()


def _cut_copy(bag: str, tmp_path: Path, fraction: float) -> Path:
    """A copy of ``bag`` as a recorder killed mid-run leaves it: no metadata.yaml, its
    MCAP file cut after ``fraction`` of its bytes."""
    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    (cut / "metadata.yaml").unlink()
    mcap = next(cut.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * fraction)])
    return cut


def test_cut_bag_reads_to_last_whole_message(long_run, tmp_path):
    cut = _cut_copy(long_run["bag"], tmp_path, 1 / 3)
    full = bags.read_run(long_run["bag"])
    run = bags.read_run(cut)
    assert any("cut short" in w for w in run.warnings)
    a = run.signals["acceleration"].data
    assert 0 < len(a) < len(full.signals["acceleration"].data)
    assert np.array_equal(a, full.signals["acceleration"].data[: len(a)])


def test_foreign_bag_names_what_is_missing(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    w = Writer(tmp_path / "foreign", version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conn = w.add_connection("acceleration", "std_msgs/msg/Float64", typestore=ts)
    w.write(conn, 1, ts.serialize_cdr(ts.types["std_msgs/msg/Float64"](data=1.0),
                                      "std_msgs/msg/Float64"))
    w.close()
    with pytest.raises(bags.BagError, match="missing topic.*excitation"):
        bags.read_run(tmp_path / "foreign")
    with pytest.raises(bags.BagError, match="acceleration has type std_msgs/msg/Float64"):
        bags.read_run(tmp_path / "foreign", require=("acceleration",))


def _noisy(small_params: Path, tmp_path: Path) -> Path:
    doc = yaml.safe_load(small_params.read_text())
    doc["plant_simulator"] = {"ros__parameters": {"sensor_noise_m_s2": 0.02, "noise_seed": 7,
                                                  "measure_force": True,
                                                  "force_noise_n": 0.01}}
    pf = tmp_path / "p.yaml"
    pf.write_text(yaml.safe_dump(doc))
    return pf


def _schedule(tmp_path: Path, settle_s: float, periods: int) -> Path:
    sched = tmp_path / "s.yaml"
    sched.write_text(yaml.safe_dump([
        {"name": "plant", "set": {"enabled": False}, "settle_s": settle_s, "periods": periods},
        {"name": "vabh", "set": {"enabled": True}, "settle_s": settle_s, "periods": periods}]))
    return sched


def test_the_plant_nodes_sensor_noise_is_the_simulated_one(small_params, tmp_path):
    """Over ROS the plant adds the same seeded noise, block by block, as `vabh simulate`
    over the whole run: the controller acts on it and the bags agree bit for bit. (The
    nodes composed in one process: the plant's noise is the point, not the processes.)"""
    pf, sched = _noisy(small_params, tmp_path), _schedule(tmp_path, 0.05, 1)
    s = rig.run(pf, schedule_file=sched, out=tmp_path / "run", composed=True, progress=False,
                analyze=False)
    assert "error" not in s
    cfg = params.load(pf)
    simulate.run(cfg, load_schedule(sched, cfg), tmp_path / "sim", progress=False)
    ros, sim = bags.read_run(s["bag"]), bags.read_run(tmp_path / "sim")
    for topic in ("acceleration", "control_force", "force"):
        assert np.array_equal(ros.signals[topic].data, sim.signals[topic].data), topic
    clean = yaml.safe_load(pf.read_text())
    clean["plant_simulator"]["ros__parameters"].update(sensor_noise_m_s2=0.0,
                                                       force_noise_n=0.0)
    (tmp_path / "clean.yaml").write_text(yaml.safe_dump(clean))
    c = params.load(tmp_path / "clean.yaml")
    simulate.run(c, load_schedule(sched, c), tmp_path / "clean", progress=False)
    ref = bags.read_run(tmp_path / "clean")
    n = ros.signals["acceleration"].data - ref.signals["acceleration"].data
    assert 0.015 < np.std(n) < 0.025  # the noise is there, and at its level


def test_analysis_with_sensor_noise_within_derived_tolerance(small_params, tmp_path):
    """Sensor noise on: |measured - predicted| <= 0.5 dB + 3 standard errors, where the
    standard error of each dB value comes from the spread of the averaged periods
    (std over P periods / sqrt(P), relative to the line, base and segment combined).
    The bag is `vabh simulate`'s: the nodes' with this noise, bit for bit (above)."""
    pf, sched = _noisy(small_params, tmp_path), _schedule(tmp_path, 2.0, 6)
    cfg = params.load(pf)
    simulate.run(cfg, load_schedule(sched, cfg), tmp_path / "bag", progress=False)
    acc = bags.read_run(tmp_path / "bag").signals["acceleration"].data
    assert np.std(np.diff(acc)) > 0.02  # the noise is really there (white: diff std ~ 1.4 σ)
    r = analyze_bag(tmp_path / "bag", cfg=cfg, settle_s=2.0)
    att = [a for seg in r["segments"] for a in seg["attenuation"]]
    _check_resonances_found(att, pf)
    for a in att:
        assert a["std_error_db"] > 0
        bound = ATTENUATION_DB + 3 * a["std_error_db"]
        assert abs(a["attenuation_db"] - a["predicted_db"]) < bound, a


def test_analysis_of_a_bag_cut_in_the_second_segment_says_why(long_run, small_params, tmp_path):
    """Cut inside the VABH segment's settling: the baseline and its resonances are still
    reported, and the cut segment says why it has no table."""
    cfg = params.load(small_params)
    fs = cfg.sample_rate_hz
    # halfway into the VABH's settling, from where its set landed (the messages are
    # interleaved in time: the bytes go with the samples)
    settle_s = bags.read_run(long_run["bag"]).schedule[1]["settle_s"]
    on_at = long_run["events"]["sets"][0]["effective_from_sample"]
    cut = _cut_copy(long_run["bag"], tmp_path,
                    (on_at + settle_s / 2 * fs) / long_run["samples"])
    run = bags.read_run(cut)
    on_id, on_from, _ = configurations(run)[1]
    assert on_from == on_at
    left_s = (len(run.signals["acceleration"].data) - on_from) / fs
    assert 0 < left_s < settle_s  # the cut is inside the second segment's settling
    # the cut bag lost its metadata.yaml, and the schedule with it: the settling is given
    r = analyze_bag(cut, out=tmp_path / "a", cfg=cfg, settle_s=settle_s)
    _check_resonances_found(r["resonances"], small_params)
    base, cut_seg = r["segments"]
    assert base["periods"] >= 4 and "baseline" in base["note"]  # the switch lands when it lands
    assert cut_seg["periods"] == 0 and not cut_seg["attenuation"]
    assert cut_seg["note"].startswith(f"config {on_id} (on): 0 whole periods of 0.1 s "
                                      f"after {settle_s:g} s settling")
    text = table(r)
    assert cut_seg["note"] in text and "baseline resonances (Hz)" in text
    assert cut_seg["note"] in (tmp_path / "a" / "report.md").read_text()


def _check_resonances_found(found, params_file):
    """What the analysis finds on the baseline are the plant's modes: each within one
    multisine line of a natural frequency, and every lightly damped mode with lines on
    both sides of it found (a 7.41 % mode, 65 Hz wide, has no 3 dB peak on 10 Hz
    lines; a 17 Hz mode has no line below it when the lines start at 10 Hz)."""
    cfg = params.load(params_file)
    plant = experimental_plant(cfg)
    ex = cfg.excitation
    line_hz = 1 / ex.period_s
    fn = plant.frequency_hz
    f = np.array([a["frequency_hz"] for a in found])
    assert all(np.min(np.abs(fn - x)) <= line_hz for x in f), f
    sharp = fn[(fn >= ex.f_min_hz + 2 * line_hz) & (fn < 500) & (plant.xi < 0.05)]
    assert len(sharp) >= 5
    for fm in sharp:
        assert np.min(np.abs(f - fm)) <= line_hz, (fm, f)


def test_bench_with_an_optimum_measures_its_prediction(long_run, optimum):
    """An optimum of `vabh optimize`, set at runtime over ROS: measured attenuation =
    predicted, analysed with the settling the run recorded for each segment."""
    out, j = optimum
    pf = out / "optimum.yaml"
    r = analyze_bag(long_run["bag"], cfg=params.load(pf))
    seg = r["segments"][-1]
    assert seg["periods"] == 2 and r["settle_from"] == "recorded with the run"
    for k, v in j["optimum"]["values"].items():
        assert seg["parameters"][k] == pytest.approx(v, rel=1e-12)  # YAML/JSON round trip
    _check_resonances_found(seg["attenuation"], pf)
    for a in seg["attenuation"]:
        assert abs(a["attenuation_db"] - a["predicted_db"]) < ATTENUATION_DB, a
