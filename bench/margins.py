"""Benchmark: the loop margins' root refinement, every bracket at once against brentq.

Run: .venv/bin/python bench/margins.py

:func:`vabh_core.control.loop.margins` brackets the crossings of ``Im L`` and
``|L| - 1`` on a 20000-point grid, then refines each bracket. It refines them all
at once (``scipy.optimize.elementwise.find_root``); the baseline, timed in this
process on the same brackets, is what it did before: ``scipy.optimize.brentq``
bracket by bracket, one scalar evaluation of ``L`` per step. Printed: the
nominal design's margins at one block of delay both ways (median of 7), with
the plant given on the grid (as ``vabh optimize`` and ``vabh robust`` call it)
and without, their ratio, and the largest relative difference of the margins.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import scipy.optimize as so

from vabh_core import params
from vabh_core.control import loop
from vabh_core.control.design import design


def brentq_roots(fun, grid):
    vals = fun(grid)
    idx = np.flatnonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)
    scalar = lambda x: float(fun(np.array([x]))[0])  # noqa: E731
    return np.array([so.brentq(scalar, grid[i], grid[i + 1], xtol=1e-12, rtol=1e-13)
                     for i in idx])


def timed(call, n: int = 7) -> tuple[float, object]:
    times, out = [], None
    for _ in range(n):
        t = time.perf_counter()
        out = call()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    cfg = params.load("params/nominal.yaml")
    d = design(cfg, delay_search=False)
    pd, q, delay = d.plant_d, d.controller, cfg.block_size
    P = pd.freqresp(loop.margin_grid(cfg.sample_rate_hz))
    keys = ("gain_margin_db", "phase_margin_deg", "delay_margin_s")
    for label, kw in (("plant on the grid", {"P_on_grid": P}), ("plant evaluated", {})):
        new_s, new = timed(lambda kw=kw: loop.margins(pd, q, delay, **kw))
        ours, loop._roots = loop._roots, brentq_roots
        try:
            old_s, old = timed(lambda kw=kw: loop.margins(pd, q, delay, **kw))
        finally:
            loop._roots = ours
        diff = max(abs(getattr(new, k) - getattr(old, k)) / abs(getattr(old, k)) for k in keys)
        print(f"margins, {label}: all brackets at once {new_s * 1e3:7.1f} ms, brentq "
              f"{old_s * 1e3:7.1f} ms: {old_s / new_s:4.1f}x; largest relative difference "
              f"{diff:.1e}")


if __name__ == "__main__":
    main()
