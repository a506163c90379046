"""The loop across two network hosts joined by a real link (veth + bridge in the
test's own loopback namespace), with loss, a slow link, a link down, a host's
process killed; isolation by domain id and a monitoring host."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from vabh_core import params
from vabh_core.records import bags
from vabh_ros import rig
from vabh_ros.rig.hosts import TwoHosts

from ...conftest import doc_folder, doc_line
from ..conftest import MONITOR_RTF, ROOT, offline, rel_err, run_cli

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("nft"),
                                reason="two hosts need root and nftables (make setup)")

# a switch mid-run: it must land on its planned sample on two hosts too
OFF_ON = [{"name": "plant", "set": {"enabled": False}, "settle_s": 0.0, "periods": 1},
          {"name": "vabh", "set": {"enabled": True}, "settle_s": 0.0, "periods": 2}]


@pytest.fixture(scope="module")
def schedule(tmp_path_factory):
    p = tmp_path_factory.mktemp("hosts") / "s.yaml"
    p.write_text(yaml.safe_dump(OFF_ON))
    return p


# Every two-host bench runs as `vabh bench` in a network namespace of its own
# (tools/in_netns.sh), where it plugs its end of the link: a veth and a default route
# made and removed in the namespace that the other worker's tests share were seen to
# cut those tests' DDS traffic (a bench's parameter sets went unanswered from the moment
# a two-host test ended beside it).
IN_NETNS = str(ROOT / "tools" / "in_netns.sh")


def test_a_host_is_in_its_own_namespace_when_made(tmp_path):
    """A host's holder is returned once ``unshare -n`` has made the namespace, so what is
    run in the host never lands in ours (a bridge made here, then not found in the
    switch, was seen under load); twenty in a row, each its own."""
    ours = os.readlink("/proc/self/ns/net")
    hosts = TwoHosts(tmp_path)
    made = [hosts._holder(f"h{i}") for i in range(20)]
    try:
        spaces = [os.readlink(f"/proc/{h.pid}/ns/net") for h in made]
        assert ours not in spaces and len(set(spaces)) == len(made)
    finally:
        for h in made:
            h.holder.kill()
            h.holder.wait()


def _bench_cmd(small_params, schedule, out, *flags: str) -> list[str]:
    return [IN_NETNS, sys.executable, "-m", "vabh.cli", "bench", "--params", str(small_params),
            "--schedule", str(schedule), "--out", str(out), "--no-analyze", "--json", *flags]


def _run(small_params, schedule, out, *flags: str):
    r = subprocess.run(_bench_cmd(small_params, schedule, out, *flags), capture_output=True,
                       text=True, timeout=300, cwd=ROOT)
    s = json.loads(r.stdout) if r.stdout.strip() else {"error": r.stderr[-3000:]}
    assert r.returncode == 0 or "error" in s, r.stderr[-3000:]
    return s, bags.read_run(s["bag"]) if "bag" in s and "error" not in s else None


def _links() -> list[str]:
    r = subprocess.run(["ip", "-br", "link"], capture_output=True, text=True)
    return [ln.split()[0] for ln in r.stdout.splitlines() if ln.strip()]


def _same(a: bags.Run, b: bags.Run) -> None:
    for t in ("acceleration", "control_force"):
        assert np.array_equal(a.signals[t].data, b.signals[t].data), t
    n = len(a.signals["acceleration"].data)
    assert np.array_equal(a.signals["excitation"].data[:n], b.signals["excitation"].data[:n])


@pytest.fixture(scope="module")
def two_host_run(small_params, schedule, tmp_path_factory):
    before = _links()
    s, run = _run(small_params, schedule, tmp_path_factory.mktemp("two"), "--topology",
                  "two-hosts")
    assert "error" not in s, s
    assert _links() == before  # nothing of it in this namespace, during or after
    return s, run


def test_two_hosts_equal_simulate_as_one_host_does(two_host_run, small_params, schedule,
                                                  tmp_path):
    """The two-host bag is `vabh simulate`'s of the same schedule, bit for bit, and the
    discrete loop: as a one-host bench's is (rig/test_runs.py holds that equality)."""
    s2, two = two_host_run
    assert s2["events"]["topology"]["hosts"]["plant"]["address"] == "192.0.2.1"
    r = run_cli("simulate", "--params", str(small_params), "--schedule", str(schedule),
                "--out", str(tmp_path / "sim"), "--json")
    assert r.returncode == 0, r.stderr
    _same(two, bags.read_run(tmp_path / "sim" / "bag"))
    a_ref, _ = offline(params.load(small_params), two)
    assert rel_err(two.signals["acceleration"].data, a_ref) < 1e-9


