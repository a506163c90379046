"""Benchmark: nominal design time and FRF speed against python-control.

Run: .venv/bin/python bench/design.py

1. Nominal design (FE wedge, Craig-Bampton, sections, loop poles, margins,
   attenuation), median of 5, against the 2 s target.
2. A 2000-point tip FRF of the paper-mesh beam + ABH (400 + 800 elements,
   Section 3 damping), 1-1000 Hz. Our method: modal superposition on the
   projected complex modes (one eig, then a vectorized sum). python-control:
   ``frequency_response`` of the same state space (the projected modal model,
   2 r states; the 7200-state physical companion form is neither tractable
   nor accurate in double precision, see tests/vabh_core/model/test_formulation.py).
   Both are timed in this process; the ratio and their agreement are printed.
   The exact sparse direct solve (frf_direct) on 40 of the frequencies shows
   what the modal truncation costs in accuracy.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import control
import numpy as np

from vabh_core import params
from vabh_core.control.design import design
from vabh_core.model import indicators as ind
from vabh_core.model import structures as st


def timed(fn, repeat=1):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return out, statistics.median(ts)


def main() -> None:
    cfg = params.load("params/nominal.yaml")
    _, t_design = timed(lambda: design(cfg), repeat=5)
    print(f"nominal design: {t_design:.3f} s (target <= 2 s, ratio {t_design / 2.0:.2f})")

    abh = replace(cfg.controller.abh, damping_ratio=cfg.beam.damping_ratio)
    model, t_model = timed(lambda: st.beam_with_abh(cfg, abh, layer=True))
    print(f"paper-mesh beam+ABH: {model.n} DOFs, assembled with damping in {t_model:.2f} s")
    f = np.linspace(1.0, 1000.0, 2000)
    tip = model.dofs["tip"]

    def ours():
        sol = ind.modal_solution(model, f_basis_hz=20000.0)
        return sol, sol.response(tip, [tip], f)[:, 0]

    (sol, X), t_total = timed(ours, repeat=3)
    r = sol.r
    A = np.block([[np.zeros((r, r)), np.eye(r)], [-np.diag(sol.omega**2), -(
        (sol.Phi.T @ model.U) * model.d) @ (sol.Phi.T @ model.U).T]])
    B = np.concatenate([np.zeros(r), sol.Phi[tip]])[:, None]
    C = np.concatenate([sol.Phi[tip], np.zeros(r)])[None, :]
    static = sol.response(tip, [tip], np.array([0.0]))[0, 0] - (
        C @ np.linalg.solve(-A, B))[0, 0]
    sys = control.ss(A, B, C, np.array([[static.real]]))
    def on_state_space():  # our evaluation of the same (A, B, C, D): eig once, then a sum
        lam, V = np.linalg.eig(A)
        g = np.linalg.solve(V, B[:, 0])
        cv = C[0] @ V
        return (g * cv / (2j * np.pi * f[:, None] - lam)).sum(axis=1) + static.real

    X2, t_ours = timed(on_state_space, repeat=3)
    n_pc = 2000
    t = time.perf_counter()
    resp = control.frequency_response(sys, 2 * np.pi * f[:n_pc])
    t_pc = time.perf_counter() - t
    Y = np.asarray(resp.complex).ravel()
    err = np.max(np.abs(Y - X2[:n_pc]) / np.abs(X2[:n_pc]))
    t_pc_full = t_pc * len(f) / n_pc
    # who is right where they differ: a dense LU solve of the same state space
    worst = np.argsort(-np.abs(Y - X2[:n_pc]) / np.abs(X2[:n_pc]))[:5]
    ref = np.array([(C @ np.linalg.solve(2j * np.pi * f[k] * np.eye(2 * r) - A, B))[0, 0]
                    + static.real for k in worst])
    e_ours = np.max(np.abs(X2[worst] / ref - 1))
    e_pc = np.max(np.abs(Y[worst] / ref - 1))
    print(f"modal model (eigsh + projection + complex modes + 2000-point sum): {t_total:.3f} s")
    print(f"FRF, 2000 points, same {2 * r}-state model: ours {t_ours:.3f} s (incl. eig), "
          f"python-control {t_pc_full:.3f} s -> {t_pc_full / t_ours:.1f}x faster, "
          f"max relative difference {err:.1e}")
    print(f"  at the 5 worst frequencies ({f[worst].min():.0f}-{f[worst].max():.0f} Hz), against a "
          f"dense solve: ours {e_ours:.1e}, python-control {e_pc:.1e}")
    sub = f[:: len(f) // 40]
    (D), t_dir = timed(lambda: ind.frf_direct(model, tip, [tip], sub)[:, 0])
    e_trunc = np.max(np.abs(sol.response(tip, [tip], sub)[:, 0] - D)) / np.max(np.abs(D))
    print(f"exact sparse direct solve: {t_dir / len(sub) * 1e3:.1f} ms/frequency; modal "
          f"truncation error vs it {e_trunc:.1e} (normwise, 1-1000 Hz)")


if __name__ == "__main__":
    main()
