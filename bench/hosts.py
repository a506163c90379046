"""Benchmark: the lockstep loop over a link between two network hosts, against one host.

Run (inside a loopback namespace):
tools/in_netns.sh .venv/bin/python bench/hosts.py [--seconds S] [--repeat N]

Each case is a real `vabh bench` (separate processes, recorder on, one
segment with the nominal VABH on the 0.1 s multisine), measured in this same
run: one host (shared memory), two hosts with no fault, 1 % and 10 % loss,
and a 10 Mbit/s link. Prints blocks/s of the loop (first to last /clock),
median and range over ``--repeat`` rounds (the cases take turns within a round,
so a machine that slows down slows every case alike: one run of each scatters
by tens of percent on a loaded 2-core machine), the ratio of the medians to
the one-host median, and whether every bag equals the one-host bag.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import yaml

from vabh_core.records import bags
from vabh_ros import rig


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=0.5, help="simulated seconds per case")
    ap.add_argument("--repeat", type=int, default=3, help="rounds of every case")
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
                                      "link": rig.LinkFaults(loss_percent=1.0)}),
             ("two hosts, 10 % loss", {"topology": "two-hosts",
                                       "link": rig.LinkFaults(loss_percent=10.0)}),
             ("two hosts, 10 Mbit/s", {"topology": "two-hosts",
                                       "link": rig.LinkFaults(rate_bit_s=10e6)})]
    rate: dict[str, list[float]] = {name: [] for name, _ in cases}
    notes: dict[str, set[str]] = {name: set() for name, _ in cases}
    lost: dict[str, list[int]] = {name: [] for name, _ in cases}
    ref = None
    for r in range(args.repeat):
        for i, (name, kw) in enumerate(cases):
            s = rig.run(pf, schedule_file=sf, out=tmp / f"r{r}c{i}", progress=False,
                          analyze=False, **kw)
            acc = bags.read_run(s["bag"]).signals["acceleration"].data
            ref = acc if ref is None else ref
            rate[name].append(s.get("blocks_per_s", float("nan")))
            notes[name].add("bag == one host" if len(acc) == len(ref)
                            and np.array_equal(acc, ref) else "bag != one host")
            dropped = s["events"].get("topology", {}).get("dropped_packets")
            if dropped:
                lost[name].append(dropped)
            if "error" in s:
                notes[name].add(f"error: {s['error']}")
    base = float(np.median(rate[cases[0][0]]))
    print(f"{'case':22s} {'blocks/s':>8s} {'range':>11s}  ratio  ({args.repeat} rounds)")
    for name, _ in cases:
        med = float(np.median(rate[name]))
        if lost[name]:
            notes[name].add(f"{min(lost[name])}-{max(lost[name])} packets dropped")
        print(f"{name:22s} {med:8.0f} {min(rate[name]):5.0f}-{max(rate[name]):<5.0f} "
              f"{med / base:5.2f}x  " + "; ".join(sorted(notes[name])))

if __name__ == "__main__":
    main()
