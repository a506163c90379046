"""Soak: the bench loop for a long time, then count the blocks lost (target 0).

Run: .venv/bin/python bench/soak.py [--minutes 10] [--composed]

Runs ``vabh bench`` (it enters the loopback namespace itself) on the nominal
parameters with a schedule far longer than the run, stops it with SIGINT
after the given wall time, and checks the bag: per signal topic, gaps and
duplicated blocks, and the number of blocks recorded against what the plant
computed. Prints the loop speed over the run as well.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from vabh_core.records import bags

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--composed", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        sf = tmp / "s.yaml"
        sf.write_text(yaml.safe_dump([{"name": "vabh", "set": {"enabled": True},
                                       "settle_s": 0.0, "periods": 100000}]))
        out = tmp / "run"
        cmd = [sys.executable, "-m", "vabh.cli", "bench", "--params",
               str(ROOT / "params" / "nominal.yaml"), "--schedule", str(sf), "--out", str(out),
               "--json", *(["--composed"] if args.composed else [])]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        time.sleep(args.minutes * 60)
        p.send_signal(signal.SIGINT)
        stdout, _ = p.communicate(timeout=120)
        s = json.loads(stdout)
        run = bags.read_run(out / "bag")
        B = 20
        end = s["events"]["end_sample"]
        print(f"soak {args.minutes:g} min, {'composed' if args.composed else 'separate'}: "
              f"{end / 1e5:.1f} s simulated, {s.get('blocks_per_s', 0):.0f} blocks/s")
        lost = 0
        for topic in ("acceleration", "control_force"):
            sig = run.signals[topic]
            n_blocks = len(sig.data) // B
            missing = sum((b - a) // B for a, b in sig.gaps)
            tail = max(0, end // B - n_blocks - 1)  # the last block may still be in flight
            lost += missing + tail
            print(f"  {topic}: {sig.n_blocks} blocks, {len(sig.gaps)} gaps ({missing} blocks), "
                  f"{sig.duplicates} duplicates, {tail} blocks short of the plant")
        print(f"blocks lost: {lost} (target 0); warnings: {run.warnings or 'none'}")


if __name__ == "__main__":
    main()
