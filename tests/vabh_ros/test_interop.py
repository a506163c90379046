"""vabh inside a user's ROS 2 system: nodes written as a user would (rclpy defaults,
no vabh code: ``user_nodes/``) talk to vabh's console scripts over real DDS."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap_ros2.reader import read_ros2_messages

from vabh_core import params
from vabh_core import params as vp
from vabh_core.control.controller import synthesize
from vabh_core.control.loop import controller_filter
from vabh_core.records import bags
from vabh_ros import rig

from .conftest import MONITOR_RTF, ROOT, offline, rel_err, started

USER = Path(__file__).parent / "user_nodes"
BIN = Path(sys.executable).parent


def controller_cmd(exe: Path, *params_files: Path) -> list[str]:
    files = [a for f in params_files for a in ("--params-file", str(f))]
    return [str(exe), "--ros-args", *files]


def run_daq(out: Path, *args: str, env: dict | None = None) -> dict:
    r = subprocess.run([sys.executable, str(USER / "daq.py"), str(out), *args],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(out.read_text())


def expected_forces(cfg: params.Config, sent: list[list[float]]) -> np.ndarray:
    """What the VABH must answer: vabh_core's filter from zero state, force -Q a."""
    f = controller_filter(synthesize(cfg))
    return np.concatenate([-f.step(np.asarray(a)) for a in sent])


def check_answers(got: dict, cfg: params.Config) -> None:
    assert got["matched"] and len(got["sent"]) == 40
    n = len(got["sent"][0])
    assert sorted(int(k) for k in got["forces"]) == [k * n for k in range(40)]
    force = np.concatenate([got["forces"][str(k * n)] for k in range(40)])
    want = expected_forces(cfg, got["sent"])
    assert rel_err(force, want) < 1e-12


def test_default_qos_publisher_gets_a_force_block_for_each(small_params, tmp_path):
    cfg = params.load(small_params)
    with started(controller_cmd(BIN / "vabh_controller", small_params), tmp_path / "c.log"):
        got = run_daq(tmp_path / "daq.json")
    check_answers(got, cfg)
    assert "incompatible QoS" not in (tmp_path / "c.log").read_text()  # none where all match


def test_best_effort_publisher_with_qos_override(small_params, tmp_path):
    override = tmp_path / "be.yaml"
    override.write_text(yaml.safe_dump({"vabh_controller": {"ros__parameters": {
        "qos_overrides": {"/acceleration": {"subscription": {"reliability": "best_effort"}}}}}}))
    assert params.load(override)  # a params file with QoS overrides is still a vabh file
    cfg = params.load(small_params)
    with started(controller_cmd(BIN / "vabh_controller", small_params, override),
                 tmp_path / "c.log"):
        got = run_daq(tmp_path / "daq.json", "--best-effort")
    check_answers(got, cfg)


def test_qos_mismatch_logged_once_and_on_diagnostics(small_params, tmp_path):
    """A best-effort publisher without the override: no answer, and the controller
    says why, once, naming the topic and the policy; /diagnostics shows it. The DAQ
    restarted with the default QoS is answered, and the problem is cleared."""
    log = tmp_path / "c.log"
    with started(controller_cmd(BIN / "vabh_controller", small_params), log):
        got = run_daq(tmp_path / "daq.json", "--best-effort", "--answer-timeout", "2")
        time.sleep(3.0)  # the best-effort DAQ has left the graph; the next one matches
        again = run_daq(tmp_path / "daq2.json")
    check_answers(again, params.load(small_params))
    assert again["diagnostics"] and not any("incompatible" in d for d in again["diagnostics"])
    assert "QoS on /acceleration: no incompatible peer left" in log.read_text()
    assert got["forces"] == {}
    lines = [ln for ln in log.read_text().splitlines() if "incompatible QoS on /acceleration" in ln]
    assert len(lines) == 1 and "RELIABILITY" in lines[0]
    assert any("/acceleration" in d and "RELIABILITY" in d for d in got["diagnostics"])


