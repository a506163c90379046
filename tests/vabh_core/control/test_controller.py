"""Craig-Bampton VABH, low-pass, Tustin sections, loop stability and margins."""

from dataclasses import replace

import numpy as np
import pytest
import scipy.signal as sig

from vabh_core.control import controller as ct
from vabh_core.control import loop as lp
from vabh_core.control.design import design
from vabh_core.errors import DesignError, UnstableLoopError
from vabh_core.model import formulation as fo
from vabh_core.model import structures as st
from vabh_core.model.reduction import craig_bampton, siso_partition


@pytest.fixture(scope="module")
def nominal(cfg):
    return design(cfg)


def test_static_gain_equals_wedge_mass(cfg, nominal):
    m = st.wedge_mass(cfg.beam, cfg.controller.abh)
    q = nominal.controller
    # the static mass is a sum of element masses: summation round-off only
    assert q.continuous.cb.mass == pytest.approx(m, rel=1e-12)
    assert q.continuous.freqresp(np.array([0.0])).real[0] == pytest.approx(m, rel=1e-12)
    assert q.dc_gain() == pytest.approx(m, rel=1e-8)  # poles crowd z = 1 at 100 kHz


def test_cb_with_all_modes_equals_literal_siso_formulation(cfg):
    abh = replace(cfg.controller.abh, n_elements=12, truncation_m=0.2)
    fm = st.wedge_frame(cfg.beam, abh, None)
    I, B = siso_partition(fm)
    cb = craig_bampton(fm, n_cb=len(I), xi=0.0)
    keep = np.concatenate([[B], I])
    sub = lambda A: A.toarray()[np.ix_(keep, keep)]  # noqa: E731
    Q = fo.wedge_feedback(sub(fm.M), np.zeros((len(keep),) * 2), sub(fm.K), np.array([0]))
    f = np.array([3.0, 37.0, 210.0, 950.0])
    lit = Q.freqresp(f)[:, 0, 0]
    # two exact routes through dense solves of a 36-DOF wedge whose stiffness spans 1e6:
    # each loses ~eps * cond = 1e-10; 1e-6 is loose, yet a wrong term gives O(1)
    assert np.allclose(cb.dynamic_mass(2j * np.pi * f), lit, rtol=1e-6)


def test_cb_converges_with_n_cb(cfg):
    abh = replace(cfg.controller.abh, n_elements=200)
    fm = st.wedge_frame(cfg.beam, abh, None)
    f = np.geomspace(5.0, 500.0, 200)
    ref = craig_bampton(fm, n_cb=120, xi=0.05).dynamic_mass(2j * np.pi * f)
    errs = [np.max(np.abs(craig_bampton(fm, n_cb=n, xi=0.05).dynamic_mass(2j * np.pi * f) - ref))
            for n in (5, 10, 20, 40)]
    assert all(b < a for a, b in zip(errs, errs[1:], strict=False))


def test_discrete_matches_continuous_below_1khz(nominal):
    q = nominal.controller
    f = np.geomspace(1.0, 1000.0, 400)
    c, d = q.continuous.freqresp(f), q.freqresp(f)
    # Tustin warps frequency by (pi f / fs)^2 / 3 = 3e-4 at 1 kHz; near a 5 % resonance
    # that is a ~1e-2 relative change at most.
    assert np.max(np.abs(d - c) / np.abs(c)) < 1e-2
    assert np.max(np.abs(d - c)[f < 100] / np.abs(c)[f < 100]) < 1e-4


def test_sections_equal_tustin_of_the_state_space(cfg, nominal):
    """Sections (residues, per-section Tustin) vs cont2discrete of the assembled state space."""
    q = nominal.controller
    cb = q.continuous.cb
    n = cb.n_cb
    w, z, L = cb.omega, cb.xi, cb.L
    # Q(s): eta'' + 2 z w eta' + w^2 eta = -L a ; f = m a + L^T eta''
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(w**2), -np.diag(2 * z * w)]])
    B = np.concatenate([np.zeros(n), -L])[:, None]
    C = (L @ np.hstack([-np.diag(w**2), -np.diag(2 * z * w)]))[None, :]
    D = np.array([[cb.mass - L @ L]])
    wl = 2 * np.pi * cfg.controller.f_lp_hz
    Al = np.array([[0, 1], [-(wl**2), -wl]])
    Bl = np.array([[0], [wl**2]])
    Cl = np.array([[1.0, 0.0]])
    As = np.block([[A, np.zeros((2 * n, 2))], [Bl @ C, Al]])
    Bs = np.vstack([B, Bl @ D])
    Cs = np.hstack([np.zeros((1, 2 * n)), Cl])
    Ad, Bd, Cd, Dd, _ = sig.cont2discrete((As, Bs, Cs, np.zeros((1, 1))), 1 / q.sample_rate_hz,
                                         method="bilinear")
    f = np.geomspace(1.0, 40000.0, 300)
    zz = np.exp(2j * np.pi * f / q.sample_rate_hz)
    ss = np.array([(Cd @ np.linalg.solve(z_ * np.eye(len(Ad)) - Ad, Bd) + Dd)[0, 0] for z_ in zz])
    # poles within 1e-3 of z = 1: evaluating a 44-state resolvent there costs ~1e-9
    assert np.max(np.abs(q.freqresp(f) - ss)) < 1e-8 * np.max(np.abs(ss))
    # and the block-diagonal state space of the sections is the same filter
    Aq, Bq, Cq, Dq = q.state_space()
    s2 = np.array([(Cq @ np.linalg.solve(z_ * np.eye(len(Aq)) - Aq, Bq) + Dq)[0, 0] for z_ in zz])
    assert np.max(np.abs(s2 - ss)) < 1e-8 * np.max(np.abs(ss))


