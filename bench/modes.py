"""Accuracy of the normal modes: against beam theory, and between BLAS kernels.

Prints, for the paper's 400-element cantilever, the error of the four lowest
bending frequencies beyond the mesh's own (beta h)^4 / 1440, with
``vabh_core.model.modes.normal_modes`` and with a dense ``scipy.linalg.eigh(K, M)``
(the baseline, in the same run); then the spread of the experimental plant's
frequencies and of the controller's response across OpenBLAS kernels, each
computed in a process of its own (``OPENBLAS_CORETYPE`` is read at start-up);
then the time of both solvers on the plant.

    .venv/bin/python bench/modes.py [--kernels default,Haswell,Prescott,Sandybridge]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from vabh_core import params
from vabh_core.control.controller import synthesize
from vabh_core.model import structures as st
from vabh_core.model.modes import normal_modes

ROOT = Path(__file__).resolve().parents[1]

BETA_L = np.array([1.875104068711961, 4.694091132974175, 7.854757438237613, 10.99554073487547])


def cantilever_errors(cfg: params.Config) -> dict:
    b = cfg.beam
    part = st.beam_part(b, None, f_max_hz=10.0, n_elements=b.n_elements, axial=False)
    m, _ = st.assemble([part])
    EI = b.youngs_modulus_pa * b.width_m * b.thickness_m**3 / 12
    rA = b.density_kg_m3 * b.width_m * b.thickness_m
    exact = BETA_L**2 / b.length_m**2 * np.sqrt(EI / rA)
    mesh = (BETA_L / b.n_elements) ** 4 / 1440
    w_new, _ = normal_modes(m.M, m.K, f_max_hz=2000.0)
    w_dense = np.sqrt(sla.eigh(m.K.toarray(), m.M.toarray(), eigvals_only=True)[:4])
    return {"vabh": (w_new[:4] / exact - 1 - mesh).tolist(),
            "dense eigh": (w_dense / exact - 1 - mesh).tolist()}


def snapshot() -> dict:
    """What one kernel computes: plant frequencies, controller response, cantilever."""
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    p = st.experimental_plant(cfg)
    f = np.geomspace(1.0, 40000.0, 200)
    q = synthesize(cfg)
    return {"omega": p.omega.tolist(), "b2": (p.b**2).tolist(),
            "Q": np.abs(q.freqresp(f)).tolist(), "cantilever": cantilever_errors(cfg)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kernels", default="default,Haswell,Prescott,Sandybridge")
    ap.add_argument("--snapshot", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.snapshot:
        print(json.dumps(snapshot()))
        return 0
    runs = {}
    for k in args.kernels.split(","):
        env = dict(os.environ)
        env.pop("OPENBLAS_CORETYPE", None)
        if k != "default":
            env["OPENBLAS_CORETYPE"] = k
        r = subprocess.run([sys.executable, __file__, "--snapshot"], env=env, check=True,
                           capture_output=True, text=True)
        runs[k] = json.loads(r.stdout)
    print("cantilever, 400 elements: error beyond the mesh's (beta h)^4/1440, modes 1-4")
    for k, r in runs.items():
        for solver, e in r["cantilever"].items():
            print(f"  {k:12s} {solver:11s} " + " ".join(f"{v:+.2e}" for v in e))
    base = runs[next(iter(runs))]
    print(f"spread against {next(iter(runs))} (largest relative difference)")
    for k, r in list(runs.items())[1:]:
        d = {key: float(np.max(np.abs(np.array(r[key]) / np.array(base[key]) - 1)))
             for key in ("omega", "b2", "Q")}
        print(f"  {k:12s} plant frequencies {d['omega']:.1e}, modal constants {d['b2']:.1e}, "
              f"controller |Q| {d['Q']:.1e}")
    cfg = params.load(ROOT / "params" / "nominal.yaml")
    m = st.experimental_model(cfg)
    t = time.perf_counter()
    normal_modes(m.M, m.K, f_max_hz=cfg.plant.f_max_hz)
    t_new = time.perf_counter() - t
    t = time.perf_counter()
    sla.eigh(m.K.toarray(), m.M.toarray())
    t_dense = time.perf_counter() - t
    print(f"plant modes: {t_new * 1e3:.0f} ms (dense eigh {t_dense * 1e3:.0f} ms, "
          f"ratio {t_new / t_dense:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