@pytest.mark.parametrize("loss", [1.0, 10.0])
def test_packet_loss_loses_no_block(two_host_run, small_params, schedule, tmp_path, loss):
    _, clean = two_host_run
    s, run = _run(small_params, schedule, tmp_path, "--topology", "two-hosts", "--link-loss",
                  str(loss))
    assert "error" not in s, s
    assert s["events"]["topology"]["dropped_packets"] > 0  # the link really lost packets
    acc = run.signals["acceleration"]
    assert not acc.gaps and acc.duplicates == 0 and s["blocks_per_s"] > 0
    _same(run, clean)


def test_slow_link_same_result(two_host_run, small_params, schedule, tmp_path):
    s0, clean = two_host_run
    s, run = _run(small_params, schedule, tmp_path, "--topology", "two-hosts", "--link-rate",
                  "1M")
    assert "error" not in s, s
    _same(run, clean)
    assert s["blocks_per_s"] < s0["blocks_per_s"]


def _diagnostics(bag):
    from mcap_ros2.reader import read_ros2_messages

    return [st.message for f in sorted(bag.glob("*.mcap"))
            for m in read_ros2_messages(str(f), topics=["/diagnostics"]) for st in m.ros_msg.status]


def test_link_down_two_seconds_stalls_then_resumes_exactly(two_host_run, small_params, schedule,
                                                           tmp_path):
    _, clean = two_host_run
    s, run = _run(small_params, schedule, tmp_path, "--topology", "two-hosts", "--link-down-at",
                  "0.05", "--link-down-s", "2", "--link-timeout-s", "10")
    assert "error" not in s, s
    log = s["events"]["link"]["log"]
    assert log[0]["down_at_sample"] >= 5000 and log[1]["up_after_s"] >= 2.0
    assert any("watchdog" in m for m in _diagnostics(tmp_path / "bag"))
    _same(run, clean)  # complete and exact: a contiguous block resumes the filter


@pytest.mark.parametrize("down_at_s", ["0.05", "0.1"])
def test_link_down_beyond_timeout_stops_cleanly_and_names_the_side(small_params, schedule,
                                                                   tmp_path, down_at_s):
    """Down inside the first segment (a stall of the running loop) or at its end, where
    the plant holds for the next set (the set gives up on a plant not heard for the
    link timeout, not after the parameter service's 120 s)."""
    r = subprocess.run(_bench_cmd(small_params, schedule, tmp_path / "run", "--topology",
                                  "two-hosts", "--link-down-at", down_at_s, "--link-down-s",
                                  "30", "--link-timeout-s", "3"), capture_output=True,
                       text=True, timeout=180, cwd=ROOT)
    assert r.returncode == 1
    s = json.loads(r.stdout)
    assert s["status"] == "failed" and "plant host stopped answering" in s["reason"]
    assert s["events"]["link"]["name"] in s["reason"]
    run = bags.read_run(tmp_path / "run" / "bag")
    assert not run.warnings and s["samples"] == len(run.signals["acceleration"].data)
    assert (tmp_path / "run" / "bag" / "metadata.yaml").exists()  # closed, readable


