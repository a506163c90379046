"""vabh identify on a run recorded over ROS, and the nodes on the plant it identified.

The identification run (the plant with both sensors' noise, the VABH off) goes
through the real nodes and recorder at 5 kHz (short, whole periods); its bag is
the same, bit for bit, as ``vabh simulate``'s (the noise included), and the
plant identified from it matches the truth. The nodes then run the VABH on the
identified modal plant: their bag equals ``vabh simulate`` of that params file.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core import params
from vabh_core.model.structures import experimental_plant
from vabh_core.records import bags
from vabh_core.workflows import simulate
from vabh_core.workflows.identify_bag import identify_bag
from vabh_core.workflows.schedule import load_schedule, segment_samples
from vabh_ros import rig

from ..conftest import run_doc_line

ROOT = Path(__file__).resolve().parents[2]
TOL_F, TOL_XI, TOL_A = 1e-3, 0.10, 0.05


def _params(tmp_path: Path) -> Path:
    doc = yaml.safe_load((ROOT / "params" / "identify.yaml").read_text())
    sp = doc["/**"]["ros__parameters"]
    sp["loop"].update(sample_rate_hz=5000.0, block_size=40)  # few messages: a short test
    sp["plant"]["f_max_hz"] = 2000.0
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=5.0, f_max_hz=400.0,
                                                          period_s=4.0)
    p = tmp_path / "identify_5k.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def _schedule(tmp_path: Path, segments: list[dict], name: str) -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(segments, sort_keys=False))
    return p


def test_identify_a_bag_recorded_over_ros_then_run_the_nodes_on_its_plant(tmp_path):
    pf = _params(tmp_path)
    cfg = params.load(pf)
    # gain 0: the VABH off and stable at this delay (a configuration is checked even off)
    sched = _schedule(tmp_path, [{"name": "open loop", "set": {"enabled": False, "gain": 0.0},
                                  "settle_s": 4.0, "periods": 3}], "identify.yaml")
    # the nodes composed in one process (the same samples as separate ones, test_runs.py):
    # the identification is the point here
    s = rig.run(pf, schedule_file=sched, out=tmp_path / "bench", composed=True,
                progress=False, analyze=False)
    assert "error" not in s, s
    simulate.run(cfg, load_schedule(sched, cfg), tmp_path / "sim", progress=False)
    ros, sim = bags.read_run(s["bag"]), bags.read_run(tmp_path / "sim")
    for topic in ("acceleration", bags.FORCE_TOPIC):  # the sensors' noise included
        assert np.array_equal(ros.signals[topic].data, sim.signals[topic].data), topic

    out = tmp_path / "identify"
    r = identify_bag(s["bag"], cfg, params_text=pf.read_text(), out=out)
    truth = experimental_plant(cfg)
    f_id = np.array([m["frequency_hz"] for m in r["modes"]])
    for f, xi, b in zip(truth.frequency_hz, truth.xi, truth.b, strict=True):
        if f > 0.85 * 400.0:  # the band ends at 400 Hz: a mode at its edge is half in it
            continue
        m = r["modes"][int(np.argmin(np.abs(f_id - f)))]
        assert abs(m["frequency_hz"] / f - 1) < TOL_F, (f, m)
        assert abs(m["damping_ratio"] / xi - 1) < TOL_XI, (f, m)
        assert abs(m["modal_constant_per_kg"] / b**2 - 1) < TOL_A, (f, m)

    # the nodes on the identified plant: a one-sample block (200 µs) and a short multisine
    doc = yaml.safe_load((out / "plant.yaml").read_text())
    doc["/**"]["ros__parameters"]["loop"]["block_size"] = 1
    doc["excitation_generator"]["ros__parameters"].update(period_s=0.1, f_min_hz=10.0)
    doc["plant_simulator"]["ros__parameters"].update(sensor_noise_m_s2=0.0,
                                                     measure_force=False)
    modal = tmp_path / "modal.yaml"
    modal.write_text(yaml.safe_dump(copy.deepcopy(doc), sort_keys=False))
    cfg_m = params.load(modal)
    assert cfg_m.plant.model == "modal"
    sched2 = _schedule(tmp_path, [
        {"name": "off", "set": {"enabled": False}, "settle_s": 0.05, "periods": 1},
        {"name": "on", "set": {"enabled": True}, "settle_s": 0.05, "periods": 1}], "on.yaml")
    s2 = rig.run(modal, schedule_file=sched2, out=tmp_path / "bench_modal", composed=True,
                 progress=False, analyze=False)
    assert "error" not in s2 and all(e["accepted"] for e in s2["events"]["sets"]), \
        (s2.get("reason"), s2.get("error"))
    simulate.run(cfg_m, load_schedule(sched2, cfg_m), tmp_path / "sim_modal", progress=False)
    a, b_ = bags.read_run(s2["bag"]), bags.read_run(tmp_path / "sim_modal")
    for topic in ("acceleration", "control_force"):
        assert np.array_equal(a.signals[topic].data, b_.signals[topic].data), topic
    assert np.any(a.signals["control_force"].data != 0)


def test_pools_from_a_process_with_ros_running_do_not_hang(tmp_path):
    """A process with rclpy's DDS threads running forks no pool (a fork inherits their
    locks and waits forever): robust, optimize and study then use a fork server."""
    script = tmp_path / "pool_with_ros.py"
    script.write_text(f"""
