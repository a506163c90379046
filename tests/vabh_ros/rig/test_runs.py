"""Real nodes, real DDS, real bags: the lockstep loop is the discrete loop of vabh_core."""

from pathlib import Path

import numpy as np
import yaml

from vabh_core import params
from vabh_core.records import bags
from vabh_core.workflows import simulate
from vabh_core.workflows.schedule import load_schedule, segment_samples
from vabh_ros import rig
from vabh_ros.rig.runs import HEARTBEAT_PROFILE, with_heartbeat_profile

from ..conftest import SCHEDULE, configurations, offline, rel_err


def _check_exact(run, cfg):
    a_ref, f_ref = offline(cfg, run)
    acc, force = run.signals["acceleration"].data, run.signals["control_force"].data
    assert rel_err(acc, a_ref) < 1e-9
    on = f_ref != 0
    assert on.any() and rel_err(force, f_ref) < 1e-9
    # controller off really is off
    confs = configurations(run)
    assert not confs[0][2]["enabled"] and np.all(force[: confs[1][1]] == 0)


def test_bag_equals_offline_simulation(separate_run, small_params):
    """10(a), controller on and off; (b) every change lands on a block boundary."""
    cfg = params.load(small_params)
    run = bags.read_run(separate_run["bag"])
    _check_exact(run, cfg)
    confs = configurations(run)
    starts = [c[1] for c in confs]
    assert starts[0] == 0 and all(s % cfg.block_size == 0 for s in starts)
    assert [c[2]["enabled"] for c in confs] == [False, True, True, True]
    assert confs[2][2]["abh.length_m"] == 0.8
    assert confs[3][2]["n_cb"] == 30


def test_rejected_set_returns_reason_and_changes_nothing(separate_run, small_params):
    """10(c): the refused stiff wedge leaves no trace in the configurations or the force."""
    sets = separate_run["events"]["sets"]
    refused = [e for e in sets if not e["accepted"]]
    assert len(refused) == 1 and refused[0]["segment"] == "too stiff"
    assert "unstable" in refused[0]["reasons"][0]
    run = bags.read_run(separate_run["bag"])
    assert all(s.parameters["abh.youngs_modulus_pa"] == 210e9 for s in run.states)
    # the offline loop knows nothing of the attempt: equality is "as if never tried"
    _, f_ref = offline(params.load(small_params), run)
    assert rel_err(run.signals["control_force"].data, f_ref) < 1e-9


def test_blocks_contiguous_nothing_lost_or_duplicated(separate_run, small_params):
    """10(d)."""
    cfg = params.load(small_params)
    run = bags.read_run(separate_run["bag"])
    n = separate_run["events"]["end_sample"]
    for topic in ("acceleration", "control_force"):
        s = run.signals[topic]
        assert s.first_sample == 0 and not s.gaps and s.duplicates == 0
        assert np.all(np.diff(s.block_starts) == cfg.block_size)
        assert len(s.data) >= n - cfg.block_size
    e = run.signals["excitation"]
    assert e.first_sample == 0 and not e.gaps and e.duplicates == 0
    assert len(e.data) >= len(run.signals["acceleration"].data)


def test_bench_equals_simulate_of_the_planned_schedule(separate_run, composed_run, small_params,
                                                      schedule_file, tmp_path):
    """Runs repeat: every set lands on its planned sample (the plant holds the loop at
    each boundary), so separate processes, composed, and ``vabh simulate`` of the same
    schedule give the same samples, bit for bit, and two runs the same bag."""
    cfg = params.load(small_params)
    planned = np.cumsum([0] + [segment_samples(s, cfg) for s in load_schedule(schedule_file, cfg)])
    simulate.run(cfg, load_schedule(schedule_file, cfg), tmp_path / "sim", progress=False)
    sim = bags.read_run(tmp_path / "sim")
    accepted = [0] + [planned[i + 1] for i, e in enumerate(separate_run["events"]["sets"])
                      if e["accepted"]]
    for r in (separate_run, composed_run):
        assert [e["effective_from_sample"] for e in r["events"]["sets"]] == list(planned[1:-1])
        run = bags.read_run(r["bag"])
        assert [c[1] for c in configurations(run)] == accepted
        assert len(run.signals["acceleration"].data) == planned[-1]
        for topic in ("acceleration", "control_force"):
            assert np.array_equal(run.signals[topic].data, sim.signals[topic].data), topic
        n = planned[-1]
        assert np.array_equal(run.signals["excitation"].data[:n], sim.signals["excitation"].data)


