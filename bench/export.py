"""Benchmark: ns per vabh_step of the exported C controller against the 10 µs budget.

Run: .venv/bin/python bench/export.py

Exports the nominal controller (N_CB = 20, 21 sections) in double and float,
compiles each with the system's C compiler (-O2) together with a driver that
times 5e6 calls with clock_gettime, and prints ns per call, its share of the
10 µs budget of a 100 kHz loop, and the ratio to a baseline in the same run:
a controller of one section (N_CB = 0 is not a VABH; one section is the floor).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import replace
from pathlib import Path

from vabh_core import params
from vabh_core.control import export as ex
from vabh_core.control.controller import synthesize

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "vabh_controller.h"
int main(void) {
    vabh_state s; struct timespec t0, t1; volatile double sink = 0; double x = 0.0;
    const long n = 5000000; long i;
    vabh_reset(&s);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (i = 0; i < n; ++i) { x = (i % 97) * 1e-3 - 0.05; sink += vabh_step(&s, x); }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.3f\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / n);
    return sink == 12345.0;
}
"""


def ns_per_step(cfg, q, *, float32: bool) -> float:
    cc = shutil.which("cc") or shutil.which("gcc")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        ex.export(cfg, q, d, float32=float32)
        (d / "bench.c").write_text(DRIVER)
        # the header's build line: libm for the guard's sqrt and fabs
        subprocess.run([cc, "-std=c99", "-O2", "-o", str(d / "bench"), str(d / "bench.c"),
                        str(d / "vabh_controller.c"), "-lm"], check=True)
        return float(subprocess.run([str(d / "bench")], capture_output=True, text=True,
                                    check=True).stdout)


def main() -> None:
    cfg = params.load("params/nominal.yaml")
    q = synthesize(cfg)
    one = replace(q, b1=q.b1[:1], b2=q.b2[:1], a1=q.a1[:1], a2=q.a2[:1])
    base = ns_per_step(cfg, one, float32=False)
    for f32 in (False, True):
        t = ns_per_step(cfg, q, float32=f32)
        kind = "float " if f32 else "double"
        print(f"{kind} N_CB = 20 ({q.n_sections} sections): {t:7.1f} ns/step = "
              f"{t / 1e4 * 100:.2f} % of the 10 µs budget; {t / base:.1f}x a 1-section "
              f"controller ({base:.1f} ns)")


if __name__ == "__main__":
    main()
