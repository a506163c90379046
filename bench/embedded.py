"""Benchmark: instructions per sample of the microcontroller exports under QEMU.

Run: .venv/bin/python bench/embedded.py

For each target (cortex-m7, cortex-m4f, cortex-m3) and each arithmetic
(float64, float32, q31), exports the nominal controller (N_CB = 20, 21 sections),
cross-compiles it with the header's flags and runs it under qemu-system-arm
with ``-icount shift=0``: one virtual ns per instruction, the SysTick at the
boards' 25 MHz, so one tick is 40 instructions. It prints the instructions per
``vabh_step`` and per ``vabh_step_guarded`` (a driver loop's own instructions
subtracted), beside the cycle budget of one sample at the design's rate on a
stated clock. These are INSTRUCTION counts, not cycles: QEMU is not cycle
accurate; a Cortex-M takes 1 to ~3 cycles per instruction here (loads, FPU
latency, flash wait states). The cost of a section is the difference with a
one-section controller in the same run.

Then, what a lower rate costs: the nominal design's attenuation per resonance
with one sample of loop delay (a per-sample interrupt) at 100, 50, 25 and 10 kHz.
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from vabh_core import params
from vabh_core.control import realization as rz
from vabh_core.control import targets as tg
from vabh_core.control.controller import synthesize
from vabh_core.control.design import controller_parameters, design

N_TIMED = 1000


def instructions(q, par, t, precision):
    """(instructions per vabh_step, per vabh_step_guarded) under QEMU."""
    r = rz.realize(q, precision, acceleration_limit_m_s2=par["acceleration_limit_m_s2"],
                   force_limit_n=par["force_limit_n"])
    a = np.random.default_rng(0).standard_normal(97)
    with tempfile.TemporaryDirectory() as tmp:
        tg.write(r, t, par, Path(tmp))
        run = tg.qemu_run(Path(tmp), r, t, rz.from_si(r, a), rz.from_si(r, a[:4]),
                          n_timed=N_TIMED)
    return run.instructions_step, run.instructions_guarded


def main() -> int:
    why = tg.toolchain_missing()
    if why:
        print(f"bench/embedded.py: {why}", file=sys.stderr)
        return 1
    cfg = params.load("params/nominal.yaml")
    q = synthesize(cfg)
    one = replace(q, b1=q.b1[:1], b2=q.b2[:1], a1=q.a1[:1], a2=q.a2[:1])
    par = controller_parameters(cfg)
    fs = cfg.sample_rate_hz
    print(f"instructions per sample under QEMU (-icount shift=0), N_CB = 20 "
          f"({q.n_sections} sections), {N_TIMED} samples each: an INSTRUCTION count, not cycles")
    print(f"{'target':11s} {'arith':8s} {'step':>7s} {'guarded':>8s} {'/section':>9s}  "
          f"budget at {fs / 1e3:g} kHz    fits if CPI <=   max rate at CPI 1")
    for t in tg.TARGETS.values():
        budget = t.clock_hz / fs
        for p in ("float64", "float32", "q31"):
            step, guarded = instructions(q, par, t, p)
            base, _ = instructions(one, par, t, p)
            per = (step - base) / (q.n_sections - 1)
            soft = "" if p in t.fast else "  (software arithmetic)"
            print(f"{t.name:11s} {p:8s} {step:7.0f} {guarded:8.0f} {per:9.1f}  "
                  f"{budget:6.0f} cycles at {t.clock_note:22s} {budget / guarded:5.2f}   "
                  f"{t.clock_hz / guarded / 1e3:7.1f} kHz{soft}")
    print()
    print("what a lower rate costs: attenuation (dB) per resonance, one sample of delay")
    rows = []
    for rate in (100e3, 50e3, 25e3, 10e3):
        c = replace(cfg, sample_rate_hz=rate)
        d = design(c, delay_samples=1, delay_search=False)
        rows.append((rate, [a.attenuation_db for a in d.attenuation], d.attenuation))
    modes = rows[0][2]
    print("  rate     " + " ".join(f"{a.frequency_hz:7.1f}" for a in modes) + "  (Hz)")
    for rate, att, _ in rows:
        print(f"  {rate / 1e3:4.0f} kHz " + " ".join(f"{v:7.2f}" for v in att))
    return 0


if __name__ == "__main__":
    sys.exit(main())
