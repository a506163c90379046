"""Benchmark: the lockstep loop over a link between two network hosts, against one host.

Run (inside a loopback namespace): tools/in_netns.sh .venv/bin/python bench/hosts.py [--seconds S]

Each case is a real `vabh bench` (separate processes, recorder on, one
segment with the nominal VABH on the 0.1 s multisine), measured in this same
run: one host (shared memory), two hosts with no fault, 1 % and 10 % loss,
and a 10 Mbit/s link. Prints blocks/s of the loop (first to last /clock) and
the ratio to the one-host run, and whether the bag equals the one-host bag.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import yaml

from vabh_core import bags
from vabh_ros import bench


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=0.5, help="simulated seconds per case")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="vabh-hosts-"))
    doc = yaml.safe_load(Path("params/nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=10.0, period_s=0.1)
    pf, sf = tmp / "p.yaml", tmp / "s.yaml"
    pf.write_text(yaml.safe_dump(doc))
    sf.write_text(yaml.safe_dump([{"name": "vabh", "set": {"enabled": True}, "settle_s": 0.0,
                                   "periods": max(1, round(args.seconds / 0.1))}]))
    cases = [("one host", {}), ("two hosts", {"topology": "two-hosts"}),
             ("two hosts, 1 % loss", {"topology": "two-hosts",
                                      "link": bench.LinkFaults(loss_percent=1.0)}),
             ("two hosts, 10 % loss", {"topology": "two-hosts",
                                       "link": bench.LinkFaults(loss_percent=10.0)}),
             ("two hosts, 10 Mbit/s", {"topology": "two-hosts",
                                       "link": bench.LinkFaults(rate_bit_s=10e6)})]
    base = ref = None
    for i, (name, kw) in enumerate(cases):
        s = bench.run(pf, schedule_file=sf, out=tmp / f"c{i}", progress=False, analyze=False,
                      **kw)
        run = bags.read_run(s["bag"])
        acc = run.signals["acceleration"].data
        if ref is None:
            base, ref = s["blocks_per_s"], acc
        same = len(acc) == len(ref) and np.array_equal(acc, ref)
        dropped = s["events"].get("topology", {}).get("dropped_packets")
        print(f"{name:22s} {s['blocks_per_s']:7.0f} blocks/s  {s['blocks_per_s'] / base:5.2f}x "
              f"one host  bag {'==' if same else '!='} one host"
              + (f"  ({dropped} packets dropped)" if dropped else "")
              + (f"  error: {s['error']}" if "error" in s else ""))


if __name__ == "__main__":
    main()
