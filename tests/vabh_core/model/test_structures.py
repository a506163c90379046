"""Structures: the experimental plant (collocation, passivity, modal truncation) and the
wedge's geometry against closed forms."""

import numpy as np
import pytest
import scipy.linalg as sla

from vabh_core.model import indicators as ind
from vabh_core.model import structures as st
from vabh_core.workflows import study


def test_plant_is_collocated_pole_zero_alternation(cfg):
    m = st.experimental_model(cfg)
    K, M = m.K.toarray(), m.M.toarray()
    poles = np.sqrt(np.abs(sla.eigh(K, M, eigvals_only=True)))
    keep = np.setdiff1d(np.arange(m.n), [m.dofs["shaker"]])
    zeros = np.sqrt(np.abs(sla.eigh(K[np.ix_(keep, keep)], M[np.ix_(keep, keep)],
                                    eigvals_only=True)))
    lim = 2 * np.pi * 3000
    p, z = poles[poles < lim], zeros[zeros < lim]
    # interlacing: p1 < z1 < p2 < z2 < ...
    assert np.all(p[:-1] < z[: len(p) - 1]) and np.all(z[: len(p) - 1] < p[1:])


def test_plant_receptance_phase_in_minus_180_0(cfg):
    plant = st.experimental_plant(cfg)
    f = np.linspace(plant.frequency_hz[0] * 1.01, 1000.0, 5000)
    receptance = plant.freqresp(f) / -((2 * np.pi * f) ** 2)
    ph = np.degrees(np.angle(receptance))
    # passive collocated receptance: phase in [-180, 0]; 1e-9 deg is angle()'s rounding
    assert ph.min() >= -180.0 and ph.max() <= 1e-9
    assert plant.frequency_hz[0] < 20.0  # "the one below 20 Hz"


def test_plant_truncation_is_accurate_below_1khz(cfg):
    m = st.experimental_model(cfg)
    plant = st.experimental_plant(cfg)
    undamped = st.PlantModal(plant.omega, 0 * plant.xi, plant.b)
    f = np.array([5.0, 50.0, 123.0, 333.0, 777.0])
    sh = m.dofs["shaker"]
    K, M = m.K.toarray(), m.M.toarray()
    direct = np.array([-(2 * np.pi * x) ** 2 * np.linalg.solve(K - (2 * np.pi * x) ** 2 * M,
                                                              np.eye(m.n)[sh])[sh] for x in f])
    # the modes above plant.f_max_hz (20 kHz) are left out: their static share below 1 kHz
    # is (1 kHz / 20 kHz)^2 of their modal mass, ~1e-5 of the response; bound 1e-4
    assert np.allclose(undamped.freqresp(f), direct, rtol=1e-4)


@pytest.mark.parametrize("length_m", [0.01, 1.0, 2.0])
def test_length_rule_wedges_against_closed_forms(cfg, length_m):
    """x0 / L_ABH held: the FE wedge's mass is the analytic integral, its tip is
    h0 (x0/L)^m = 0.6 µm for every length, and f_cut scales as 1 / L_ABH^2."""
    base, rule = study.length_rule(cfg)
    assert "0.6 µm" in rule
    c = base.with_controller(**{"abh.length_m": length_m})
    a = c.controller.abh
    # closed forms against the model's own arithmetic: round-off room only (rel 1e-12 for
    # sums of up to 800 terms, 1e-9 for a tip thickness that is a difference of near-equals)
    assert a.x0_m == pytest.approx(0.01 * length_m, rel=1e-12)
    fm = st.wedge_frame(c.beam, a, None)
    ones_v = np.zeros(fm.n_dofs)
    ones_v[1::3] = 1.0
    rho_b_h0 = a.density_kg_m3 * c.beam.width_m * c.beam.thickness_m
    closed = rho_b_h0 * length_m * (1 - 0.01 ** 3) / 3  # ∫ ρ b h0 (x/L)^2 dx from x0 to L
    assert ones_v @ (fm.M @ ones_v) == pytest.approx(closed, rel=1e-12)
    h_tip = c.beam.thickness_m * ((c.beam.length_m + length_m - fm.x_nodes[-1]) / length_m) ** 2
    assert h_tip == pytest.approx(0.6e-6, rel=1e-9)
    f1 = ind.f_cut(c.beam.thickness_m, 1.0, a.youngs_modulus_pa, a.density_kg_m3)
    r = study.run(cfg, "abh.length_m", [length_m], None, progress=False)
    assert r["values"][0]["cut_on_hz"] == pytest.approx(f1 / length_m**2, rel=1e-12)
