"""Benchmark: `vabh optimize` on the default problem, against the paper's nominal VABH.

Run: .venv/bin/python bench/optimize.py [--budget N] [--seed S]

Nominal rig (params/nominal.yaml, 200 µs loop delay); free L_ABH, xi_ABH,
E_ABH, f_LP and gain; band objective (RMS acceleration over 5-500 Hz for the
bench's multisine); gain margin >= 6 dB, delay margin >= 400 µs. Prints the
gain over the nominal (dB), the constraints at the optimum, the time, and the
Pareto front of objective against delay margin the search found. Targets:
>= 3 dB over the nominal in <= 5 minutes on this machine; the baseline in the
same process is one design evaluation, so the time is also given in designs.
"""

from __future__ import annotations

import argparse
import time

from vabh_core import params
from vabh_core.workflows import optimize as op


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg = params.load("params/nominal.yaml")
    free = [op.parse_free(n) for n in op.DEFAULT_FREE]
    cons = op.default_constraints(cfg, min_gain_margin_db=6.0, min_delay_margin_s=400e-6)
    problem = op.Problem(cfg, free, constraints=cons)
    t = time.perf_counter()
    problem.evaluate(op.nominal_values(cfg, free))
    one = time.perf_counter() - t
    t = time.perf_counter()
    r = op.optimize(problem, budget=args.budget, seed=args.seed)
    wall = time.perf_counter() - t
    j = op.to_json(r)
    print(op.summary(j))
    gain = j["gain_over_nominal_db"]
    print(f"gain over the nominal VABH: {gain:+.2f} dB (target >= 3 dB)"
          if gain is not None else "no feasible optimum")
    print(f"time: {wall:.0f} s for {len(r.evaluations)} designs "
          f"({wall / one:.0f} serial design evaluations of {one:.2f} s; target <= 300 s)")
    print("Pareto front, delay margin (µs) -> objective (dB):")
    for p in j["pareto_delay_margin"][:: max(1, len(j["pareto_delay_margin"]) // 12)]:
        print(f"  {p['delay_margin_s'] * 1e6:8.0f}  {p['objective_db']:6.2f}")


if __name__ == "__main__":
    main()