def test_qos_mismatch_on_the_publisher_side_names_the_peer(small_params, tmp_path):
    """A user subscriber asking for a deadline the controller does not offer: DDS
    refuses the match, and the controller names the subscriber and the policy."""
    log = tmp_path / "c.log"
    with started(controller_cmd(BIN / "vabh_controller", small_params), log):
        subprocess.run([sys.executable, str(USER / "strict_listener.py"), "6"], check=True,
                       timeout=60)
    lines = [ln for ln in log.read_text().splitlines() if "incompatible QoS on" in ln]
    assert len(lines) == 1, lines
    assert "/control_force" in lines[0] and "DEADLINE" in lines[0] and "user_strict" in lines[0]
    assert "change the peer's" in lines[0]  # no override offered for a policy vabh cannot set


# ----------------------------------------------------------------------------- a monitored bench
# 0.03 s multisine periods: 400 blocks in all, 16 s at the monitors' pace
MONITORED_PERIOD_S = 0.03
MONITORED = [
    {"name": "plant", "set": {"enabled": False}, "settle_s": 0.01, "periods": 1},
    {"name": "vabh", "set": {"enabled": True}, "settle_s": 0.01, "periods": 1},
]


@pytest.fixture(scope="module")
def monitored_run(tmp_path_factory, small_params):
    """A bench run watched by two user monitors (default QoS, sensor data); /clock
    recorded too. A KEEP_LAST 10 subscriber gets every block only while it never
    falls 10 blocks behind: the loop is paced to 25 blocks/s, so a Python monitor
    may stall 0.4 s on a loaded 2-core machine (at 100 blocks/s one lost 6 blocks
    in a clean-clone run; docs/ros/topics-and-qos.md)."""
    d = tmp_path_factory.mktemp("monitored")
    doc = yaml.safe_load(small_params.read_text())
    doc["plant_simulator"] = {"ros__parameters": {"real_time_factor": MONITOR_RTF}}
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=1 / MONITORED_PERIOD_S,
                                                          period_s=MONITORED_PERIOD_S)
    doc["bag_recorder"] = {"ros__parameters": {"record_clock": True}}
    pf, sched = d / "p.yaml", d / "s.yaml"
    pf.write_text(yaml.safe_dump(doc))
    sched.write_text(yaml.safe_dump(MONITORED))
    mons = []
    for i, flag in enumerate(([], ["--sensor-data"])):
        p = subprocess.Popen([sys.executable, str(USER / "monitor.py"), str(d / f"m{i}.json"),
                              *flag, "--idle", "3", "--publishers-gone"], stdout=subprocess.PIPE,
                             text=True)
        assert p.stdout.readline().strip() == "ready"
        mons.append(p)
    s = rig.run(pf, schedule_file=sched, out=d / "run", progress=False, analyze=False,
                  monitors=2, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    for p in mons:
        p.wait(timeout=60)
    assert "error" not in s, s
    return s, [json.loads((d / f"m{i}.json").read_text()) for i in range(2)], pf


def test_default_subscriber_receives_every_block(monitored_run):
    s, (default, sensor), _ = monitored_run
    run = bags.read_run(s["bag"])
    for topic in bags.SIGNAL_TOPICS:
        recorded = sorted(int(x) for x in run.signals[topic].block_starts)
        assert sorted(default["blocks"][topic]) == recorded, topic
        assert len(sensor["blocks"][topic]) > 0  # best effort: connected, delivery not promised
    for m in (default, sensor):
        assert all(m["counts"][t] > 0 for t in ("controller_state", "/clock", "/diagnostics"))


def test_bench_bag_on_simulated_time(monitored_run, small_params):
    """The bag's duration is the simulated duration (log time = /clock), to the /clock's
    step: the recorder's clock moves when a /clock arrives (every ``clock_every_blocks``
    blocks), so the last blocks may be logged at the previous tick (seen on a loaded
    machine: 10 blocks short), plus one block."""
    s, _, pf = monitored_run
    cfg = params.load(pf)
    meta = yaml.safe_load((Path(s["bag"]) / "metadata.yaml").read_text())
    duration_s = meta["rosbag2_bagfile_information"]["duration"]["nanoseconds"] * 1e-9
    run = bags.read_run(s["bag"])
    simulated_s = len(run.signals["acceleration"].data) / cfg.sample_rate_hz
    every = vp.PLANT_SPECS["clock_every_blocks"].default
    assert abs(duration_s - simulated_s) <= (every + 1) * cfg.block_size / cfg.sample_rate_hz
    topics = {t["topic_metadata"]["name"] for t in
              meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert {"/clock", "/diagnostics"} <= topics
    a_ref, _ = offline(cfg, run)  # pacing changes nothing in the samples
    assert rel_err(run.signals["acceleration"].data, a_ref) < 1e-9


def test_every_message_decodes_with_foxglove_reader(monitored_run):
    """Foxglove's own MCAP reader decodes every message; its samples are vabh's."""
    s, _, _ = monitored_run
    run = bags.read_run(s["bag"])
    files = sorted(Path(s["bag"]).glob("*.mcap"))
    blocks: dict[str, list] = {t: [] for t in bags.SIGNAL_TOPICS}
    n = 0
    for f in files:
        for m in read_ros2_messages(str(f)):
            n += 1
            if m.channel.topic in blocks:
                blocks[m.channel.topic].append((m.ros_msg.first_sample, list(m.ros_msg.data)))
    meta = yaml.safe_load((Path(s["bag"]) / "metadata.yaml").read_text())
    assert n == meta["rosbag2_bagfile_information"]["message_count"]
    for topic, bl in blocks.items():
        bl.sort()
        data = np.concatenate([np.asarray(d) for _, d in bl])
        assert np.array_equal(data, run.signals[topic].data), topic


# ----------------------------------------------------------------------------- by hand, colcon
def _colcon_env(ws: Path) -> dict:
    out = subprocess.run(["sh", "-c", ". install/local_setup.sh && env -0"], cwd=ws,
                         capture_output=True, check=True).stdout
    return dict(kv.split("=", 1) for kv in out.decode().split("\0") if "=" in kv)


def test_colcon_workspace_builds_and_runs(tmp_path):
    """``colcon build`` of a workspace holding this repository; the installed
    controller, started with the installed params file, answers a block."""
    ws = tmp_path / "ws"
    shutil.copytree(ROOT, ws / "src" / "vabh", ignore=shutil.ignore_patterns(
        ".venv", ".git", "out", "bags", "__pycache__", "*.egg-info", "build", "install",
        ".pytest_cache", ".ruff_cache", ".mypy_cache"))
    venv = Path(sys.prefix)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(venv), CMAKE_PREFIX_PATH=str(venv))
    r = subprocess.run([str(BIN / "colcon"), "build", "--merge-install", "--cmake-args",
                        f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"],
                       cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    inst = ws / "install"
    for exe in ("vabh_controller", "plant_simulator", "excitation_generator", "bag_recorder",
                "vabh"):
        assert os.access(inst / "lib" / "vabh_ros" / exe, os.X_OK), exe
    assert (inst / "share" / "ament_index" / "resource_index" / "packages" / "vabh_ros").exists()
    assert (inst / "share" / "vabh_ros" / "launch" / "bench.launch.py").exists()
    params_file = inst / "share" / "vabh_ros" / "params" / "nominal.yaml"
    assert params_file.exists()
    run_env = _colcon_env(ws)
    where = subprocess.run([sys.executable, "-c", "import vabh_ros, vabh_core, vabh_msgs; "
                            "print(vabh_ros.__file__, vabh_core.__file__, vabh_msgs.__file__)"],
                           env=run_env, cwd=tmp_path, capture_output=True, text=True,
                           check=True).stdout
    assert all(p.startswith(str(inst)) for p in where.split()), where
    with started(controller_cmd(inst / "lib" / "vabh_ros" / "vabh_controller", params_file),
                 tmp_path / "c.log", env=run_env):
        got = run_daq(tmp_path / "daq.json", "--blocks", "40", env=run_env)
    check_answers(got, params.load(params_file))
    # docs/ros/colcon.md's `ros2 run vabh_ros vabh design`: what it starts (ros2 is not on
    # PyPI), the installed CLI beside the nodes, designs as the repository's does
    installed = subprocess.run([str(inst / "lib" / "vabh_ros" / "vabh"), "design", "--json"],
                               env=run_env, cwd=tmp_path, capture_output=True, text=True)
    ours = subprocess.run([str(BIN / "vabh"), "design", "--json"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert installed.returncode == 0 and ours.returncode == 0, installed.stderr + ours.stderr
    assert json.loads(installed.stdout) == json.loads(ours.stdout)


def _doc_block(page: str, heading: str) -> str:
    """The first fenced block after ``heading`` in the docs page ``page`` (repository path)."""
    text = (ROOT / page).read_text()
    after = text[text.index(heading):]
    start = after.index("```\n") + 4
    return after[start:after.index("```", start)]