def test_the_pages_cut_link_line_as_written_stops_and_names_the_plant_host(tmp_path):
    """docs/ros/two-hosts.md's cut link as written (the embedded defaults, in a namespace
    of its own as every two-host bench here): the link down at 1 s simulated for longer
    than the timeout stops the run there, names the silent host, and what ran is in a
    closed bag that bench.json describes."""
    line = doc_line("docs/ros/two-hosts.md", "--link-timeout-s 5")
    r = subprocess.run([IN_NETNS, "bash", "-c", line], cwd=doc_folder(tmp_path),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, (r.stdout, r.stderr[-3000:])
    s = json.loads((tmp_path / "out" / "cut" / "bench.json").read_text())
    assert s["status"] == "failed" and "plant host stopped answering" in s["reason"], s
    assert s["events"]["link"]["name"] in s["reason"] and s["reason"] in r.stderr
    fs = params.defaults().sample_rate_hz
    run = bags.read_run(tmp_path / "out" / "cut" / "bag")
    assert not run.warnings and s["samples"] == len(run.signals["acceleration"].data)
    planned = s["planned"]["samples"]
    assert 1.0 * fs <= s["samples"] < planned, s  # down at 1 s: stopped there
    assert f"({s['samples']} of {planned} samples)" in r.stdout


def _long_two_host_bench(small_params, tmp_path, **popen_kw) -> tuple[subprocess.Popen, Path]:
    """A 20 s two-host ``vabh bench --json`` started in the background; its --out."""
    sf = tmp_path / "s.yaml"
    sf.write_text(yaml.safe_dump([{**OFF_ON[1], "periods": 200}]))
    out = tmp_path / "run"
    p = subprocess.Popen(_bench_cmd(small_params, sf, out, "--topology", "two-hosts"),
                         cwd=ROOT, **popen_kw)
    return p, out


def test_a_host_process_killed_is_named(small_params, tmp_path):
    p, out = _long_two_host_bench(small_params, tmp_path, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 90
    pid = None
    while time.monotonic() < end and pid is None:
        time.sleep(0.5)
        files = list((out / "bag").glob("*.mcap"))
        if files and files[0].stat().st_size > 200_000:
            r = subprocess.run(["pgrep", "-f", f"vabh_ros.plant_simulator --ros-args "
                                f"--params-file {out}/run_params"], capture_output=True,
                               text=True)
            pid = int(r.stdout.split()[0]) if r.stdout.split() else None
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    stdout, _ = p.communicate(timeout=90)
    s = json.loads(stdout)
    assert p.returncode == 1 and "node plant_simulator exited with code -9" in s["reason"]


def _links_of(pid: int) -> list[str]:
    r = subprocess.run(["nsenter", "-t", str(pid), "-n", "ip", "-br", "link"],
                       capture_output=True, text=True)
    return [ln.split()[0] for ln in r.stdout.splitlines() if ln.strip()]


def test_a_bench_killed_outright_leaves_no_interface(small_params, tmp_path):
    """SIGKILL of a running two-host bench (no cleanup code runs): the processes holding
    its namespaces die with it, and with them the bridge and every veth."""
    before = _links()
    p, out = _long_two_host_bench(small_params, tmp_path, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
    end = time.monotonic() + 90
    while time.monotonic() < end and not list((out / "bag").glob("*.mcap")):
        time.sleep(0.2)  # until the loop runs: every link is made by then
    assert [ln for ln in _links_of(p.pid) if ln.startswith("vabh-")], "the bench's end"
    holders = subprocess.run(["pgrep", "-P", str(p.pid), "-x", "sleep"], capture_output=True,
                             text=True).stdout.split()
    assert len(holders) >= 3  # the switch and the two hosts
    p.kill()
    p.wait()
    end = time.monotonic() + 30  # a namespace is freed shortly after its last process
    while time.monotonic() < end and any(Path(f"/proc/{h}").exists() for h in holders):
        time.sleep(0.2)
    assert not any(Path(f"/proc/{h}").exists() for h in holders)
    assert _links() == before


def test_domains_isolated_on_one_link_and_a_monitor_host_gets_every_block(small_params,
                                                                         tmp_path):
    """Two loops on the same two hosts and link, domains 11 and 12, different
    excitations; a monitoring host on domain 11. Each bag is its own discrete loop
    (no block of the other domain got in), and the monitor got every block of 11."""
    runs = {}
    # no bench node here: the namespace the other tests share gets no end of the link
    with TwoHosts(tmp_path, monitor=True, bench_port=False) as hosts:
        procs = []
        for dom, amp, subs in ((11, 0.01, 3), (12, 0.02, 2)):
            doc = yaml.safe_load(small_params.read_text())
            doc["excitation_generator"]["ros__parameters"]["amplitude_v"] = amp
            if dom == 11:  # paced so that the depth-10 monitor keeps up (test_interop)
                doc["plant_simulator"] = {"ros__parameters": {"real_time_factor": MONITOR_RTF}}
            hand = yaml.safe_load((ROOT / "params" / "by_hand.yaml").read_text())
            for node in ("vabh_controller", "excitation_generator", "plant_simulator"):
                hand[node]["ros__parameters"]["wait_for_subscribers"] = subs
            hand["plant_simulator"]["ros__parameters"]["duration_s"] = 0.1
            hand["bag_recorder"]["ros__parameters"]["bag_path"] = str(tmp_path / f"bag{dom}")
            pf, hf = tmp_path / f"p{dom}.yaml", tmp_path / f"h{dom}.yaml"
            pf.write_text(yaml.safe_dump(doc))
            hf.write_text(yaml.safe_dump(hand))
            env = hosts.env(dict(os.environ, ROS_DOMAIN_ID=str(dom)))
            runs[dom] = pf
            for node in rig.NODES:
                cmd = hosts.command(node, [sys.executable, "-m", f"vabh_ros.{node}",
                                           "--ros-args", "--params-file", str(pf),
                                           "--params-file", str(hf)])
                log = open(tmp_path / f"{node}{dom}.log", "w")  # noqa: SIM115
                procs.append(subprocess.Popen(cmd, env=env, stdout=log, stderr=log))
        mon_env = hosts.env(dict(os.environ, ROS_DOMAIN_ID="11"))
        mon = subprocess.Popen(hosts.hosts["monitor"].ns(
            sys.executable, str(ROOT / "tests" / "vabh_ros" / "user_nodes" / "monitor.py"),
            str(tmp_path / "mon.json"), "--idle", "5"), env=mon_env, stdout=subprocess.PIPE,
            text=True)
        try:
            mon.wait(timeout=150)
        finally:
            for p in procs:
                p.send_signal(signal.SIGINT)
            for p in procs:
                p.wait(timeout=30)
    for dom, pf in runs.items():
        run = bags.read_run(tmp_path / f"bag{dom}")
        acc = run.signals["acceleration"]
        assert not acc.gaps and acc.duplicates == 0 and len(acc.data) == 10000, dom
        a_ref, _ = offline(params.load(pf), run)
        assert rel_err(acc.data, a_ref) < 1e-9, dom
    for log in tmp_path.glob("*.log"):  # every QoS matches, across hosts too
        assert "incompatible QoS" not in log.read_text(), log.name
    m = json.loads((tmp_path / "mon.json").read_text())
    run11 = bags.read_run(tmp_path / "bag11")
    for topic in bags.SIGNAL_TOPICS:
        assert sorted(m["blocks"][topic]) == sorted(int(x) for x in
                                                    run11.signals[topic].block_starts), topic


@pytest.mark.guides
@pytest.mark.parametrize("words", ["--link-loss 10", "--link-rate 10M",
                                   "--link-down-at 1.0 --link-down-s 2"])
def test_the_pages_link_fault_lines_as_written_record_the_discrete_loop(words, tmp_path):
    """docs/ros/two-hosts.md's lossy, slow and briefly cut links as written (the embedded
    defaults: 22 s simulated, the plant then the VABH, each bench in a namespace of its
    own): the run completes, the set lands on its planned sample, and the bag is
    vabh_core's discrete loop sample for sample, as on one host (the page's claim)."""
    line = doc_line("docs/ros/two-hosts.md", words)
    r = subprocess.run([IN_NETNS, "bash", "-c", line], cwd=doc_folder(tmp_path),
                       capture_output=True, text=True, timeout=3600)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    out = tmp_path / line.split("--out ")[1].split()[0]
    s = json.loads((out / "bench.json").read_text())
    assert s["status"] == "completed" and s["samples"] == s["planned"]["samples"] == 2_200_000
    (st,) = s["events"]["sets"]
    assert st["accepted"] and st["effective_from_sample"] == st["planned_sample"]
    if "--link-loss" in words:
        assert s["events"]["topology"]["dropped_packets"] > 0  # the link really lost packets
    run = bags.read_run(out / "bag")
    acc = run.signals["acceleration"]
    assert acc.first_sample == 0 and not acc.gaps and len(acc.data) == 2_200_000
    a_ref, f_ref = offline(params.defaults(), run)
    assert rel_err(acc.data, a_ref) < 1e-9
    assert rel_err(run.signals["control_force"].data[:len(f_ref)], f_ref) < 1e-9
