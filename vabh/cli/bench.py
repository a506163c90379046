"""``vabh bench`` (the nodes over ROS 2 in lockstep, or the hard loop, recorded and
analyzed) and ``vabh simulate`` (the bench's schedule offline, the same bag)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from vabh_core.errors import VabhError

from .common import (
    ARITHMETIC_HELP,
    ARITHMETICS,
    json_option,
    load,
    num,
    params_option,
    params_path,
)


# ----------------------------------------------------------------------------- bench
def add_bench(sub: Any) -> None:
    b = sub.add_parser("bench", help="run the nodes over ROS 2 in lockstep, record, analyze")
    params_option(b)
    b.add_argument("--schedule", help="YAML list of segments (default: off, then the VABH)")
    b.add_argument("--out", default="out/bench",
                   help="folder of the run: bag/, bench.json, analysis/ (default out/bench)")
    b.add_argument("--composed", action="store_true", help="all nodes in one process")
    b.add_argument("--loop", choices=("block", "rt"), default="block",
                   help="block: the four nodes exchanging 20-sample blocks in lockstep (one "
                   "block of delay); rt: the hard loop in C, per sample at one sample of "
                   "delay, supervised by vabh_rt")
    b.add_argument("--pace", choices=("free", "realtime"), default="free",
                   help="--loop rt: free (as fast as it runs) or realtime (deadlines at the "
                   "sample period; one-segment schedules)")
    b.add_argument("--arithmetic", choices=ARITHMETICS, help=ARITHMETIC_HELP)
    b.add_argument("--monitors", type=num(0, 100, integer=True), default=0,
                   help="start the loop only once this many extra subscribers (your own "
                   "nodes) listen on every loop topic, so that they get every block")
    b.add_argument("--live", action="store_true",
                   help="run vabh_monitor beside the loop (out/monitor: frf.png each period, "
                   "monitor.json); the summary compares it with the analysis")
    b.add_argument("--record-monitor", action="store_true",
                   help="with --live: record the monitor's topics into the bag (Foxglove)")
    b.add_argument("--domain-id", type=num(0, 232, integer=True),
                   help="ROS_DOMAIN_ID of the run (default: $ROS_DOMAIN_ID, else random)")
    _link_options(b)
    b.add_argument("--no-analyze", action="store_true", help="record only")
    b.add_argument("--compression", choices=("none", "zstd"), default="none",
                   help="MCAP chunk compression of the bag")
    json_option(b)
    b.set_defaults(func=run_bench)


def _link_options(b: argparse.ArgumentParser) -> None:
    """``--topology two-hosts`` and its link's faults."""
    b.add_argument("--topology", choices=("one-host", "two-hosts"), default="one-host",
                   help="two-hosts: plant + excitation and controller + recorder on two "
                   "network hosts joined by a link (docs/ros/two-hosts.md)")
    b.add_argument("--link-loss", type=num(0.0, 100.0), default=0.0, metavar="P",
                   help="two-hosts: drop P %% of the packets each way")
    b.add_argument("--link-rate", metavar="R", help="two-hosts: limit the link, e.g. 10M")
    b.add_argument("--link-down-at", type=num(0.0), metavar="T",
                   help="two-hosts: take the link down at T s of simulated time ...")
    b.add_argument("--link-down-s", type=num(0.0), default=2.0, metavar="D",
                   help="... for D s (wall clock)")
    b.add_argument("--link-timeout-s", type=num(0.0, above=True), default=10.0,
                   help="two-hosts: stop the run when nothing moves for this long")
    b.add_argument("--monitor-host", action="store_true",
                   help="two-hosts: a third host on the link (192.0.2.3) for monitoring")


