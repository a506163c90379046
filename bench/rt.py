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
   overflow), compute time per sample, ring drops, and the process's CPU over the
   loop's wall (``cpu_share``: 1.0 is a core, which the pace's busy wait takes); then
   the same at a slow DAQ's rate (``--daq-hz``, default 5 kHz, for ``--daq-s``), where
   the wait is most of a period. A sleep until 100 us before each deadline further off
   was measured at 5 kHz for 10 s on a shared 2-core VM: 0.32-0.40 of a core instead
   of 1.0, but 0.04-0.92 % of samples more than a period late on the idle VM (0.19-0.92
   % in the later runs) against 0.002-0.014 % waiting busy (interleaved runs: an idle
   virtual CPU is slow to wake), 0.14-0.16 % against 0.36-0.38 % beside a busy core.
   The pace waits busy.

0. The loop's C without Python (bench/rt_loop_bench.c, built here from the loop's
   sources): the C loop alone (vabh_rt_run, plant twin, free pace) against a bare loop
   of the same guarded step and twin compiled in the same run, their rates' ratio
   (median of interleaved rounds; the forces of both are checked equal); and at
   realtime pace with a new configuration published every ``--swap-ms`` (applied half
   an interval later, away from the publisher's wake-up), the samples of the 100 us
   after each swap that started more than one period behind (against the same count at
   anchors a quarter interval after each swap: the machine's own lateness).
   ``--sources DIR`` measures another revision's sources the same way, e.g. before a
   change: ``git archive REV vabh_core/rt | tar -x -C /tmp/before``, then
   ``--sources /tmp/before/vabh_core/rt``; ``--c-only``: this part alone. Measured on a
   shared 2-core VM (load ~5): the loop at 0.94-0.95 of the bare loop (0.83-0.84 before
   the primitives), no late sample after 251 of 255 swaps, 0.05-0.12 a swap, as at the
   anchors between them (10.00 a swap before: the guard's clear zeroed 2 MB, its sample
   113-151 us late at the median).

These machines are shared VMs, not real-time systems: the figures are what they
give. Run inside a loopback-only namespace (part 2 speaks DDS):

    tools/in_netns.sh .venv/bin/python bench/rt.py [--realtime-s 60] [--bench-s 2]
    .venv/bin/python bench/rt.py --c-only [--sources DIR]
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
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
RT_SOURCES = ROOT / "vabh_core" / "rt"


def _c_array(name: str, a: np.ndarray) -> str:
    return f"static const double {name}[] = {{{', '.join(repr(float(x)) for x in a.ravel())}}};"


def bench_data(cfg: params.Config) -> str:
    """bench_data.h: the nominal plant twin, controller, guard and excitation period."""
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    q = synthesize(cfg)
    first = hardloop.loop_controller(0, q, enabled=True, safety=hardloop.safety_of(
        cfg.raw["vabh_controller"]), sample_rate_hz=cfg.sample_rate_hz, apply_from=0)
    exc = hardloop.excitation_period(cfg)
    lines = [f"#define BD_FS {cfg.sample_rate_hz!r}", f"#define BD_N_MODES {len(plant_d.A)}",
             f"#define BD_D {float(plant_d.D)!r}", f"#define BD_N_SECTIONS {q.n_sections}",
             f"#define BD_P {len(exc)}", f"#define BD_WINDOW {first.window_len}L",
             f"#define BD_FORCE_LIMIT_N {first.force_limit_n!r}",
             f"#define BD_ACCELERATION_LIMIT_M_S2 {first.acceleration_limit_m_s2!r}",
             f"#define BD_DIVERGENCE_RMS_M_S2 {first.divergence_rms_m_s2!r}",
             f"static const double bd_d = {float(q.d)!r};",
             *(_c_array(f"bd_{k}", np.asarray(getattr(plant_d, k))) for k in "ABC"),
             *(_c_array(f"bd_{k}", np.asarray(getattr(q, k))) for k in ("b1", "b2", "a1", "a2")),
             _c_array("bd_exc", exc)]
    return "\n".join(lines) + "\n"


def build_driver(cfg: params.Config, sources: Path, out: Path) -> Path:
    """bench/rt_loop_bench.c built against the loop's C in ``sources`` (as the extension is:
    -O2, the same capacities)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("part 0 needs a C compiler")
    (out / "bench_data.h").write_text(bench_data(cfg))
    srcs = sorted(str(p) for p in sources.glob("*.c") if p.name != "_rtloop.c")
    exe = out / "rt_loop_bench"
    subprocess.run([cc, "-std=c11", "-O2", "-DVABH_MAX_SECTIONS=401",
                    "-DVABH_WINDOW_CAPACITY=262144", f"-I{sources}", f"-I{out}",
                    str(ROOT / "bench" / "rt_loop_bench.c"), *srcs, "-o", str(exe), "-lm",
                    "-lpthread"], check=True)
    return exe


def c_ratio(exe: Path, n: int, rounds: int) -> dict:
    """The C loop's rate over the bare loop's, the median of interleaved rounds."""
    out = subprocess.run([str(exe), "ratio", str(n), str(rounds)], check=True,
                         capture_output=True, text=True).stdout.split()
    bare = [float(out[i + 1]) for i, w in enumerate(out) if w == "bare"]
    loop = [float(out[i + 1]) for i, w in enumerate(out) if w == "loop"]
    same = all(out[i + 1] == "1" for i, w in enumerate(out) if w == "same_forces")
    return {"bare": float(np.median(bare)), "loop": float(np.median(loop)),
            "ratio": float(np.median(np.array(loop) / np.array(bare))), "same_forces": same}


def c_swaps(exe: Path, seconds: float, interval_ms: float) -> dict:
    """Late samples in the 100 us after each swap at realtime pace (bench/rt_loop_bench.c)."""
    out = subprocess.run([str(exe), "swaps", str(seconds), str(interval_ms)], check=True,
                         capture_output=True, text=True).stdout.split()
    return {out[i]: float(out[i + 1]) for i in range(0, len(out), 2)}


def part0(cfg: params.Config, args: argparse.Namespace) -> None:
    fs = cfg.sample_rate_hz
    with tempfile.TemporaryDirectory() as d:
        exe = build_driver(cfg, Path(args.sources), Path(d))
        r = c_ratio(exe, args.samples, args.rounds)
        s = c_swaps(exe, args.swap_s, args.swap_ms)
    print(f"0. the loop's C ({args.sources}):")
    print(f"   C loop alone {r['loop'] / fs:.1f}x real time, bare loop of the same guarded "
          f"step and twin {r['bare'] / fs:.1f}x: ratio {r['ratio']:.2f} (median of "
          f"{args.rounds} interleaved rounds; forces {'equal' if r['same_forces'] else 'DIFFER'})")
    n, w = int(s["swaps"]), int(s["window_samples"])
    print(f"   realtime pace, a swap every {args.swap_ms:g} ms for {args.swap_s:g} s: {n} swaps, "
          f"late samples in the {w} samples (100 us) after them: {int(s['late_after_swaps'])} "
          f"({s['late_after_swaps'] / max(1, n):.2f} a swap, at worst "
          f"{int(s['worst_per_swap'])}); at as many anchors between swaps: "
          f"{int(s['late_at_control_anchors'])}; the swap's own sample started "
          f"{s['median_swap_delay_us']:.2f} us late (median), {s['worst_swap_delay_us']:.1f} "
          "us at worst")


def c_loop_alone(cfg: params.Config, n: int, arithmetic: str = "float64") -> dict:
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    q = synthesize(cfg)
    first = hardloop.loop_controller(0, q, enabled=True, safety=hardloop.safety_of(
        cfg.raw["vabh_controller"]), sample_rate_hz=cfg.sample_rate_hz, apply_from=0,
        arithmetic=arithmetic)
    loop = hardloop.HardLoop(cfg, first, plant_d=plant_d, ring_capacity=n, end_sample=n)
    loop.start()
    while not loop.finished:
        time.sleep(0.01)
    loop.stop()
    return loop.stats()


def realtime(cfg: params.Config, seconds: float) -> dict:
    """The loop at realtime pace for ``seconds``, drained as the supervisor drains it; its
    stats, and ``cpu_share``: the process's CPU over the wall from start to stop (the loop
    thread and the drain; the synthesis before it left out)."""
    plant_d = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    q = synthesize(cfg)
    first = hardloop.loop_controller(0, q, enabled=True, safety=hardloop.safety_of(
        cfg.raw["vabh_controller"]), sample_rate_hz=cfg.sample_rate_hz, apply_from=0)
    n = int(seconds * cfg.sample_rate_hz)
    loop = hardloop.HardLoop(cfg, first, plant_d=plant_d, pace="realtime", end_sample=n)
    cpu0, t0 = _cpu_s(), time.monotonic()
    warnings = loop.start()
    drained = 0
    while not loop.finished:
        drained += len(loop.drain().sample)  # a consumer, as the supervisor is
        time.sleep(0.01)
    loop.stop()
    share = (_cpu_s() - cpu0) / (time.monotonic() - t0)
    drained += len(loop.drain().sample)
    return {**loop.stats(), "drained": drained, "warnings": warnings, "cpu_share": share}


def daq_rate(params_file: Path, fs: float) -> params.Config:
    """``params_file``'s setup at a slow DAQ's sample rate ``fs``: the plant's modes, the
    excitation and the wedge's low-pass under its Nyquist, a coarser wedge (a quick
    synthesis)."""
    doc = yaml.safe_load(params_file.read_text())
    sp = doc["/**"]["ros__parameters"]
    sp["loop"]["sample_rate_hz"] = fs
    sp["plant"]["f_max_hz"] = min(sp["plant"]["f_max_hz"], fs / 2.5)
    doc["excitation_generator"]["ros__parameters"].update(
        f_min_hz=0.5, f_max_hz=min(500.0, fs / 10), period_s=2.0)
    ctrl = doc["vabh_controller"]["ros__parameters"]
    ctrl["f_lp_hz"] = min(ctrl["f_lp_hz"], fs / 5)
    ctrl["abh"]["n_elements"] = 300
    return params.parse(yaml.safe_dump(doc, sort_keys=False),
                        source=f"{params_file} at {fs:g} Hz")


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _realtime_line(r: dict, seconds: float) -> str:
    kept = "kept" if r["late"] == 0 and r["ring_drops"] == 0 else "NOT kept on this machine"
    return (f"realtime pace ({kept}), {seconds:g} s: {r['samples']} samples, "
            f"{100 * r['late_share']:.3f} % more than one period late ({r['late']}); lateness "
            f"min {r['late_min_us']:.2f} / mean {r['late_mean_us']:.2f} / p99 "
            f"{r['late_p99_us']} / max {r['late_max_us']:.0f} us, overflow (>= 1 ms) "
            f"{r['late_overflow']}; compute median {r['compute_median_ns']:.0f} ns; ring drops "
            f"{r['ring_drops']}; drained {r['drained']}; warnings {r['warnings'] or 'none'}")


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
    ap.add_argument("--daq-hz", type=float, default=5000.0,
                    help="part 3: a slow DAQ's sample rate")
    ap.add_argument("--daq-s", type=float, default=10.0, help="part 3: seconds at --daq-hz")
    ap.add_argument("--arithmetic-only", action="store_true",
                    help="part 1 in each arithmetic only")
    ap.add_argument("--rounds", type=int, default=3, help="parts 0, 1: rounds")
    ap.add_argument("--sources", default=str(RT_SOURCES),
                    help="part 0: the folder of the loop's C to measure")
    ap.add_argument("--swap-s", type=float, default=5.0, help="part 0: realtime seconds")
    ap.add_argument("--swap-ms", type=float, default=10.0,
                    help="part 0: a new configuration every this many ms")
    ap.add_argument("--c-only", action="store_true", help="part 0 alone")
    args = ap.parse_args()
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    fs = cfg.sample_rate_hz
    part0(cfg, args)
    if args.c_only:
        return 0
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
    print(f"3. {_realtime_line(r, args.realtime_s)}")
    print(f"   the process took {r['cpu_share']:.2f} of a core")
    daq = daq_rate(ROOT / "params" / "nominal.yaml", args.daq_hz)
    r = realtime(daq, args.daq_s)
    print(f"   at {args.daq_hz:g} Hz: the process took {r['cpu_share']:.2f} of a core; "
          f"{_realtime_line(r, args.daq_s)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