def test_composed_mode_same_samples(composed_run, separate_run, small_params):
    cfg = params.load(small_params)
    comp, sep = bags.read_run(composed_run["bag"]), bags.read_run(separate_run["bag"])
    _check_exact(comp, cfg)
    for topic in ("acceleration", "control_force"):
        assert np.array_equal(comp.signals[topic].data, sep.signals[topic].data)
    assert len(SCHEDULE) == 5
    # every node's timers on a steady clock of its own: the executor's warning for more
    # than 7 on one clock is not in the composed process's log
    log = (Path(composed_run["bag"]).parent / "ros_logs" / "composed.log").read_text()
    assert "timers associated with this clock" not in log, log


def test_a_clock_sparser_than_the_generators_lead_still_runs_the_loop(small_params, tmp_path):
    """clock_every_blocks x block_size beyond the generator's lead_samples (1000 blocks of
    20 against 4000 samples): the generator waits for a /clock the plant would only send
    after excitation it has not got; the plant says its time when it waits for
    excitation, so the loop runs, and is the discrete loop. (The nodes composed: over
    the same topics, in one process and one executor.)"""
    doc = yaml.safe_load(small_params.read_text())
    doc.setdefault("plant_simulator", {"ros__parameters": {}})["ros__parameters"][
        "clock_every_blocks"] = 1000
    pf = tmp_path / "sparse.yaml"
    pf.write_text(yaml.safe_dump(doc, sort_keys=False))
    sched = tmp_path / "s.yaml"
    sched.write_text(yaml.safe_dump([
        {"name": "plant", "set": {"enabled": False}, "settle_s": 0.0, "periods": 3},
        {"name": "vabh", "set": {"enabled": True}, "settle_s": 0.0, "periods": 3}]))
    s = rig.run(pf, schedule_file=sched, out=tmp_path / "run", composed=True, progress=False,
                analyze=False)
    assert "error" not in s, s
    cfg = params.load(pf)
    run = bags.read_run(s["bag"])
    assert len(run.signals["acceleration"].data) == 60_000 == s["samples"]
    a_ref, f_ref = offline(cfg, run)
    assert rel_err(run.signals["acceleration"].data, a_ref) < 1e-9
    assert rel_err(run.signals["control_force"].data[:len(f_ref)], f_ref) < 1e-9


def test_the_nodes_run_on_the_benchs_heartbeat_profile_and_a_users_is_kept(separate_run,
                                                                            tmp_path):
    """The bench's nodes on one host load its Fast DDS profile (its heartbeat makes a
    node's stop wait for acknowledgements milliseconds, not seconds): written beside the
    run, named in no node's log as a parse error. A user's own profile, or another RMW,
    is left as it is."""
    out = Path(separate_run["bag"]).parent
    profile = out / "fastdds_one_host.xml"
    assert profile.read_text() == HEARTBEAT_PROFILE
    logs = sorted((out / "ros_logs").glob("*.log"))
    assert len(logs) >= 4
    for log in logs:
        assert "XMLPARSER" not in log.read_text(errors="replace"), log
    ours = with_heartbeat_profile({"ROS_DOMAIN_ID": "7"}, tmp_path)
    assert ours["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(tmp_path / "fastdds_one_host.xml")
    for users in ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/their/profile.xml"},
                  {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}):
        assert with_heartbeat_profile(dict(users), tmp_path / "u") == users
