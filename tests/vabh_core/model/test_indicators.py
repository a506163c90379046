"""Indicators: modal superposition against the direct solve, the reflection of a free end,
the cut-on frequency."""

import numpy as np
import pytest

from vabh_core.model import indicators as ind
from vabh_core.model import structures as st


def test_modal_superposition_matches_direct(coarse):
    c, abh = coarse
    f = np.linspace(1.0, 1000.0, 80)
    for vabh in (False, True):
        m = st.beam_with_abh(c, abh, vabh=vabh)
        sol = ind.modal_solution(m, f_basis_hz=20000.0)
        X = sol.response(m.dofs["tip"], [m.dofs["tip"]], f)[:, 0]
        D = ind.frf_direct(m, m.dofs["tip"], [m.dofs["tip"]], f)[:, 0]
        # modes up to 20 kHz for responses below 1 kHz: truncation ~1e-7 with the static
        # residual; the dense direct solve is exact to ~1e-10
        assert np.max(np.abs(X - D)) / np.max(np.abs(D)) < 1e-6


def test_reflection_of_undamped_free_end_is_one(cfg):
    b = cfg.beam
    part = st.beam_part(b, None, f_max_hz=1.0, n_elements=200)
    part = st.Part(part.name, part.frame, part.fixed,
                   st.ModalDamping(part.damping.U[:, :0], part.damping.d[:0],
                                   part.damping.omega[:0], part.damping.xi[:0]))
    model, maps = st.assemble([part])
    model = st._finish([part], maps, model, {})
    sol = ind.modal_solution(model, f_basis_hz=50000.0)
    EI = b.youngs_modulus_pa * b.width_m * b.thickness_m**3 / 12
    rA = b.density_kg_m3 * b.width_m * b.thickness_m
    f = np.array([103.0, 251.0, 517.0, 888.0])
    R = ind.reflection_coefficient(model, sol, f, EI=EI, rhoA=rA, x_exc=0.1, x_meas=(0.3, 0.8))
    # the two-point wave split assumes exact Euler-Bernoulli waves: the 200-element mesh's
    # dispersion error at 888 Hz, (k h)^4 / 1440 ~ 1e-7, and the near field at 0.3 m from the
    # source (e^-k x < 1e-4) bound |R| - 1; 1e-3 with room
    assert np.allclose(R, 1.0, atol=1e-3)


def test_f_cut_formula():
    # f_cut = h0 / (2 pi L^2) sqrt(40 E / (12 rho)), quadratic in 1/L
    a = ind.f_cut(0.006, 1.0, 210e9, 7800.0)
    # the closed form, computed another way: pytest's default rel 1e-6 is round-off room
    assert a == pytest.approx(0.006 / (2 * np.pi) * np.sqrt(40 * 210e9 / (12 * 7800.0)))
    assert ind.f_cut(0.006, 2.0, 210e9, 7800.0) == pytest.approx(a / 4)
