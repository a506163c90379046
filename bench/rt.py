"""The hard loop's speed and timing, measured in one run, ratios against baselines.

1. The C loop alone (plant twin, free pace, nominal VABH): samples per second and
   the multiple of real time at the sample rate; then in each arithmetic (float64's
   direct form, the coupled form in float32 and q31 as a microcontroller runs it),
   each against float64 in the same run (``--arithmetic-only``: this part alone).
2. ``vabh bench --loop rt`` (vabh_rt and the recorder in separate processes, free
   pace) against ``vabh bench`` (the block loop) on one-segment runs: the loop's
   real-time factor over ROS of each (``loop_real_time_factor``: from its first to its
   last step seen on /clock, start-up excluded), and their ratio. The hard loop runs
   ``--rt-bench-s`` (default 20 s: twice its 2^20-sample ring, so that its steady pace
   is measured, not one burst out of the ring; a 2 s run was one burst, its loop pace
   not seen, and the whole bench's 0.30x with start-up was printed instead).
3. The realtime pace for ``--realtime-s`` seconds: the share of samples more than
   one period late, the lateness figures (cyclictest's: min, mean, p99, max,
   overflow), compute time per sample, ring drops.

These machines are shared VMs, not real-time systems: the figures are what they
give. Run inside a loopback-only namespace (part 2 speaks DDS):

    tools/in_netns.sh .venv/bin/python bench/rt.py [--realtime-s 60] [--bench-s 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from vabh_core import params
from vabh_core.control.controller import synthesize
from vabh_core.control.loop import discretize_plant
from vabh_core.model.structures import experimental_plant
from vabh_core.rt import hardloop

ROOT = Path(__file__).resolve().parents[1]


def c_loop_alone(cfg: params.Config, n: int, arithmetic: str = "float64") -> dict:
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    q = synthesize(cfg)
    first = hardloop.controller_tuple(0, q, enabled=True, safety=hardloop.safety_of(
        cfg.raw["vabh_controller"]), sample_rate_hz=cfg.sample_rate_hz, apply_from=0,
        arithmetic=arithmetic)
    loop = hardloop.HardLoop(cfg, first, plant_d=plant_d, ring_capacity=n, end_sample=n)
    loop.start()
    while not loop.finished:
        time.sleep(0.01)
    loop.stop()
    return loop.stats()


def realtime(cfg: params.Config, seconds: float) -> dict:
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    q = synthesize(cfg)
    first = hardloop.controller_tuple(0, q, enabled=True, safety=hardloop.safety_of(
        cfg.raw["vabh_controller"]), sample_rate_hz=cfg.sample_rate_hz, apply_from=0)
    n = int(seconds * cfg.sample_rate_hz)
    loop = hardloop.HardLoop(cfg, first, plant_d=plant_d, pace="realtime", end_sample=n)
    warnings = loop.start()
    drained = 0
    while not loop.finished:
        drained += len(loop.drain().sample)  # a consumer, as the supervisor is
        time.sleep(0.01)
    loop.stop()
    drained += len(loop.drain().sample)
    return {**loop.stats(), "drained": drained, "warnings": warnings}


def benches(seconds: dict[str, float], out: Path) -> dict:
    """``vabh bench`` of each loop (``seconds``: loop -> simulated seconds), no analysis."""
    from vabh_ros import rig

    doc = yaml.safe_load((ROOT / "params" / "nominal.yaml").read_text())
    doc["excitation_generator"]["ros__parameters"].update(f_min_hz=10.0, period_s=0.1)
    pf = out / "p.yaml"
    pf.write_text(yaml.safe_dump(doc, sort_keys=False))
    res = {}
    for loop, sim_s in seconds.items():
        sched = out / f"s_{loop}.yaml"
        sched.write_text(yaml.safe_dump([{"name": "vabh", "set": {"enabled": True},
                                          "settle_s": 0.0, "periods": int(sim_s / 0.1)}]))
        res[loop] = rig.run(pf, schedule_file=sched, out=out / loop, progress=False,
                              analyze=False, loop=loop)
    return res


def _x(v: float | None) -> str:
    return "not seen (run too short)" if v is None else f"{v:.2f}x"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2_000_000, help="part 1: samples")
    ap.add_argument("--bench-s", type=float, default=2.0,
                    help="part 2: simulated seconds of the block loop")
    ap.add_argument("--rt-bench-s", type=float, default=20.0,
                    help="part 2: simulated seconds of the hard loop (beyond its ring)")
    ap.add_argument("--realtime-s", type=float, default=60.0, help="part 3: seconds")
    ap.add_argument("--arithmetic-only", action="store_true",
                    help="part 1 in each arithmetic only")
    ap.add_argument("--rounds", type=int, default=3, help="part 1: rounds per arithmetic")
    args = ap.parse_args()
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    fs = cfg.sample_rate_hz
    a = c_loop_alone(cfg, args.samples)
    print(f"1. C loop alone, free pace: {a['samples'] / a['wall_s']:.3g} samples/s = "
          f"{a['real_time_factor']:.1f}x real time at {fs:g} Hz; compute per sample median "
          f"{a['compute_median_ns']:.0f} ns, max {a['compute_max_ns'] / 1e3:.1f} us "
          "(timed one sample in 64)")
    # interleaved rounds, the median of each: a shared machine's load moves one run by 30 %
    runs: dict[str, list[dict]] = {k: [] for k in hardloop.ARITHMETICS}
    for _ in range(args.rounds):
        for k in hardloop.ARITHMETICS:
            runs[k].append(c_loop_alone(cfg, args.samples, k))
    med = {k: float(np.median([x["real_time_factor"] for x in v])) for k, v in runs.items()}
    for arith, v in runs.items():  # the same plant twin: the controller's cost apart
        ns = float(np.median([x["compute_median_ns"] for x in v]))
        print(f"   {arith:7s}: {med[arith]:.1f}x real time (median of {args.rounds}), compute "
              f"median {ns:.0f} ns; real-time factor / float64's "
              f"{med[arith] / med['float64']:.2f}")
    if args.arithmetic_only:
        return 0
    with tempfile.TemporaryDirectory() as d:
        b = benches({"block": args.bench_s, "rt": args.rt_bench_s}, Path(d))
    rtf = {k: v["loop_real_time_factor"] for k, v in b.items()}
    for k, v in b.items():
        c_loop = (v.get("loop_stats") or {}).get("c_loop_real_time_factor")
        print(f"2. vabh bench --loop {k}: {v['status']}, {v['simulated_s']:.2f} s simulated, "
              f"loop over ROS at {_x(rtf[k])} real time; the whole bench "
              f"{v['wall_real_time_factor']:.2f}x ({v['wall_s']:.1f} s wall, start-up and "
              "stop included)" + (f"; the C loop's thread alone {c_loop:.1f}x" if c_loop
                                  else ""))
        if v["status"] != "completed":
            print(f"   reason: {v['reason']}")
    if rtf["rt"] and rtf["block"]:
        print(f"   ratio of the loops over ROS, rt / block: {rtf['rt'] / rtf['block']:.1f}")
    r = realtime(cfg, args.realtime_s)
    late = r["late_share"]
    kept = "kept" if r["late"] == 0 and r["ring_drops"] == 0 else "NOT kept on this machine"
    print(f"3. realtime pace ({kept}), {args.realtime_s:g} s: {r['samples']} samples, "
          f"{100 * late:.3f} % more than one period late ({r['late']}); lateness min "
          f"{r['late_min_us']:.2f} / mean {r['late_mean_us']:.2f} / p99 {r['late_p99_us']} / "
          f"max {r['late_max_us']:.0f} us, overflow (>= 1 ms) {r['late_overflow']}; compute "
          f"median {r['compute_median_ns']:.0f} ns; ring drops {r['ring_drops']}; "
          f"drained {r['drained']}; warnings {r['warnings'] or 'none'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
