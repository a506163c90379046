"""Benchmark: the lockstep loop over ROS 2 against a bare rclpy ping-pong.

Run: tools/in_netns.sh .venv/bin/python bench/loop.py [--seconds S]

Measured in this run, default configuration (100 kHz, 20-sample blocks):
* bare ping-pong of a 20-sample SignalBlock, separate processes and composed;
* the bench's lockstep loop (plant, controller, excitation generator) with and
  without the recorder, separate processes and composed: blocks/s, real-time
  factor and the ratio to the ping-pong of the same mode;
* ``vabh simulate``'s offline loop: samples/s.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from vabh_core import params
from vabh_core.control.loop import discretize_plant, simulate
from vabh_core.model.structures import experimental_plant
from vabh_core.signals.excitation import excitation_force
from vabh_ros import rig

ROOT = Path(__file__).resolve().parents[1]


def pingpong(n: int, size: int, composed: bool) -> float:
    py = [sys.executable, "-m", "vabh_ros.pingpong"]
    if composed:
        return float(subprocess.run([*py, "both", str(n), str(size)], capture_output=True,
                                    text=True, check=True).stdout)
    pong = subprocess.Popen([*py, "pong", "0", str(size)])
    try:
        return float(subprocess.run([*py, "ping", str(n), str(size)], capture_output=True,
                                    text=True, check=True).stdout)
    finally:
        pong.terminate()
        pong.wait()


def lockstep(seconds: float, composed: bool, record: bool, tmp: Path) -> dict:
    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(period_s=1.0, f_min_hz=1.0)
    pf = tmp / "p.yaml"
    pf.write_text(yaml.safe_dump(doc))
    sf = tmp / "s.yaml"
    sf.write_text(yaml.safe_dump([{"name": "vabh", "set": {"enabled": True},
                                   "settle_s": 0.0, "periods": int(seconds)}]))
    out = tmp / f"run-{composed}-{record}-{time.monotonic_ns()}"
    return rig.run(pf, schedule_file=sf, out=out, composed=composed, progress=False,
                     analyze=False, record=record)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds a run")
    args = ap.parse_args()
    if not rig.in_loopback_netns():
        sys.exit("run inside the loopback namespace: tools/in_netns.sh .venv/bin/python "
                 "bench/loop.py")
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    B = cfg.block_size
    need = cfg.sample_rate_hz / B
    print(f"default loop: {cfg.sample_rate_hz:g} Hz, {B}-sample blocks -> {need:.0f} blocks/s "
          "for real time")
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        for composed in (False, True):
            mode = "composed " if composed else "separate "
            pp = pingpong(5000 if not composed else 20000, B, composed)
            print(f"{mode} bare ping-pong          {pp:8.0f} round trips/s")
            for record in (False, True):
                s = lockstep(args.seconds, composed, record, tmp)
                bps = s.get("blocks_per_s", float("nan"))
                print(f"{mode} lockstep{' + recorder' if record else '           '}   "
                      f"{bps:8.0f} blocks/s = {s.get('loop_real_time_factor') or 0:.2f}x real time,"
                      f" {bps / pp:.2f} of ping-pong")
    n = int(cfg.sample_rate_hz * 10)
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    from vabh_core.control.controller import synthesize

    q = synthesize(cfg)
    exc = excitation_force(cfg.excitation, cfg.sample_rate_hz, n, 160.0)
    t = time.perf_counter()
    simulate(plant_d, q, exc, block_size=B)
    dt = time.perf_counter() - t
    print(f"offline simulate (vabh_core)     {n / dt:10.0f} samples/s = "
          f"{n / dt / cfg.sample_rate_hz:.1f}x real time ({np.ceil(n / B):.0f} blocks)")


if __name__ == "__main__":
    main()
