"""The live monitor beside each loop, measured in one run: does it keep up, and
what does it cost the loop?

For the block loop (``vabh bench``) and the hard loop (``vabh bench --loop rt``,
free pace), the same one-segment run twice: without ``vabh_monitor`` (the
baseline) and with it (``--live``). Printed: each loop's real-time factor and
the ratio with / without; the monitor's estimates, skipped periods, worst lag
(samples received but not yet estimated when an estimate left), largest queue,
longest step; and its largest difference from the analysis of the bag.

    tools/in_netns.sh .venv/bin/python bench/monitor.py [--seconds 4]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import yaml

from vabh_ros import rig

ROOT = Path(__file__).resolve().parents[1]


def _files(tmp: Path, seconds: float) -> tuple[Path, Path]:
    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=10.0, period_s=0.1)
    p = tmp / "p.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    s = tmp / "s.yaml"
    s.write_text(yaml.safe_dump([{"name": "off", "set": {"enabled": False}, "settle_s": 0.1,
                                  "periods": int(seconds / 0.2)},
                                 {"name": "on", "set": {"enabled": True}, "settle_s": 0.1,
                                  "periods": int(seconds / 0.2)}]))
    return p, s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per run")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        p, s = _files(tmp, args.seconds)
        for loop in ("block", "rt"):
            rtf = {}
            for live in (False, True):
                r = rig.run(p, schedule_file=s, out=tmp / f"{loop}-{live}", progress=False,
                              loop=loop, live=live)
                rtf[live] = r.get("loop_real_time_factor") or r["wall_real_time_factor"]
                if live:
                    m = r.get("monitor", {})
                    st = m.get("stats") or {}
                    print(f"{loop}: monitor {st.get('estimates')} estimates, "
                          f"{m.get('skipped_periods')} skipped, worst lag "
                          f"{st.get('worst_lag_samples')} samples, largest queue "
                          f"{st.get('max_queue')}, longest step {st.get('max_step_s', 0):.3f} s,"
                          f" received {m.get('received')}; differs from the analysis by "
                          f"{m.get('max_difference_from_analysis_db')} dB")
            print(f"{loop}: real-time factor {rtf[False]:.3f} without the monitor, "
                  f"{rtf[True]:.3f} with it: ratio {rtf[True] / rtf[False]:.3f}")


if __name__ == "__main__":
    main()
