"""``vabh bench``: the nodes as separate processes (or composed in one), a
schedule of segments set through the parameter services, every block
recorded into a rosbag2 MCAP bag, clean stop, then the analysis of the bag.

Everything that speaks DDS runs inside a loopback-only network namespace
(``unshare -n``, re-executing this command inside it when needed), with a
random ``ROS_DOMAIN_ID`` and ``ROS_LOG_DIR`` inside the run's folder.

A schedule (:mod:`vabh_core.workflows.schedule`) is a list of segments. The first
segment's ``set`` is written into the controller's start-up parameters; each
later one is sent with ``set_parameters``, as a user would, while the plant
holds the loop at the end of the previous segment (``hold_at_sample``), so
that it lands on the planned sample and a run repeats, equal to
``vabh simulate`` of the same schedule.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from vabh_core import params as vp
from vabh_core.errors import VabhError
from vabh_core.workflows.schedule import Segment, load_schedule, segment_samples
from vabh_core.workflows.simulate import planned_segments

from .hosts import TwoHosts, die_with_parent

if TYPE_CHECKING:
    from vabh_core.records.bags import Run

NODES = ("vabh_controller", "plant_simulator", "excitation_generator", "bag_recorder")
RT_NODES = ("vabh_rt", "bag_recorder")  # --loop rt: the hard loop's supervisor and the recorder
LOOPS = ("block", "rt")
NETNS_FLAG = "VABH_NETNS"


class BenchError(VabhError):
    """The bench could not run to its end (a node died, a set was refused, ...)."""


def in_loopback_netns() -> bool:
    """True when this process sees no network interface but loopback."""
    try:  # /proc/net/dev is per network namespace (/sys/class/net is not remounted)
        lines = Path("/proc/net/dev").read_text().splitlines()[2:]
    except OSError:
        return False
    names = [ln.split(":")[0].strip() for ln in lines]
    return os.environ.get(NETNS_FLAG) == "1" and names == ["lo"]


def netns_command(argv: list[str]) -> list[str]:
    """Wrap ``argv`` so that it runs in a new loopback-only network namespace."""
    unshare = shutil.which("unshare")
    if unshare is None:
        raise BenchError("no 'unshare' command: cannot make a loopback-only network namespace")
    pre = [unshare, "-n"] if os.geteuid() == 0 else [unshare, "-rn"]
    return [*pre, "sh", "-c", 'ip link set lo up 2>/dev/null || true; exec "$@"', "_", *argv]


def ros_env(out: Path, domain_id: int | None = None) -> dict[str, str]:
    """The nodes' environment: ``domain_id``, else ``ROS_DOMAIN_ID`` if set, else random."""
    env = dict(os.environ)
    if domain_id is None:
        domain_id = int(env.get("ROS_DOMAIN_ID") or random.randint(1, 100))
    env.update({NETNS_FLAG: "1", "ROS_DOMAIN_ID": str(domain_id),
                "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                "ROS_LOG_DIR": str(out / "ros_logs"), "PYTHONUNBUFFERED": "1"})
    return env


# Fast DDS acknowledges a reliable writer's last sample at its next heartbeat, 3 s apart by
# default: each node's stop (process.wind_up waits for its subscribers' acknowledgements)
# took 0.5 to 2 s in that wait alone. The bench's nodes on one host get heartbeats ten
# times a second, unless the user has a profile of their own, or a subscriber that is
# never waited for listens: a best-effort one (the live monitor, a user's --monitors) has
# a writer's last messages only while the writer lives, and a stop that much shorter
# ended the writers before a loaded monitor had taken them.
HEARTBEAT_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="vabh_bench_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def with_heartbeat_profile(env: dict[str, str], out: Path) -> dict[str, str]:
    """``env`` with ``FASTRTPS_DEFAULT_PROFILES_FILE`` = HEARTBEAT_PROFILE (written into
    ``out``), unless it names a profile already or another RMW than Fast DDS is chosen."""
    if env.get("FASTRTPS_DEFAULT_PROFILES_FILE") or \
            env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return env
    profile = out / "fastdds_one_host.xml"
    profile.write_text(HEARTBEAT_PROFILE)
    return {**env, "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)}


def run_params_file(params_file: Path, cfg: vp.Config, schedule: list[Segment], out: Path,
                    *, record: bool = True, monitors: int = 0,
                    compression: str = "none", loop: str = "block",
                    pace: str = "free", live: bool = False,
                    record_monitor: bool = False, arithmetic: str | None = None) -> Path:
    """The params file the nodes start with: the user's, plus the run's own keys
    (``arithmetic``: vabh_rt's, when given)."""
    doc = yaml.safe_load(params_file.read_text()) if params_file.exists() else {}
    doc = doc or {}
    ctrl = doc.setdefault("vabh_controller", {}).setdefault("ros__parameters", {})
    for k, v in schedule[0].set.items():
        _set_nested(ctrl, k, v)
    # every publisher of the loop waits for its peer and the recorder: no block unrecorded
    monitors += int(live)
    n_subs = (2 if record else 1) + monitors
    ctrl["wait_for_subscribers"] = n_subs
    gen = doc.setdefault("excitation_generator", {}).setdefault("ros__parameters", {})
    gen["wait_for_subscribers"] = n_subs
    plant = doc.setdefault("plant_simulator", {}).setdefault("ros__parameters", {})
    # held at the first boundary, where the bench sets the next segment (runner.drive)
    first = segment_samples(schedule[0], cfg)
    plant["duration_s"] = first / cfg.sample_rate_hz if len(schedule) == 1 else 0.0
    plant["hold_at_sample"] = 0 if len(schedule) == 1 else first
    plant["wait_for_subscribers"] = n_subs  # the controller and the recorder
    rec = doc.setdefault("bag_recorder", {}).setdefault("ros__parameters", {})
    rec["bag_path"] = str(out / "bag")
    rec["compression"] = compression
    rec["record_monitor"] = record_monitor
    rec["schedule_json"] = json.dumps(planned_segments(cfg, schedule))
    rec["loop_delay_samples"] = 1 if loop == "rt" else cfg.block_size
    if loop == "rt":  # the supervisor reads the controller's section; the run's keys here
        rt = doc.setdefault("vabh_rt", {}).setdefault("ros__parameters", {})
        rt.update(wait_for_subscribers=(1 if record else 0) + monitors, pace=pace,
                  duration_s=plant["duration_s"], hold_at_sample=plant["hold_at_sample"])
        if arithmetic is not None:
            rt["arithmetic"] = arithmetic
        if pace == "realtime" and len(schedule) > 1:
            raise BenchError("--pace realtime cannot hold the loop at a segment boundary: "
                             "run a one-segment schedule (or --pace free)")
    if live:  # vabh_monitor beside the loop: counted above, so that it gets the first block
        mon = doc.setdefault("vabh_monitor", {}).setdefault("ros__parameters", {})
        mon.setdefault("out_dir", str(out / "monitor"))
        settles = {seg.settle_s for seg in schedule}
        if len(settles) == 1:  # the schedule's settling, as the analysis takes it
            mon.setdefault("settle_s", settles.pop())
        mon.setdefault("loop_delay_samples", 1 if loop == "rt" else cfg.block_size)
    # simulated time everywhere but on its owner: bag log times and stamps follow /clock
    for sec in (ctrl, gen, rec):
        sec.setdefault("use_sim_time", True)
    plant["use_sim_time"] = False
    path = out / "run_params.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _set_nested(d: dict, dotted: str, value) -> None:
    *parents, leaf = dotted.split(".")
    for p in parents:
        d = d.setdefault(p, {})
    d[leaf] = value


@dataclass(frozen=True)
class LinkFaults:
    """Faults of the link between the hosts (``--topology two-hosts``)."""

    loss_percent: float = 0.0
    rate_bit_s: float | None = None
    down_at_s: float | None = None  # simulated time at which the link goes down
    down_s: float = 0.0             # for this long (wall clock)
    timeout_s: float = 10.0         # no progress for this long: stop, name the silent side


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log: Path


def start_nodes(run_params: Path, env: dict, out: Path, *, composed: bool,
                record: bool = True, hosts: TwoHosts | None = None,
                names: tuple[str, ...] = NODES) -> list[Proc]:
    (out / "ros_logs").mkdir(parents=True, exist_ok=True)
    names = tuple(n for n in names if record or n != "bag_recorder")
    mods = ["vabh_ros.composed"] if composed else [f"vabh_ros.{n}" for n in names]
    procs = []
    for mod in mods:
        name = mod.split(".")[-1]
        log = out / "ros_logs" / f"{name}.log"
        fh = open(log, "w")  # noqa: SIM115 - lives as long as the process
        extra = ["--no-recorder"] if composed and not record else []
        cmd = [sys.executable, "-m", mod, *extra,
               "--ros-args", "--params-file", str(run_params)]
        if hosts is not None:  # on its host: inside that host's network namespace
            cmd = hosts.command(name, cmd)
        procs.append(Proc(name, subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                                 preexec_fn=die_with_parent), log))
    return procs


def stop_nodes(procs: list[Proc], *, timeout_s: float = 30.0) -> dict[str, int]:
    """SIGINT every node, one at a time, the recorder last, then collect exit codes (a
    node still running ``timeout_s`` after its SIGINT is killed: above what a node's own
    stop may take on a loaded machine, the wind-up's DRAIN_S, the monitor's two thread
    joins of at most 10 s each and its last render). The
    controller goes first: the loop's end was said once it had answered the last block
    (plant_simulator), and each node waits for its subscribers to have its last messages
    (process.wind_up), so the recorder, still running, gets them all; a plant stopped
    before it would trip its watchdog at every run's end."""
    codes = {}
    order = sorted(procs, key=lambda p: p.name == "bag_recorder")
    for p in order:
        if p.popen.poll() is None:
            p.popen.send_signal(signal.SIGINT)
        try:
            codes[p.name] = p.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.popen.kill()
            codes[p.name] = p.popen.wait()
    return codes


ROS_KEYS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR", "ROS_STATIC_PEERS",
            "FASTRTPS_DEFAULT_PROFILES_FILE", "RMW_FASTRTPS_USE_QOS_FROM_XML")


def _two_hosts(out: Path, link: LinkFaults, monitor: bool) -> TwoHosts:
    """The two hosts, their link made faulty as asked (removed again on any error)."""
    hosts = TwoHosts(out, monitor=monitor).__enter__()
    try:
        if link.loss_percent > 0:
            hosts.loss(link.loss_percent)
        if link.rate_bit_s:
            hosts.rate(link.rate_bit_s)
    except BaseException:
        hosts.close()
        raise
    return hosts


FRESH_PROCESS = "VABH_FRESH_PROCESS"  # set by the CLI: this process has no DDS participant yet


def _in_own_process(params_file: Path, schedule_file: Path | None, out: Path, *, analyze: bool,
                    monitors: int, compression: str, domain_id: int | None, link: LinkFaults,
                    monitor_host: bool) -> dict:
    argv = [sys.executable, "-m", "vabh.cli", "bench", "--params", str(params_file),
            "--out", str(out), "--json", "--topology", "two-hosts", "--monitors", str(monitors),
            "--compression", compression, "--link-loss", str(link.loss_percent),
            "--link-down-s", str(link.down_s), "--link-timeout-s", str(link.timeout_s)]
    argv += ["--schedule", str(schedule_file)] if schedule_file else []
    argv += ["--domain-id", str(domain_id)] if domain_id is not None else []
    argv += ["--link-rate", str(link.rate_bit_s)] if link.rate_bit_s else []
    argv += ["--link-down-at", str(link.down_at_s)] if link.down_at_s is not None else []
    argv += [] if analyze else ["--no-analyze"]
    argv += ["--monitor-host"] if monitor_host else []
    r = subprocess.run(argv, capture_output=True, text=True)
    try:
        return json.loads(r.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError) as exc:
        raise BenchError(f"two-host bench failed (exit {r.returncode}): "
                         f"{r.stderr.strip()[-2000:]}") from exc


def reached_samples(bag: Path | None, events: dict) -> tuple[int, str, Run | None]:
    """Samples the loop really computed: the acceleration in the bag (read up to its
    last whole message), else the last /clock the bench saw; and the bag's Run (None
    without one), for the analysis to use rather than read the bag again."""
    if bag is not None and bag.exists():
        from vabh_core.records.bags import BagError, read_run

        try:
            run = read_run(bag, require=("acceleration",))
            acc = run.signals["acceleration"]
            return acc.first_sample + len(acc.data), "bag", run
        except (BagError, KeyError):
            pass
    return int(events.get("end_sample", 0)), "clock", None


ERROR_WORDS = ("error", "fatal", "traceback", "refused", "failed", "cannot")


def last_error_line(log: Path) -> str | None:
    """The last line of a node's log that reads as an error (its own reason), else None."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return None
    for ln in reversed(lines):
        if any(w in ln.lower() for w in ERROR_WORDS):
            return ln.strip()
    return None


def exit_text(name: str, code: int, log: Path | None) -> str:
    """``node NAME exited with code C``, how (a signal), its own last error line, its log."""
    text = f"node {name} exited with code {code}"
    if code < 0 and -code in {s.value for s in signal.Signals}:
        text += f" (killed by {signal.Signals(-code).name})"
    if log is None:
        return text
    why = last_error_line(log)
    return text + (f": {why!r}" if why else ": no error in its log") + f"; log {log}"


def failure_reason(events: dict, failed: dict[str, int], reached_s: float,
                   logs: dict[str, Path] | None = None) -> str | None:
    """Why a run did not reach its end, in words (None when it did); a node that exited
    is named with its own last error line and its log (``logs``: node -> log file)."""
    at = f"at {reached_s:.3f} s simulated"
    logs = logs or {}
    died = events.get("died")
    if isinstance(died, dict):
        return "; ".join(f"{exit_text(k, v, logs.get(k))} ({at})" for k, v in died.items())
    if died:
        return f"{died} ({at})"
    if "stalled_at_sample" in events:
        silent = events.get("silent_hosts") or []
        where = ""
        if "link" in events or "topology" in events:
            name = (events.get("link") or {}).get("name", "the link")
            sides = ", ".join(f"{h} host" for h in silent) or "no host"
            where = f"; link {name}: {sides} stopped answering"
        if events.get("started") is False:
            return f"the loop did not start: no first step within {events['stall_s']:g} s" + where
        return (f"the loop stalled {at}: no progress for {events.get('stall_s', 60):g} s"
                + where)
    if failed:
        return "; ".join(exit_text(k, v, logs.get(k)) for k, v in failed.items())
    return None


RTF_MEANINGS = {
    "wall_real_time_factor": "simulated seconds over the bench's wall seconds, start-up, "
                             "discovery and stop included",
    "loop_real_time_factor": "the pace at which the loop's samples reached ROS: simulated "
                             "seconds over wall seconds from the first to the last step "
                             "seen on /clock (the block loop's lockstep pace; the hard "
                             "loop's publishing, which its ring lets trail the C loop); "
                             "None when the run was too short to see two",
    "loop_stats.c_loop_real_time_factor": "--loop rt: the C loop's thread alone, samples "
                                          "over its own running time (waits on a full ring "
                                          "included)"}


def pace_kept(stats: dict) -> bool | None:
    """Realtime pace: kept only when no sample started more than a period late and the
    ring dropped none (a late sample is a deadline missed, whatever the machine); None
    without the loop's figures."""
    if "late" not in stats:
        return None
    return stats["late"] == 0 and stats.get("ring_drops") == 0


def pace_line(s: dict) -> str | None:
    """The realtime pace's truth in one line: late share, p99, max, drops (None in free
    pace or without the loop's figures)."""
    st = s.get("loop_stats") or {}
    if s.get("pace") != "realtime" or "late" not in st:
        return None
    late = (f"{100 * (st.get('late_share') or 0.0):.3g} % of samples more than one period "
            f"late ({st['late']} of {st['samples']}), lateness p99 "
            f"{_us(st.get('late_p99_us'))}, max {_us(st.get('late_max_us'))}, "
            f"ring drops {st.get('ring_drops')}")
    if s.get("pace_kept"):
        return f"  realtime pace kept: {late}"
    return f"  this machine did NOT keep the realtime pace: {late}"


def _us(v: float | None) -> str:
    if v is None:
        return "- (beyond the 1 ms histogram)"
    return f"{v / 1e3:.3g} ms" if v >= 1000 else f"{v:.3g} µs"


def _rtf_text(s: dict) -> str:
    """The run's real-time factors, each named (RTF_MEANINGS)."""
    loop = s.get("loop_real_time_factor")
    c_loop = (s.get("loop_stats") or {}).get("c_loop_real_time_factor")
    text = f"loop over ROS {loop:.2f}x real time" if loop else "loop pace not seen"
    if c_loop:
        text += f", the C loop itself {c_loop:.2f}x"
    return text + f", {s['wall_real_time_factor']:.2f}x with start-up and stop"


def summary_line(s: dict) -> str:
    """One line: what ran (and what was planned when it differs), how fast, where; in
    realtime pace a second line with the lateness and drops."""
    mode = "composed" if s["composed"] else "separate processes"
    if s.get("loop") == "rt":
        mode = f"hard loop, {s.get('pace', 'free')} pace, one sample of delay"
    line = (f"bench: {s['simulated_s']:.2f} s simulated in {s['wall_s']:.1f} s wall "
            f"({_rtf_text(s)}; {mode}); bag {s['bag']}")
    if s["status"] != "completed":
        line = (f"bench {s['status']}: {s['simulated_s']:.2f} of {s['planned']['simulated_s']:.2f}"
                f" s simulated ({s['samples']} of {s['planned']['samples']} samples) in "
                f"{s['wall_s']:.1f} s wall ({_rtf_text(s)}, of what ran; "
                f"{mode}); bag {s['bag']}\n  reason: {s['reason']}")
    pace = pace_line(s)
    return line + ("\n" + pace if pace else "")


def run(params_file: Path, *, schedule_file: Path | None = None, out: Path,
        composed: bool = False, progress: bool = True, analyze: bool = True,
        record: bool = True, monitors: int = 0, compression: str = "none",
        domain_id: int | None = None, topology: str = "one-host",
        link: LinkFaults | None = None, monitor_host: bool = False, loop: str = "block",
        pace: str = "free", live: bool = False, record_monitor: bool = False,
        arithmetic: str | None = None) -> dict:
    """Run the bench (inside a loopback-only namespace) and return its summary.

    ``loop="rt"``: the hard loop (``vabh_rt``: the VABH per sample at one sample of delay,
    in C, on its plant twin) with the recorder, instead of the four block-loop nodes;
    ``pace`` free (as fast as it runs) or realtime; ``arithmetic`` the controller's
    (float64, float32 or q31: :mod:`vabh_core.rt.hardloop`; default the params' ``vabh_rt:
    arithmetic``).

    ``monitors`` more subscribers (a user's own nodes, on the same ROS domain:
    ``domain_id``, else ``ROS_DOMAIN_ID``, else a random one) must listen on every
    loop topic before the loop starts, so that they receive every block.

    ``topology="two-hosts"``: plant and excitation on one network host, the
    controller and the recorder on another, joined by a link (:mod:`.hosts`)
    with ``link`` faults; ``monitor_host`` adds a third host on the link.

    ``live``: ``vabh_monitor`` runs beside the loop (its figures and ``monitor.json``
    in ``out/monitor``); the summary compares its last estimates with the analysis.
    ``record_monitor``: its topics go into the bag too (for Foxglove).
    """
    if topology not in ("one-host", "two-hosts"):
        raise BenchError(f"--topology {topology!r}: one-host or two-hosts")
    if loop not in LOOPS:
        raise BenchError(f"--loop {loop!r}: block or rt")
    if loop != "rt" and arithmetic not in (None, "float64"):
        raise BenchError(f"--arithmetic {arithmetic}: the hard loop's (--loop rt); the block "
                         "loop runs float64")
    if loop == "rt" and (composed or topology != "one-host"):
        raise BenchError("--loop rt runs the loop in one process of its own: not with "
                         "--composed or two hosts")
    if topology == "two-hosts" and composed:
        raise BenchError("--composed runs every node in one process: not on two hosts")
    if topology == "two-hosts" and os.environ.get(FRESH_PROCESS) != "1":
        # Fast DDS reads its XML profile once per process: a two-host bench gets a
        # process of its own, so that this one's later participants keep their defaults
        return _in_own_process(params_file, schedule_file, out, analyze=analyze,
                               monitors=monitors, compression=compression,
                               domain_id=domain_id, link=link or LinkFaults(),
                               monitor_host=monitor_host)
    cfg = vp.load(params_file)
    schedule = load_schedule(schedule_file, cfg)
    out = Path(out).resolve()
    if (out / "bag").exists():
        raise BenchError(f"{out / 'bag'} exists: choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    bounds, n = [], 0
    for seg in schedule:
        n += segment_samples(seg, cfg)
        bounds.append(n)
    run_params = run_params_file(params_file, cfg, schedule, out, record=record,
                                 monitors=monitors, compression=compression, loop=loop,
                                 pace=pace, live=live, record_monitor=record_monitor,
                                 arithmetic=arithmetic)
    env = ros_env(out, domain_id)
    lf = link or LinkFaults()
    hosts = _two_hosts(out, lf, monitor_host) if topology == "two-hosts" else None
    if hosts is not None:
        env = hosts.env(env)
    saved = {k: os.environ.get(k) for k in ROS_KEYS}
    os.environ.update({k: env[k] for k in ROS_KEYS if k in env})
    if hosts is None and not live and not monitors:  # the nodes' only, not this process's
        env = with_heartbeat_profile(env, out)
    from .sequencer import STALL_S, LinkControl, drive  # rclpy only past here, in the namespace

    stop = {"flag": False}  # SIGINT at any time: stop the run, close the bag, report
    prev = signal.signal(signal.SIGINT, lambda *_: stop.update(flag=True))
    t0 = time.monotonic()
    control = None
    if hosts is not None and lf.down_at_s is not None:
        control = LinkControl(hosts.link, hosts.set_link,
                              down_at_sample=int(round(lf.down_at_s * cfg.sample_rate_hz)),
                              down_s=lf.down_s)
    try:
        procs = start_nodes(run_params, env, out, composed=composed, record=record, hosts=hosts,
                            names=(RT_NODES if loop == "rt" else NODES)
                            + (("vabh_monitor",) if live else ()))
        try:
            events = drive(cfg, schedule, bounds, procs, progress=progress, stop=stop,
                           stall_s=lf.timeout_s if hosts is not None else STALL_S,
                           link=control, loop=loop)
        finally:
            codes = stop_nodes(procs)
            signal.signal(signal.SIGINT, prev)
        if hosts is not None:
            events["topology"] = {"hosts": {h.name: {"address": h.addr, "link": h.dev}
                                            for h in hosts.hosts.values()},
                                  "faults": hosts.faults, "dropped_packets": hosts.dropped()}
    finally:
        if hosts is not None:
            hosts.close()
        for k, v in saved.items():  # this process's own ROS environment as it was
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    wall = time.monotonic() - t0
    # Ctrl-C from here (reading the bag, the analysis): stop that, write what ran
    prev = signal.signal(signal.SIGINT, _raise_once)
    try:
        return _report(out, cfg, events, codes, procs, wall=wall, n=n, composed=composed,
                       record=record, loop=loop, pace=pace, analyze=analyze, live=live,
                       progress=progress, arithmetic=str(
                           arithmetic or cfg.raw.get("vabh_rt", {}).get("arithmetic",
                                                                        "float64")))
    finally:
        signal.signal(signal.SIGINT, prev)


def _raise_once(*_: object) -> None:
    """SIGINT: KeyboardInterrupt once, then ignored, so a second Ctrl-C does not cut the
    report of what ran."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def _report(out: Path, cfg: vp.Config, events: dict, codes: dict[str, int],
            procs: list[Proc], *, wall: float, n: int, composed: bool, record: bool,
            loop: str, pace: str, analyze: bool, live: bool, progress: bool,
            arithmetic: str = "float64") -> dict:
    """The run's summary (and its analysis), written to ``bench.json``; a Ctrl-C while
    the bag is read or analysed ends that part and keeps the rest."""
    fs = cfg.sample_rate_hz
    try:
        reached, source, run = reached_samples(out / "bag" if record else None, events)
    except KeyboardInterrupt:
        reached, source, run = int(events.get("end_sample", 0)), "clock", None
        events["interrupted"] = True
        analyze = False
    summary = {"bag": str(out / "bag"), "status": "completed",
               # what ran: from the bag when there is one, else the last /clock seen
               "samples": reached, "simulated_s": reached / fs, "wall_s": wall,
               # the whole bench, start-up and stop included (RTF_MEANINGS)
               "wall_real_time_factor": reached / fs / wall, "reached_from": source,
               "planned": {"samples": n, "simulated_s": n / fs},
               "events": events, "exit_codes": codes, "composed": composed,
               "recorded": record, "loop": loop,
               "loop_delay_samples": 1 if loop == "rt" else cfg.block_size}
    summary["loop_real_time_factor"] = None  # the loop's own pace over ROS: RTF_MEANINGS
    if events.get("loop_wall_s"):
        summary["blocks_per_s"] = events["loop_samples"] / cfg.block_size / events["loop_wall_s"]
        summary["loop_real_time_factor"] = (events["loop_samples"] / fs / events["loop_wall_s"])
    if loop == "rt":
        summary["pace"] = pace
        summary["arithmetic"] = arithmetic
        stats = dict(events.get("loop_stats", {}))
        if "real_time_factor" in stats:  # the C loop's thread alone: named as such
            stats["c_loop_real_time_factor"] = stats.pop("real_time_factor")
        summary["loop_stats"] = stats
        if pace == "realtime":
            summary["pace_kept"] = pace_kept(stats)
    summary["real_time_factors"] = RTF_MEANINGS
    failed = {k: v for k, v in codes.items() if v not in (0, -signal.SIGINT)}
    reason = failure_reason(events, failed, reached / fs, {p.name: p.log for p in procs})
    if reason:
        summary["status"] = "failed"
        summary["reason"] = summary["error"] = reason
    elif events.get("interrupted"):
        summary["status"] = "interrupted"
        summary["reason"] = f"interrupted (SIGINT) at {reached / fs:.3f} s simulated"
    if analyze and record and "error" not in summary:
        from vabh_core.records.bags import SIGNAL_TOPICS
        from vabh_core.workflows.analysis import analyze_bag

        whole = run is not None and all(t in run.signals for t in SIGNAL_TOPICS)
        try:  # the line inside: a Ctrl-C at its return is the analysis' too
            if progress:
                print("bench: analysing the bag (Ctrl-C stops the analysis, keeps the run)",
                      file=sys.stderr, flush=True)
            an = analyze_bag(out / "bag", out=out / "analysis", cfg=cfg,
                             run=run if whole else None)
            summary["analysis"] = an
            summary.update(_analysis_notes(cfg, an, out / "analysis"))
        except KeyboardInterrupt:
            summary["status"] = "interrupted"
            summary["reason"] = (f"interrupted (SIGINT) during the analysis; the run is in "
                                 f"the bag ({reached} samples): vabh analyze {out / 'bag'}")
    if live:
        done = summary.get("analysis")
        summary["monitor"] = _monitor_summary(out, done if isinstance(done, dict) else None)
    (out / "bench.json").write_text(json.dumps(summary, indent=2, default=str))
    return summary


def _analysis_notes(cfg: vp.Config, analysis: dict, folder: Path) -> dict:
    """What the analysis' table does not say: the plant modes it could not measure (and
    why), and where its report and figures are."""
    from vabh_core.workflows.coverage import unmeasured_modes

    return {"modes_not_measured": unmeasured_modes(cfg, analysis.get("resonances", [])),
            "report": str(folder / "report.md"),
            "figures": sorted(str(p) for p in folder.glob("*.png"))}


def analysis_lines(s: dict) -> tuple[list[str], list[str]]:
    """The lines around the analysis' table: the delay its predictions are at, before;
    the modes not measured and where the report and figures are, after."""
    from vabh_core.text import samples

    a = s["analysis"]
    k = a.get("loop_delay_samples", s["loop_delay_samples"])
    fs = s["samples"] / s["simulated_s"] if s["simulated_s"] else None
    delay = samples(k, fs) if fs else f"{k} samples"
    before = [f"analysis of the bag: measured against predicted at the loop's delay, {delay}"]
    after = [f"  mode {m['mode']} ({m['frequency_hz']:.2f} Hz) not measured: {m['why']}"
             for m in s.get("modes_not_measured", [])]
    if "report" in s:
        after.append(f"report: {s['report']}; figures: {', '.join(s['figures']) or 'none'}")
    return before, after


def monitor_line(m: dict) -> str:
    """The live monitor's part of a bench, in one line."""
    if "error" in m:
        return f"monitor: {m['error']}"
    st = m.get("stats") or {}
    line = (f"monitor: {st.get('estimates', 0)} estimates, {m.get('skipped_periods', 0)} "
            f"periods skipped, worst lag {st.get('worst_lag_samples', 0)} samples")
    d = m.get("max_difference_from_analysis_db")
    if d is not None:
        line += f"; within {d:.2g} dB of the analysis ({m['compared_values']} values)"
    for config, why in (m.get("not_compared") or {}).items():
        line += f"; config {config} not compared: {why}"
    return line


def _monitor_summary(out: Path, analysis: dict | None) -> dict:
    """What the live monitor estimated and how it kept up; with the analysis, the
    largest difference of their attenuations (dB) where both used the same periods."""
    path = out / "monitor" / "monitor.json"
    if not path.exists():
        return {"error": f"no {path}: the monitor did not close cleanly"}
    mon = json.loads(path.read_text())
    got = {"received": mon.get("received"), "stats": mon.get("stats"),
           "skipped_periods": mon.get("skipped_periods"), "skip_reasons": mon.get("skip_reasons"),
           "configs": [{k: c.get(k) for k in ("config", "periods", "attenuation")}
                       for c in mon.get("configs", [])]}
    if analysis:
        from vabh_core.workflows.monitor import compare_with_analysis  # (scipy: when asked)

        got.update(compare_with_analysis(mon, analysis))
    return got
