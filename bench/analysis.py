"""Benchmark: analysis of a 1e6-sample bag (target <= 2 s).

Run: .venv/bin/python bench/analysis.py

Writes a 10 s run (1e6 samples at 100 kHz: 50 000 blocks a signal topic) with
``vabh simulate``, then times ``analyze_bag`` on it (reading the bag with
rosbags, rebuilding the signals, multisine FRFs per segment, peaks,
attenuation and prediction), median of 3, against reading alone as the
baseline measured in the same run.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from vabh_core import bags, params, simulate
from vabh_core.analysis import analyze_bag
from vabh_core.schedule import Segment

ROOT = Path(__file__).resolve().parents[1]


def median_time(fn, n=3):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main() -> None:
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    cfg = replace(cfg, excitation=replace(cfg.excitation, period_s=1.0, f_min_hz=1.0))
    sched = [Segment("plant", {"enabled": False}, 1.0, 4), Segment("vabh", {"enabled": True},
                                                                    1.0, 4)]
    with tempfile.TemporaryDirectory() as t:
        bag = Path(t) / "bag"
        s = simulate.run(cfg, sched, bag, progress=False)
        print(f"bag: {s['samples']:.0f} samples a topic, "
              f"{sum(f.stat().st_size for f in bag.iterdir()) / 1e6:.1f} MB")
        t_read = median_time(lambda: bags.read_run(bag))
        t_all = median_time(lambda: analyze_bag(bag, cfg=cfg, settle_s=1.0))
        print(f"read_run: {t_read:.2f} s; analyze_bag: {t_all:.2f} s (target <= 2 s, "
              f"{t_all / 2.0:.2f} of it); analysis beyond reading {t_all - t_read:.2f} s")


if __name__ == "__main__":
    main()