def run_bench(args: argparse.Namespace) -> int:
    load(args.params)  # a bad params file is refused here, before any namespace
    code = _in_netns_or_reexec(args.argv)
    if code is not None:
        return code
    from vabh_core.workflows.schedule import set_lines
    from vabh_ros import rig

    os.environ[rig.FRESH_PROCESS] = "1"  # no participant in this process yet
    s = rig.run(params_path(args), schedule_file=Path(args.schedule) if args.schedule else None,
                out=Path(args.out), composed=args.composed, progress=not args.json,
                monitors=args.monitors, compression=args.compression,
                domain_id=args.domain_id, topology=args.topology,
                analyze=not args.no_analyze, monitor_host=args.monitor_host,
                loop=args.loop, pace=args.pace, arithmetic=args.arithmetic, live=args.live,
                record_monitor=args.record_monitor,
                link=rig.LinkFaults(loss_percent=args.link_loss,
                                    rate_bit_s=_bits(args.link_rate),
                                    down_at_s=args.link_down_at, down_s=args.link_down_s,
                                    timeout_s=args.link_timeout_s))
    if args.json:
        print(json.dumps(s, default=str))
    else:
        print("\n".join([rig.summary_line(s), *set_lines(s["events"].get("sets", []))]))
        if "analysis" in s:  # the delay before the table, what it lacks and where after
            # scipy.signal's import (2 s of CPU) only when there is a table to print: not
            # beside the nodes' start-up
            from vabh_core.workflows.analysis import table

            before, after = rig.analysis_lines(s)
            print("\n".join([*before, table(s["analysis"]), *after]))
        if "monitor" in s:
            print(rig.monitor_line(s["monitor"]))
    if "error" in s:
        print(f"vabh: error: {s['error']}", file=sys.stderr)
        return 1
    return 130 if s["status"] == "interrupted" else 0


def _in_netns_or_reexec(argv: list[str]) -> int | None:
    """Re-run this command (``argv``) inside a loopback-only network namespace unless
    already in one."""
    from vabh_ros import rig

    if rig.in_loopback_netns():
        return None
    import signal
    import subprocess

    env = dict(os.environ, **{rig.NETNS_FLAG: "1"})
    cmd = rig.netns_command([sys.executable, "-m", "vabh.cli", *argv])
    child = subprocess.Popen(cmd, env=env)
    forward = lambda sig, _frame: child.send_signal(sig)  # noqa: E731 - stop it cleanly
    signal.signal(signal.SIGINT, forward)
    signal.signal(signal.SIGTERM, forward)
    return child.wait()


def _bits(text: str | None) -> float | None:
    """``10M``, ``1.5M``, ``800k`` or a number: bits per second."""
    if not text:
        return None
    mult = {"k": 1e3, "M": 1e6, "G": 1e9}.get(text[-1], 1.0)
    try:
        return float(text[:-1] if mult != 1.0 else text) * mult
    except ValueError as exc:
        raise VabhError(f"--link-rate {text}: expected bits/s, e.g. 10M or 800k") from exc


# ----------------------------------------------------------------------------- simulate
def add_simulate(sub: Any) -> None:
    sm = sub.add_parser("simulate", help="the bench's schedule offline (no ROS), same bag")
    params_option(sm)
    sm.add_argument("--schedule", help="YAML list of segments (default: off, then the VABH)")
    sm.add_argument("--out", default="out/simulate",
                    help="folder of the run: bag/, loop_model.json, analysis/ "
                    "(default out/simulate)")
    sm.add_argument("--loop", choices=("block", "rt"), default="block",
                    help="block: the block loop's run; rt: the hard loop's (C, one sample of "
                    "delay)")
    sm.add_argument("--arithmetic", choices=ARITHMETICS, help=ARITHMETIC_HELP)
    json_option(sm)
    sm.set_defaults(func=run_simulate)


def run_simulate(args: argparse.Namespace) -> int:
    from vabh_core.workflows import simulate
    from vabh_core.workflows.analysis import analyze_bag
    from vabh_core.workflows.schedule import load_schedule

    cfg = load(args.params)
    schedule = load_schedule(args.schedule, cfg)  # checked before anything is written
    out = Path(args.out)
    if (out / "bag").exists():
        raise VabhError(f"{out / 'bag'} exists: choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    s = simulate.run(cfg, schedule, out / "bag", progress=not args.json,
                     model_file=out / "loop_model.json", loop=args.loop,
                     arithmetic=args.arithmetic)
    s["analysis"] = analyze_bag(out / "bag", out=out / "analysis", cfg=cfg)
    if args.json:
        print(json.dumps(s, default=str))
        return 0
    print(simulate.summary(s))
    return 0
