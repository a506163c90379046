"""The commands on running nodes (:mod:`vabh_ros.tools`): ``vabh param`` (their
parameters), ``watch`` (the loop live in the terminal) and ``lifecycle`` (a managed
node's state)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import load, num


# ----------------------------------------------------------------------------- param
def add_param(sub: Any) -> None:
    pa = sub.add_parser("param", help="list/get/set/describe node parameters (standard "
                        "services)")
    pa.add_argument("action", choices=("list", "get", "set", "describe"),
                    help="list a node's parameters, get / set / describe one")
    pa.add_argument("node", help="node name, e.g. vabh_controller")
    pa.add_argument("name", nargs="?", help="parameter name, e.g. abh.length_m")
    pa.add_argument("value", nargs="?", help="new value (set), converted to the declared type")
    pa.set_defaults(func=run_param)


def run_param(args: argparse.Namespace) -> int:
    from vabh_ros.tools.param import main as param_main

    return param_main(args.action, args.node, args.name, args.value)


# ----------------------------------------------------------------------------- watch
def add_watch(sub: Any) -> None:
    w = sub.add_parser("watch", help="the running loop live in the terminal: configuration, "
                       "margins, attenuation per resonance each period, diagnostics")
    w.add_argument("--params", help="the loop's params file (its plant, multisine and "
                   "vabh_monitor section; default: the embedded defaults)")
    w.add_argument("--attach", metavar="NODE", help="show a running vabh_monitor (e.g. "
                   "vabh_monitor) instead of running a monitor here")
    w.add_argument("--plot", metavar="PNG", help="refresh this PNG of the FRF each period")
    w.add_argument("--settle-s", type=num(0.0), help="dropped after each change "
                   "(default 1 s, as vabh analyze)")
    w.add_argument("--method", choices=("auto", "multisine", "h1"),
                   help="the FRF: per multisine period, or H1 (default auto: by excitation)")
    w.add_argument("--baseline", help="run (default) | model | a bag's path")
    w.add_argument("--loop-delay-samples", type=num(0, 10**6, integer=True),
                   help="the prediction's loop delay (default: 1 for vabh_rt, else a block)")
    w.add_argument("--out-dir", help="the monitor's frf.png and monitor.json (at the end)")
    w.add_argument("--duration-s", type=num(0.0), default=0.0,
                   help="stop after this long (default: Ctrl-C)")
    w.set_defaults(func=run_watch)


def run_watch(args: argparse.Namespace) -> int:
    if args.params:
        load(args.params)  # a bad params file is refused before any node
    from vabh_ros.tools.watch import run

    own = {k: v for k, v in (("settle_s", args.settle_s), ("method", args.method),
                             ("baseline", args.baseline),
                             ("loop_delay_samples", args.loop_delay_samples),
                             ("out_dir", args.out_dir)) if v is not None}
    return run(params_file=Path(args.params) if args.params else None, attach=args.attach,
               plot=Path(args.plot) if args.plot else None, overrides=own,
               duration_s=args.duration_s)


# ----------------------------------------------------------------------------- lifecycle
def add_lifecycle(sub: Any) -> None:
    lc = sub.add_parser("lifecycle", help="get/list/set a managed node's lifecycle state "
                        "(like ros2 lifecycle)")
    lc.add_argument("action", choices=("get", "list", "set"),
                    help="get the state, list the transitions, set one")
    lc.add_argument("node", help="node name, e.g. vabh_rt")
    lc.add_argument("transition", nargs="?",
                    help="configure | activate | deactivate | cleanup | shutdown")
    lc.set_defaults(func=run_lifecycle)


def run_lifecycle(args: argparse.Namespace) -> int:
    from vabh_ros.tools.lifecycle import main as lifecycle_main

    return lifecycle_main(args.action, args.node, args.transition)
