"""Experimental plant (collocation), indicators and params errors."""

import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg as sla

from vabh_core import params
from vabh_core.errors import ParamsError
from vabh_core.model import indicators as ind
from vabh_core.model import structures as st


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


def test_params_errors_name_the_key(tmp_path):
    with pytest.raises(ParamsError, match="unknown parameter 'abh.lenght_m'"):
        params.parse("vabh_controller:\n  ros__parameters:\n    abh:\n      lenght_m: 1.0\n")
    with pytest.raises(ParamsError, match="n_cb"):
        params.parse("vabh_controller:\n  ros__parameters:\n    n_cb: -3\n")
    with pytest.raises(ParamsError, match="not valid YAML"):
        params.parse("a: [1, 2\n")
    with pytest.raises(ParamsError, match="must be finite"):
        params.parse("vabh_controller:\n  ros__parameters:\n    f_lp_hz: .nan\n")
    with pytest.raises(ParamsError, match="expected a boolean"):
        params.parse("vabh_controller:\n  ros__parameters:\n    enabled: 3\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    beam:\n      colour: red\n")
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "design", "--params", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "beam.colour" in r.stderr


def test_design_json_cli(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vabh.cli", "design", "--params",
                        "params/nominal.yaml", "--json", "--out", str(tmp_path)],
                       capture_output=True, text=True, check=True)
    j = json.loads(r.stdout)
    assert j["controller"]["stable"] and j["controller"]["order"] == 42
    assert j["controller"]["loop_delay_s"] == pytest.approx(2e-4)
    assert {"mode", "frequency_hz", "attenuation_db"} <= set(j["attenuation"][0])
    assert j["cut_on_hz"] == pytest.approx(ind.f_cut(0.006, 1.0, 210e9, 7800.0))
    ctrl = json.loads((tmp_path / "controller.json").read_text())
    assert len(ctrl["sections"]) == 21 and ctrl["sample_rate_hz"] == 100000.0
    assert (tmp_path / "frf.png").stat().st_size > 1000
