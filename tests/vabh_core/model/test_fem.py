"""FE model against analytic beam theory and structural properties."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from vabh_core.model import structures as st
from vabh_core.model.fem import Section, abh_thickness, frame, uniform_thickness
from vabh_core.model.modes import normal_modes

BETA_L = np.array([1.875104068711961, 4.694091132974175, 7.854757438237613, 10.99554073487547])
# Hermite cubics overestimate a bending frequency by (beta h)^4 / 1440 to leading order
# (checked against the mesh sequence below).
HERMITE_C = 1.0 / 1440
# The assembled K's own rounding: each entry is rounded once, and the smooth low
# modes feel it through the cancellation of the rigid motions in every element
# (relative error ~ eps (L / h)^4 / sqrt(n_el)). Measured at 400 elements: 2.2e-8
# on mode 1, identical under the default, Haswell, Prescott and Sandybridge
# OpenBLAS kernels (modes.py: the solver adds 1e-12); bound with a 5x margin.
K_ROUNDING = 1e-7


def _cantilever(cfg, n_el, axial=False):
    part = st.beam_part(cfg.beam, None, f_max_hz=10.0, n_elements=n_el, axial=axial)
    model, _ = st.assemble([part])
    return model


def _analytic(cfg):
    b = cfg.beam
    EI = b.youngs_modulus_pa * b.width_m * b.thickness_m**3 / 12
    rA = b.density_kg_m3 * b.width_m * b.thickness_m
    return BETA_L**2 / b.length_m**2 * np.sqrt(EI / rA)


def _mesh_error(cfg, n_el):
    return (BETA_L * cfg.beam.length_m / n_el / cfg.beam.length_m) ** 4 * HERMITE_C


def test_cantilever_bending_frequencies_at_paper_mesh(cfg):
    """Beam theory within the mesh's own error plus the rounding of K, on any BLAS."""
    n_el = cfg.beam.n_elements
    w, _ = normal_modes(*(lambda m: (m.M, m.K))(_cantilever(cfg, n_el)), f_max_hz=2000.0)
    err = np.abs(w[:4] / _analytic(cfg) - 1)
    assert np.all(err < _mesh_error(cfg, n_el) + K_ROUNDING), err


def test_mesh_convergence_is_fourth_order(cfg):
    errs = []
    for n in (8, 16, 32):
        m = _cantilever(cfg, n)
        w, _ = normal_modes(m.M, m.K, f_max_hz=5000.0)
        errs.append(w[:4] / _analytic(cfg) - 1)
        # the leading term, up to the next one: O((beta h)^2) relative to it, with a
        # coefficient of 0.05 (mode 4) to 0.11 (mode 1) measured here; bound 0.2
        bh2 = (BETA_L / n) ** 2
        assert np.all(np.abs(errs[-1] / _mesh_error(cfg, n) - 1) < 0.2 * bh2), (n, errs[-1])
    e3 = np.array([e[3] for e in errs])
    rates = np.log2(e3[:-1] / e3[1:])
    assert np.all(rates > 3.5)  # Hermite cubics: O(h^4) in frequency


def test_axial_frequencies(cfg):
    m = _cantilever(cfg, 200, axial=True)
    w, Phi = normal_modes(m.M, m.K, f_max_hz=20000.0)
    u_share = np.array([np.sum(Phi[0::3, k] ** 2) / np.sum(Phi[:, k] ** 2) for k in range(len(w))])
    w_ax = np.sort(w[u_share > 0.99])[:2]
    c = np.sqrt(cfg.beam.youngs_modulus_pa / cfg.beam.density_kg_m3)
    exact = (2 * np.arange(1, 3) - 1) * np.pi * c / (2 * cfg.beam.length_m)
    # linear axial elements: (k h)^2 / 24 = 2.3e-5 on the second mode at 200 elements
    assert np.allclose(w_ax, exact, rtol=1e-4)


