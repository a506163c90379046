"""Benchmark: ``vabh robust``'s plant samples per second, in-process and on Dask.

Run: tools/in_netns.sh .venv/bin/python bench/robust.py [--samples N]

In one run, on the nominal design: samples/s with one in-process worker (the
baseline), with the in-process pool over the cores, and on a real Dask cluster
(scheduler and workers started here on the loopback) with one and with two
single-threaded workers; ratios against the baseline and two workers against one.
Then the time of ``vabh robust`` with 1000 samples in-process (the issue's target:
under a minute here).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from vabh_core import params
from vabh_core.workflows import robust
from vabh_core.workflows.cluster import Dask, Local, SchedulerError

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def rate(cfg, ex, n: int) -> float:
    t = time.perf_counter()
    robust.run(cfg, n=n, seed=0, executor=ex, progress=False)
    return n / (time.perf_counter() - t)


def cluster(n_workers: int):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], **quiet)]
    procs += [subprocess.Popen([str(BIN / "dask"), "worker", addr, "--nthreads", "1",
                                "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"], **quiet)
              for _ in range(n_workers)]
    t0 = time.monotonic()
    while True:
        try:
            ex = Dask(addr)
            if len(ex.client.scheduler_info()["workers"]) == n_workers:
                return ex, procs
            ex.close()
        except SchedulerError:
            pass
        if time.monotonic() - t0 > 60:
            raise SystemExit("the Dask cluster did not come up")
        time.sleep(0.5)


def stop(ex, procs) -> None:
    ex.close()
    for p in procs:
        p.send_signal(signal.SIGINT)
    for p in procs:
        p.wait(timeout=20)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=100, help="samples per rate measurement")
    n = ap.parse_args().samples
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    base = rate(cfg, Local(1), n)
    cores = os.cpu_count() or 1
    pool = rate(cfg, Local(cores), n)
    print(f"in-process, 1 worker: {base:.1f} samples/s (baseline)")
    print(f"in-process, {cores} workers: {pool:.1f} samples/s, {pool / base:.2f}x")
    dask = {}
    for k in (1, 2):
        ex, procs = cluster(k)
        try:
            rate(cfg, ex, 2 * k)  # the workers' imports and the shared data, once
            dask[k] = rate(cfg, ex, n)
        finally:
            stop(ex, procs)
        print(f"Dask, {k} worker(s): {dask[k]:.1f} samples/s, {dask[k] / base:.2f}x")
    print(f"Dask, 2 workers against 1: {dask[2] / dask[1]:.2f}x")
    t = time.perf_counter()
    robust.run(cfg, n=1000, seed=0, executor=Local(cores), progress=False)
    print(f"vabh robust, 1000 samples in-process: {time.perf_counter() - t:.1f} s "
          "(target < 60 s)")


if __name__ == "__main__":
    main()
