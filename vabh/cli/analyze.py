"""The commands that read a recorded run: ``vabh analyze`` (FRFs and attenuation per
segment), ``identify`` (the rig's modal plant, a params file) and ``replay`` (its
blocks republished over ROS 2)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .common import band, json_option, load, num


# ----------------------------------------------------------------------------- analyze
def add_analyze(sub: Any) -> None:
    an = sub.add_parser("analyze", help="FRFs and attenuation per segment of a bag")
    an.add_argument("bag", help="rosbag2 folder (or .mcap file) of a run")
    an.add_argument("--params", help="params of the run (default: the run's own, recorded in "
                    "the bag; given, their plant is the prediction's and a disagreement with "
                    "the run's excitation is named)")
    an.add_argument("--baseline", choices=("auto", "run", "model"), default="auto",
                    help="run: the first configuration with the VABH off; model: the params' "
                    "plant, open loop; auto (default): the run's, else the model's")
    an.add_argument("--out", help="folder for report.md, analysis.json and figures")
    an.add_argument("--settle-s", type=num(0.0), dest="settle_s",
                    help="settling dropped at the start of each configuration (s; default: "
                    "what the run recorded, else 1.0)")
    an.add_argument("--method", choices=("auto", "multisine", "h1"), default="auto",
                    help="multisine: per-line ratio over whole periods; h1: Welch H1 with "
                    "coherence; auto (default): multisine for a multisine excitation")
    an.add_argument("--nperseg", type=num(16, integer=True), default=2**15,
                    help="H1: Welch segment length")
    an.add_argument("--window", default="hann", help="H1: scipy window name")
    json_option(an)
    an.set_defaults(func=run_analyze)


def run_analyze(args: argparse.Namespace) -> int:
    from vabh_core.workflows.analysis import analyze_bag, table

    r = analyze_bag(Path(args.bag), out=Path(args.out) if args.out else None,
                    cfg=load(args.params) if args.params else None, settle_s=args.settle_s,
                    method=args.method, nperseg=args.nperseg, window=args.window,
                    baseline=args.baseline, params_source=f"--params {args.params}")
    if not args.json:
        print(f"params: {r['params_from']}")
        settle = r["settle_s"] if isinstance(r["settle_s"], list) else [r["settle_s"]]
        print(f"settling dropped per configuration: {', '.join(f'{v:g}' for v in settle)} s "
              f"({r['settle_from']})")
    for w in r["warnings"]:
        print(f"vabh: warning: {w}", file=sys.stderr)
    print(json.dumps(r, default=str) if args.json else table(r))
    return 0


# ----------------------------------------------------------------------------- identify
def add_identify(sub: Any) -> None:
    idf = sub.add_parser("identify", help="the rig's modal plant from a recorded run: FRF, "
                         "LSCF poles, LSFD constants, a params file")
    idf.add_argument("bag", help="rosbag2 folder (or .mcap file) of an identification run")
    idf.add_argument("--params", help="params of the run (its multisine, sample rate); "
                     "plant.yaml is this file with the identified plant (default: the run's "
                     "own, recorded in the bag; a DAQ bag: params/nominal.yaml)")
    idf.add_argument("--out", default="out/identify",
                     help="folder for plant.yaml, identify.json, identify.md and figures "
                     "(default out/identify)")
    idf.add_argument("--band", type=band, help="LO:HI (Hz) of the lines fitted (default: the "
                     "excitation's f_min_hz:f_max_hz)")
    idf.add_argument("--max-order", type=num(4, 200, integer=True), default=60,
                     dest="max_order", help="highest LSCF order of each band's "
                     "stabilization diagram (default 60)")
    idf.add_argument("--modes", type=num(1, 500, integer=True),
                     help="keep this many modes, those of the highest peaks (default: every "
                     "stable one)")
    idf.add_argument("--method", choices=("auto", "multisine", "h1"), default="auto",
                     help="multisine: lines over whole periods; h1: Welch H1 with coherence; "
                     "auto (default): multisine for a multisine excitation (h1 for a DAQ "
                     "bag without --params)")
    idf.add_argument("--hold", choices=("auto", "zoh", "none"), default="auto",
                     help="zoh: the force is held over each sample (the plant twin, a DAC); "
                     "none: sampled from a continuous force; auto: zoh for SignalBlock bags")
    idf.add_argument("--force-topic", dest="force_topic",
                     help="topic of the force on the structure (default: force if recorded, "
                     "else excitation + control_force)")
    idf.add_argument("--acceleration-topic", dest="acceleration_topic",
                     default="acceleration", help="topic of the acceleration (default "
                     "acceleration)")
    idf.add_argument("--sample-rate", type=num(0.0, above=True), dest="sample_rate",
                     help="Hz, for std_msgs/Float64MultiArray topics (a DAQ's)")
    idf.add_argument("--settle-s", type=num(0.0), dest="settle_s",
                     help="settling dropped (s; default: what the run recorded, else one "
                     "period)")
    json_option(idf)
    idf.set_defaults(func=run_identify)


def run_identify(args: argparse.Namespace) -> int:
    from vabh_core.workflows import identify_bag as ib

    cfg = load(args.params) if args.params else None  # default: the run's own (the bag's)
    text = Path(args.params).read_text() if args.params else None
    out = Path(args.out)
    r = ib.identify_bag(Path(args.bag), cfg, params_text=text, out=out, band_hz=args.band,
                        max_order=args.max_order, n_modes=args.modes, method=args.method,
                        hold=args.hold, force_topic=args.force_topic,
                        acc_topic=args.acceleration_topic, sample_rate_hz=args.sample_rate,
                        settle_s=args.settle_s)
    for w in r["warnings"]:
        print(f"vabh: warning: {w}", file=sys.stderr)
    if args.json:
        slim = {k: v for k, v in r.items() if k not in ("fit_error_per_line", "f_hz",
                                                         "stabilization")}
        print(json.dumps({**slim, "out": str(out)}))
        return 0
    print(ib.summary(r))
    print(f"wrote {out / 'plant.yaml'} (vabh design --params {out / 'plant.yaml'}), "
          "identify.json, identify.md, stabilization.png, frf_fit.png")
    return 0


# ----------------------------------------------------------------------------- replay
def add_replay(sub: Any) -> None:
    rp = sub.add_parser("replay", help="republish a bag's blocks over ROS 2 (with /clock)")
    rp.add_argument("bag", help="rosbag2 folder of a run")
    rp.add_argument("--topics", nargs="+", help="default: every signal topic of the bag")
    rp.add_argument("--rate", type=num(0.0), default=1.0,
                    help="x real time; 0: as fast as possible")
    rp.add_argument("--lockstep", help="wait for this topic's answer to each block")
    rp.add_argument("--from-sample", type=num(0, integer=True), default=0, dest="from_sample",
                    help="first sample replayed (default 0)")
    rp.add_argument("--to-sample", type=num(0, integer=True), dest="to_sample",
                    help="replay up to this sample (default: the end)")
    rp.add_argument("--out", help="bag of the lockstep answers")
    rp.add_argument("--wait-s", type=num(0.0, above=True), default=30.0, dest="wait_s",
                    help="wait this long for the subscribers (and each lockstep answer)")
    rp.set_defaults(func=run_replay)


def run_replay(args: argparse.Namespace) -> int:
    from vabh_ros.tools.replay import replay

    r = replay(Path(args.bag), topics=args.topics, rate=args.rate, lockstep=args.lockstep,
               from_sample=args.from_sample, to_sample=args.to_sample,
               out=Path(args.out) if args.out else None, timeout_s=args.wait_s,
               say=lambda text: print(text, file=sys.stderr))
    print(f"replayed {r['blocks']} blocks in {r['wall_s']:.1f} s"
          + (f", {len(r['answers'])} answers on {args.lockstep}" if args.lockstep else ""))
    c = r.get("compared")
    if c:
        print(f"answers vs the bag's {args.lockstep}: largest difference "
              f"{c['max_abs_difference']:.3g} over {c['samples']} samples (its RMS there "
              f"{c['recorded_rms']:.3g})")
    if args.out and r["answers"]:
        print(f"wrote {args.out}: the run as recorded with these answers (vabh analyze "
              f"{args.out})")
    return 0