def test_matrices_symmetric_definite_and_free_null_space(cfg):
    sec = Section(cfg.beam.youngs_modulus_pa, cfg.beam.density_kg_m3, cfg.beam.width_m,
                  abh_thickness(0.006, 1.0, 1.0, 2.0))
    fm = frame(np.linspace(1.0, 1.99, 31), sec)
    M, K = fm.M.toarray(), fm.K.toarray()
    # einsum forms (i, j) and (j, i) from the same products: symmetric to the last bit;
    # 1e-14 allows a different summation order on another CPU
    assert np.allclose(M, M.T, rtol=0, atol=1e-14 * abs(M).max())
    assert np.allclose(K, K.T, rtol=0, atol=1e-14 * abs(K).max())
    assert np.linalg.eigvalsh(M).min() > 0
    lamK = np.linalg.eigvalsh(K / abs(K).max())
    assert lamK.min() > -1e-12  # dense eigvalsh: |error| <= n eps ||K|| (n = 93)
    # free-free: three rigid motions (u translation, v translation, rotation)
    x = fm.x_nodes
    R = np.zeros((fm.n_dofs, 3))
    R[0::3, 0] = 1.0
    R[1::3, 1] = 1.0
    R[1::3, 2] = x - x[0]
    R[2::3, 2] = 1.0
    # a rigid motion (up to 1 m of lever) against rounded entries: ~eps |K| |R|; 1e-9 is
    # far below any elastic force of a real deformation
    assert np.abs(K @ R).max() < 1e-9 * abs(K).max()
    # null space exactly 3-dimensional (on a uniform free beam, well conditioned)
    fu = frame(np.linspace(0.0, 1.0, 11), Section(210e9, 7800.0, 0.02, uniform_thickness(0.006)))
    lam = sla.eigh(fu.K.toarray(), fu.M.toarray(), eigvals_only=True)
    # rigid eigenvalues sit at eps lambda_max (dense), the first elastic one at 1e-4 of it
    assert np.sum(np.abs(lam) < 1e-6 * lam.max()) == 3
    assert lam[3] > 1.0


def test_wedge_mass_equals_analytic_integral(cfg):
    abh = cfg.controller.abh
    fm = st.wedge_frame(cfg.beam, abh, None)
    ones_v = np.zeros(fm.n_dofs)
    ones_v[1::3] = 1.0
    # Gauss quadrature is exact for this polynomial: only summation round-off (800 terms)
    assert ones_v @ (fm.M @ ones_v) == pytest.approx(st.wedge_mass(cfg.beam, abh), rel=1e-12)


def test_uniform_section_layer_stiffness_parallel_axis():
    from vabh_core.model.fem import Layer

    s = Section(1.0, 1.0, 1.0, uniform_thickness(2.0), Layer(0.5, 3.0, 0.0))
    EA, EI, rA, EA_d, EI_d = s.rigidities(np.array([0.0]))
    # two layers 0.5 thick centred at ±1.25: 2 * 3 * (0.5^3/12 + 0.5 * 1.25^2)
    assert EI_d[0] == pytest.approx(2 * 3 * (0.5**3 / 12 + 0.5 * 1.25**2))  # closed form
    assert EA_d[0] == pytest.approx(3.0)


def test_damping_is_modal_and_passive(cfg, coarse):
    c, abh = coarse
    part = st.wedge_part(c.beam, abh, c.layer, f_max_hz=c.damping_f_max_hz)
    C = part.damping.matrix()
    assert np.allclose(C, C.T)
    assert np.linalg.eigvalsh(C).min() > -1e-12 * abs(C).max()  # PSD to eigvalsh's n eps
    free = part.free
    w, Phi = normal_modes(part.frame.M[np.ix_(free, free)], part.frame.K[np.ix_(free, free)],
                          rigid=part.rigid_modes(),
                          f_max_hz=c.damping_f_max_hz)
    Cm = Phi.T @ C[np.ix_(free, free)] @ Phi
    # C and the modes come from one eigensolve; re-projecting costs the modes' M-orthonormality
    # (1e-12 here, modes.py) times the spread of frequencies: 1e-8 with room
    assert np.allclose(np.diag(Cm), 2 * part.damping.xi * w, rtol=1e-8, atol=1e-10)
    assert np.abs(Cm - np.diag(np.diag(Cm))).max() < 1e-8 * np.abs(Cm).max()
    # layer strain energy mixes the two ratios: between xi_ABH and xi_d
    flex = part.damping.xi[part.damping.omega > 1.0]
    # a convex mix of the two ratios, up to its own rounding (one ulp of 0.05)
    assert np.all(flex >= abh.damping_ratio - 1e-15)
    assert np.all(flex <= c.layer.damping_ratio + 1e-15)
    assert spla.norm(part.frame.K - part.frame.K.T) < 1e-14 * spla.norm(part.frame.K)  # as M