import rclpy
from vabh_core import params
from vabh_core.workflows import robust, optimize as op, study
from vabh_core.workflows.cluster import Local, start_method


def main():  # a fork server imports __main__: the script's work under this guard
    rclpy.init()
    node = rclpy.create_node("user_node_with_a_pool")
    assert start_method() == "forkserver"
    cfg = params.load({str(ROOT / "params" / "nominal.yaml")!r})
    r = robust.run(cfg, n=4, executor=Local(2), chunk=1, progress=False)
    assert len(r.rows) == 4
    p = op.Problem(cfg, [op.parse_free("gain=0.5:1.5")])
    res = op.optimize(p, budget=6, workers=2, progress=False, polish=False)
    assert len(res.evaluations) >= 6
    s = study.run(cfg, "n_cb", [10, 20], None, progress=False)
    assert len(s["values"]) == 2
    node.destroy_node()
    rclpy.shutdown()
    print("ok")


if __name__ == "__main__":
    main()
""")
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]


@pytest.mark.guides
def test_the_guides_identification_bench_line_as_written_is_its_simulate_line(tmp_path):
    """docs/guides/identify.md's `vabh bench ... --out out/id_ros` beside its `vabh
    simulate ... --out out/id`, as written: the one-minute identification run over ROS
    is the simulated one to the last bit, both sensors' noise included, so what the page
    then identifies from out/id/bag it would identify from out/id_ros/bag."""
    page = "docs/guides/identify.md"
    for words in (("bench", "--out out/id_ros"), ("simulate", "--out out/id")):
        r = run_doc_line(page, *words, cwd=tmp_path, timeout=3600)
        assert r.returncode == 0, (words, r.stdout[-2000:], r.stderr[-2000:])
    s = json.loads((tmp_path / "out" / "id_ros" / "bench.json").read_text())
    cfg = params.load(ROOT / "params" / "identify.yaml")
    plan = load_schedule(ROOT / "params" / "identify_schedule.yaml", cfg)
    assert s["status"] == "completed" and s["samples"] == s["planned"]["samples"] == sum(
        segment_samples(seg, cfg) for seg in plan)
    ros = bags.read_run(tmp_path / "out" / "id_ros" / "bag")
    sim = bags.read_run(tmp_path / "out" / "id" / "bag")
    for topic in ("excitation", "acceleration", bags.FORCE_TOPIC):
        a = ros.signals[topic]
        assert a.first_sample == 0 and not a.gaps and a.duplicates == 0, topic
        assert np.array_equal(a.data[:s["samples"]], sim.signals[topic].data[:s["samples"]]), \
            topic