def test_nominal_loop_stable_at_200us_unstable_at_2ms(cfg, nominal):
    assert nominal.max_pole_magnitude < 1
    assert nominal.margins.delay_margin_s > 0
    with pytest.raises(UnstableLoopError) as e:
        lp.check_stable(nominal.plant_d, nominal.controller, 200)
    assert "200 samples (2 ms)" in str(e.value)
    # delay margin is consistent with the pole test: just inside and just beyond it
    fs = cfg.sample_rate_hz
    extra = int(nominal.margins.delay_margin_s * fs)
    assert lp.max_pole_magnitude(nominal.plant_d, nominal.controller, 20 + extra - 2) < 1
    assert lp.max_pole_magnitude(nominal.plant_d, nominal.controller, 20 + extra + 3) > 1


def test_margins_agree_with_gain_scaling(cfg, nominal):
    gm = nominal.margins.gain_margin_db
    k = 10 ** (gm / 20)
    q = nominal.controller
    below = replace(q, b1=q.b1 * k * 0.98, b2=q.b2 * k * 0.98, d=q.d * k * 0.98)
    above = replace(q, b1=q.b1 * k * 1.02, b2=q.b2 * k * 1.02, d=q.d * k * 1.02)
    assert lp.max_pole_magnitude(nominal.plant_d, below, 20) < 1
    assert lp.max_pole_magnitude(nominal.plant_d, above, 20) > 1


def test_design_refuses_f_lp_above_nyquist(cfg):
    with pytest.raises(DesignError):
        ct.synthesize(cfg.with_controller(f_lp_hz=60000.0))


def test_simulation_matches_transfer_function(cfg, nominal):
    """Steady-state sine through the block loop equals P / (1 + z^-d P Q)."""
    fs, f0 = cfg.sample_rate_hz, 158.0
    n = int(fs * 3)
    t = np.arange(n) / fs
    u = np.sin(2 * np.pi * f0 * t)
    acc, _ = lp.simulate(nominal.plant_d, nominal.controller, u, block_size=20)
    T = lp.closed_loop_response(nominal.plant_d, nominal.controller, 20, np.array([f0]))[0]
    tail = slice(n - int(fs), n)
    pred = np.abs(T) * np.sin(2 * np.pi * f0 * t[tail] + np.angle(T))
    # after 2 s the slowest mode (79 Hz, 0.28 %: tau = 0.72 s) has decayed to e^-2.8 of its
    # start transient only in the undamped worst case; with the VABH on, to well below 1e-3
    assert np.max(np.abs(acc[tail] - pred)) < 1e-3 * np.abs(T)


def test_block_filter_equals_sample_by_sample(nominal):
    A, B, C, D = nominal.controller.state_space()
    rng = np.random.default_rng(1)
    x = rng.standard_normal(1000)
    _, y_ref, _ = sig.dlsim((A, B, C, D, 1.0), x)
    bf = lp.BlockFilter(A, B, C, D)
    y = np.concatenate([bf.step(x[i:i + 37]) for i in range(0, 1000, 37)])
    # lifted blocks vs one sample at a time: rounding amplified by poles 1e-3 from z = 1
    assert np.max(np.abs(y - y_ref[:, 0])) < 1e-10 * np.max(np.abs(y_ref))


def test_margins_carry_their_crossings(cfg, nominal):
    """Every listed crossing is one: Im L = 0, Re L < 0 with |L| = 10^(-GM/20) for
    the gain ones, |L| = 1 for the phase ones; the smallest comes first, the others
    are within the stated band; the design report prints them with their frequencies."""
    from vabh_core.control.design import summary, to_json

    m, d = nominal.margins, nominal
    L = lambda f: lp.loop_response(d.plant_d, d.controller, d.delay_samples, np.array([f]))[0]  # noqa: E731
    assert m.gain_crossings[0] == (m.gain_margin_db, m.gain_margin_hz)
    for g, f in m.gain_crossings:
        v = L(f)
        # brentq's xtol 1e-12 Hz on a phase slope of at most ~1e-2 rad/Hz: 1e-9 with room
        assert abs(v.imag) < 1e-9 * abs(v) and v.real < 0
        assert abs(-20 * np.log10(abs(v)) - g) < 1e-9
        assert m.gain_margin_db <= g <= m.gain_margin_db + lp.GM_NEAR_DB
    assert m.phase_crossings[0] == (m.phase_margin_deg, m.phase_margin_hz)
    for p, f in m.phase_crossings:
        v = L(f)
        assert abs(abs(v) - 1) < 1e-9
        assert abs(((np.degrees(np.angle(v)) + 360) % 360 - 180) - p) < 1e-6  # degrees
        assert abs(p) <= abs(m.phase_margin_deg) + lp.PM_NEAR_DEG
    # the delay margin's crossover: that much more delay puts L on -1
    f = m.delay_margin_hz
    v = L(f) * np.exp(-2j * np.pi * f * m.delay_margin_s)
    assert abs(v + 1) < 1e-6  # the crossing's own 1e-9, times the delay's phase slope
    text = summary(d)
    assert f"gain {m.gain_margin_db:.3g} dB at {m.gain_margin_hz:.4g} Hz" in text
    assert f"phase {m.phase_margin_deg:.3g} deg at {m.phase_margin_hz:.4g} Hz" in text
    j = to_json(d)["controller"]
    assert len(j["phase_crossings"]) == len(m.phase_crossings)
