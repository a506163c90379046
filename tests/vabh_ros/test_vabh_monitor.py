"""vabh_monitor as a node among a user's own: a rig publishing with rclpy's default
QoS (a block left out), a subscriber of the monitor's attenuation with the default QoS;
and the Foxglove layout shipped for its topics."""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from vabh_core.records import bags

from ..conftest import run_doc_line
from .conftest import ROOT, started

BIN = Path(sys.executable).parent
USER = ROOT / "tests" / "vabh_ros" / "user_nodes"


def test_monitor_on_a_users_rig_with_default_qos_and_a_lost_block(tmp_path):
    doc = {"/**": {"ros__parameters": {"loop": {"sample_rate_hz": 2000.0}}},
           "excitation_generator": {"ros__parameters": {"kind": "multisine", "f_min_hz": 2.0,
                                                        "f_max_hz": 400.0, "period_s": 0.5}},
           "vabh_monitor": {"ros__parameters": {"settle_s": 2.0, "predict": False,
                                                "out_dir": str(tmp_path / "mon")}}}
    pf = tmp_path / "rig.yaml"
    pf.write_text(yaml.safe_dump(doc))
    out = tmp_path / "rig.json"
    drop = 131  # samples 13100..13199: inside the on configuration's second period
    with started([str(BIN / "vabh_monitor"), "--ros-args", "--params-file", str(pf)],
                 tmp_path / "monitor.log") as mon:
        r = subprocess.run([sys.executable, str(USER / "rig.py"), str(out), "--drop",
                            str(drop)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        mon.send_signal(signal.SIGINT)
        mon.wait(timeout=30)
    summary = json.loads((tmp_path / "mon" / "monitor.json").read_text())
    # the lost block: its period skipped and said so, the others used
    assert summary["skip_reasons"].get("gap") == 1, summary["skip_reasons"]
    assert summary["gaps"] == {"excitation": 100, "acceleration": 100}
    assert "skipped: gap: excitation samples 13100..13199" in \
        (tmp_path / "monitor.log").read_text()
    c0, c1 = summary["configs"]
    assert c0["periods"] == 4 and c1["periods"] == 3
    assert [round(f) for f in summary["resonances_hz"]] == [60, 200]
    for a in c1["attenuation"]:  # the response halved: 20 log10 2 at every resonance
        # (1e-3 dB: what 2 s leave of the start-up transient, e^-12 of it)
        assert abs(a["attenuation_db"] - 20 * math.log10(2)) < 1e-3, a
        assert math.isnan(a["predicted_db"])  # predict: false
    # the user's own subscriber (default QoS) got the same figures
    got = json.loads(out.read_text())
    assert got["1"]["periods"] == 3
    assert all(abs(v - 20 * math.log10(2)) < 1e-3 for v in got["1"]["measured_db"])
    assert (tmp_path / "mon" / "frf.png").stat().st_size > 10_000


def test_the_foxglove_layout_opens_the_monitors_topics_from_a_bag(tmp_path, small_params):
    """Every message path of the layout names a topic the monitor (or the loop)
    publishes and a field of its message; a bench bag with the monitor's topics
    recorded decodes with Foxglove's own MCAP reader (mcap-ros2-support) and holds
    them. (The Foxglove app itself is not on these machines.)"""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    layout = json.loads((ROOT / "foxglove" / "vabh_monitor.json").read_text())
    text = json.dumps(layout["configById"])
    paths = set(re.findall(r'"(/[a-z_/]+)\.([a-z_]+)', text))
    assert paths
    fields = {"/vabh_monitor/frf": bags.FREQUENCY_RESPONSE_MSG,
              "/vabh_monitor/attenuation": bags.ATTENUATION_MSG,
              "/acceleration": bags.SIGNAL_BLOCK_MSG, "/excitation": bags.SIGNAL_BLOCK_MSG,
              "/control_force": bags.SIGNAL_BLOCK_MSG,
              "/controller_state": bags.CONTROLLER_STATE_MSG}
    for topic, field in paths:
        assert topic in fields, topic
        assert re.search(rf"\s{field}\n", fields[topic] + "\n"), (topic, field)
    sched = tmp_path / "s.yaml"  # the hard loop (quick), the VABH off then on
    sched.write_text(yaml.safe_dump([{"name": "off", "set": {"enabled": False}, "settle_s": 0.1,
                                      "periods": 3},
                                     {"name": "on", "set": {"enabled": True}, "settle_s": 0.1,
                                      "periods": 3}]))
    s = subprocess.run([sys.executable, "-m", "vabh.cli", "bench", "--loop", "rt", "--live",
                        "--record-monitor", "--params", str(small_params), "--schedule",
                        str(sched), "--out", str(tmp_path / "run"), "--json"],
                       capture_output=True, text=True, timeout=600)
    assert s.returncode == 0, s.stderr[-3000:]
    res = json.loads(s.stdout.strip().splitlines()[-1])
    mon = res["monitor"]
    # what the monitor estimated from the analysis's periods is the analysis; a period
    # it had to skip (a block lost on a loaded machine) is named, and what rests on it
    # is not compared
    if mon["compared_values"]:
        assert mon["max_difference_from_analysis_db"] < 1e-6, mon
    if not mon["skipped_periods"]:
        assert mon["compared_values"] > 0 and not mon["not_compared"], mon
    else:
        assert mon["skip_reasons"], mon
    mcap = next((tmp_path / "run" / "bag").glob("*.mcap"))
    seen: dict[str, object] = {}
    with open(mcap, "rb") as fh:
        for _schema, channel, _msg, ros in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            seen[channel.topic] = ros
    for topic, field in paths:
        if topic.startswith("/vabh_monitor"):
            assert topic in seen, (topic, sorted(seen))
            assert hasattr(seen[topic], field)
    assert len(seen["/vabh_monitor/frf"].magnitude_db) == len(
        seen["/vabh_monitor/frf"].frequency_hz) > 10


@pytest.mark.guides
def test_the_guides_live_bench_line_as_written_records_the_monitor_beside_the_analysis(
        tmp_path):
    """docs/guides/watch.md's `vabh bench --live --record-monitor --out out/live` as
    written (the nominal rig on its default schedule, 22 s simulated): the monitor ran
    beside the loop, each last estimate of a configuration is the analysis of the bag to
    1e-6 dB (a period it had to skip is named), and its topics are in the bag, as the
    page says, for Foxglove."""
    r = run_doc_line("docs/guides/watch.md", "bench --live --record-monitor", cwd=tmp_path,
                     timeout=1800)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    out = tmp_path / "out" / "live"
    s = json.loads((out / "bench.json").read_text())
    assert s["status"] == "completed" and s["samples"] == s["planned"]["samples"]
    mon = s["monitor"]
    if mon["skipped_periods"]:
        assert mon["skip_reasons"], mon
    else:
        assert not mon["not_compared"], mon
    assert mon["compared_values"] >= 5 and mon["max_difference_from_analysis_db"] < 1e-6, mon
    assert (out / "monitor" / "monitor.json").exists()
    assert "monitor" in r.stdout  # the summary's monitor line
    run = bags.read_run(out / "bag")
    assert not run.signals["acceleration"].gaps
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    counts = {t["topic_metadata"]["name"].lstrip("/"): t["message_count"]
              for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert counts.get("vabh_monitor/frf", 0) >= 2 and counts.get(
        "vabh_monitor/attenuation", 0) >= 1, counts
