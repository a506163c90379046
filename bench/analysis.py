"""Benchmark: reading bags, ``vabh analyze`` and ``vabh identify``, against reading the
bag's bytes alone in the same run.

Run: .venv/bin/python bench/analysis.py [--skip-identify]

1. A 10 s run (1e6 samples at 100 kHz a signal, 20-sample blocks: 50 000 messages a
   topic) by ``vabh simulate``: ``read_run`` (every signal), ``analyze_bag``, and the
   bytes of the file read alone; seconds per 1e6 samples a signal; the peak memory
   ``read_run`` allocates (tracemalloc, numpy included) against the signals' own bytes.
2. The shipped identification run (``params/identify.yaml``, one minute: 6e6 samples a
   signal): ``identify_bag`` whole (FRF, stabilization, LSFD, files and figures) and its
   reading part alone (the two signals it needs).

Medians of 3 (the identification: of 2). Targets (issue): 0.2 s per 1e6 samples a
signal to read, identification under 10 s.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

from vabh_core import params
from vabh_core.records import bags
from vabh_core.workflows import simulate
from vabh_core.workflows.analysis import analyze_bag
from vabh_core.workflows.identify_bag import identify_bag, read_any
from vabh_core.workflows.schedule import Segment, load_schedule

ROOT = Path(__file__).resolve().parents[1]


def median_time(fn, n=3):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def read_bytes(bag: Path) -> None:
    for f in bag.glob("*.mcap"):
        f.read_bytes()


def peak_mb(fn) -> float:
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 1e6


def analysis(t: Path) -> None:
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    cfg = replace(cfg, excitation=replace(cfg.excitation, period_s=1.0, f_min_hz=1.0))
    sched = [Segment("plant", {"enabled": False}, 1.0, 4),
             Segment("vabh", {"enabled": True}, 1.0, 4)]
    bag = t / "bag"
    s = simulate.run(cfg, sched, bag, progress=False)
    n = s["samples"]
    size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
    print(f"1. bag: {n:.0f} samples a signal, 3 signals, {size:.1f} MB")
    t_bytes = median_time(lambda: read_bytes(bag))
    t_read = median_time(lambda: bags.read_run(bag))
    t_all = median_time(lambda: analyze_bag(bag, cfg=cfg, settle_s=1.0))
    per = 1e6 / n
    print(f"   bytes alone {t_bytes:.3f} s; read_run {t_read:.3f} s: {t_read * per:.3f} s per "
          f"1e6 samples a signal (3 signals; target 0.2), {t_read * per / 3:.3f} s per 1e6 "
          f"samples of one signal; {t_read / t_bytes:.1f}x the bytes alone")
    print(f"   analyze_bag {t_all:.2f} s ({t_all - t_read:.2f} s beyond reading)")
    signals_mb = 3 * n * 8 / 1e6
    print(f"   read_run's peak allocation {peak_mb(lambda: bags.read_run(bag)):.0f} MB for "
          f"{signals_mb:.0f} MB of signals (the file is mapped, not read into memory)")


def identification(t: Path) -> None:
    pf = ROOT / "params" / "identify.yaml"
    cfg = params.load(pf)
    bag = t / "id_bag"
    print("2. simulating the one-minute identification run (about 40 s) ...", flush=True)
    s = simulate.run(cfg, load_schedule(ROOT / "params" / "identify_schedule.yaml", cfg), bag,
                     progress=False)
    n = s["samples"]
    t_bytes = median_time(lambda: read_bytes(bag), 2)
    t_read = median_time(lambda: read_any(bag, force_topic=None, acc_topic="acceleration",
                                          sample_rate_hz=None), 2)
    text = pf.read_text()
    t_id = median_time(lambda: identify_bag(bag, cfg, params_text=text, out=t / "identify"), 2)
    print(f"   {n:.0f} samples a signal; bytes alone {t_bytes:.2f} s; reading its 2 signals "
          f"{t_read:.2f} s: {t_read * 1e6 / n:.3f} s per 1e6 samples a signal (2 signals), "
          f"{t_read * 1e6 / n / 2:.3f} s per 1e6 samples of one signal; "
          f"{t_read / t_bytes:.1f}x the bytes alone")
    print(f"   identify_bag {t_id:.2f} s (target < 10 s), {t_id - t_read:.2f} s beyond reading")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--skip-identify", action="store_true", help="part 1 only")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        analysis(Path(t))
        if not a.skip_identify:
            identification(Path(t))


if __name__ == "__main__":
    main()
