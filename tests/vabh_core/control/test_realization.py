"""Realizations of the VABH near z = 1: the coupled form in float64, float32 and q31, its
predicted and measured error against the float64 design, and the loop as built."""

from dataclasses import replace

import numpy as np
import pytest

from vabh_core.control import controller as ct
from vabh_core.control import export as ex
from vabh_core.control import realization as rz
from vabh_core.control.design import design
from vabh_core.errors import DesignError

N = 20000


@pytest.fixture(scope="module")
def q(cfg):
    return ct.synthesize(cfg)


@pytest.fixture(scope="module")
def limits(cfg):
    c = cfg.raw["vabh_controller"]
    return {"acceleration_limit_m_s2": c["acceleration_limit_m_s2"],
            "force_limit_n": c["force_limit_n"]}


@pytest.fixture(scope="module")
def nominal_design(cfg, q):
    return design(cfg, controller=q, delay_search=False)


def test_coupled_form_is_the_design(q, limits):
    """The float64 coupled form (states scaled) is the direct form's controller: its
    response, computed from E without subtracting from 1, and its direct form back."""
    s = rz.coupled_sections(q, limits["acceleration_limit_m_s2"])
    f = np.geomspace(0.5, 49000.0, 3000)
    # the direct form's own response, in extended precision (1 + a1 z^-1 + a2 z^-2 is
    # ~1e-9 near z = 1: float64 keeps 1e-7 of it there, long double 1e-10)
    zi = np.exp(-2j * np.pi * f.astype(np.longdouble)[:, None] / q.sample_rate_hz)
    Q = q.d + np.sum((q.b1 * zi + q.b2 * zi**2) / (1 + q.a1 * zi + q.a2 * zi**2), axis=-1)
    # the force is -Q a
    assert float(np.max(np.abs(s.freqresp(f) + Q) / np.abs(Q))) < 1e-9
    back = s.direct_form()
    assert np.max(np.abs(back.a1 - q.a1)) < 1e-15 and np.max(np.abs(back.a2 - q.a2)) < 1e-15
    assert np.allclose(back.b1, q.b1, rtol=1e-10, atol=0)
    # every state stays within full scale for |a| <= the limit: its L1 gain is 1/margin
    # (the impulse response of the scaled states from the eigenvectors, independently)
    for k in (0, 10, s.n_sections - 1):
        lam, V = np.linalg.eig(np.eye(2) + s.E[k])
        n = np.arange(int(np.log(1e-14) / np.log(np.abs(lam[0]))))
        x = (V @ (np.linalg.solve(V, s.B[k])[:, None] * lam[:, None] ** n)).real
        l1 = np.sum(np.abs(x), axis=1) * limits["acceleration_limit_m_s2"]
        assert l1 == pytest.approx(1 / rz.L1_MARGIN, rel=1e-6)


@pytest.mark.parametrize("r, th", [(1 - 1.89e-5, 3.768e-4),  # the nominal's slowest section
                                   (0.999, np.pi / 2), (0.99, np.pi / 3), (0.9, 3.1),
                                   (1 - 3e-4, 0.0123), (0.5, 1e-3)])
def test_state_l1_norms_are_the_sums_of_the_impulse_responses(r, th):
    """Term by term up to 2^16 terms, by runs of one sign beyond (the nominal's slowest
    section and the 0.0123 rad one): the term-by-term sums of ``r^k |cos kθ|`` and
    ``r^k |sin kθ|`` to the same length, with the same tail bound, to rounding; and
    outside the unit circle, refused."""
    E = np.array([[r * np.cos(th) - 1, r * np.sin(th)], [-r * np.sin(th), r * np.cos(th) - 1]])
    # the pole as the function reads it from E's rounded entries (near |z| = 1 an ulp of r
    # moves the sums by 6e-12)
    r, th = np.hypot(1 + E[0, 0], E[0, 1]), np.arctan2(E[0, 1], 1 + E[0, 0])
    n = int(np.ceil(np.log(1e-13) / np.log(r))) + 1
    k = np.arange(n)
    rk = r ** k.astype(float)
    brute = np.array([np.sum(rk * np.abs(np.cos(k * th))), np.sum(rk * np.abs(np.sin(k * th)))])
    got = rz.state_l1_norms(E, np.array([1.0, 0.0]))
    assert got == pytest.approx(brute + r**n / (1 - r), rel=1e-12)
    E_conj = E.copy()
    E_conj[0, 1], E_conj[1, 0] = E[1, 0], E[0, 1]  # the pair's other pole: the same sums
    assert rz.state_l1_norms(E_conj, np.array([1.0, 0.0])) == pytest.approx(got, rel=1e-15)
    out = 1 + 1e-4
    with pytest.raises(DesignError, match="pole pair sits at"):
        rz.state_l1_norms(np.array([[out * np.cos(th) - 1, out * np.sin(th)],
                                    [-out * np.sin(th), out * np.cos(th) - 1]]), np.ones(2))


@pytest.mark.parametrize("precision", ["float32", "q31"])
def test_float32_and_q31_reach_1e_4_as_predicted(q, limits, precision):
    """On the nominal design, the float32 and q31 coupled forms err by at most 1e-4 RMS
    against the float64 design (the float32 direct form: 4.4e-2), and the prediction from
    the noise gains gives the measured error's size."""
    r = rz.realize(q, precision, **limits)
    a, rms = rz.white_input(r, N)
    measured = rz.measure(r, a, ex.reference_step(q, a))
    pred = rz.predict(r, rms)
    assert measured <= rz.BOUND and pred.relative <= rz.BOUND
    # a rounding error is random and the slowest sections (5e4 samples) are still
    # filling in 2e4 samples: the estimate agrees within a factor, not digits
    assert pred.relative / 3 <= measured <= 2 * pred.relative
    # the direct form at the same precision, for comparison: two orders of magnitude worse
    assert ex.float32_error(q) > 100 * measured


def test_float64_coupled_form_equals_the_direct_form_to_its_rounding(q, limits):
    r = rz.realize(q, "float64", **limits)
    a, _ = rz.white_input(r, 5000)
    # both are float64: what differs is the direct form's own rounding, amplified ~1e4
    # by poles near z = 1 (test_export's bound for the C against scipy)
    assert rz.measure(r, a, ex.reference_step(q, a)) < 1e-10
    assert rz.predict(r, 1.0).relative < 1e-13


def test_float32_model_is_float32_arithmetic(q, limits):
    """The host model runs in float32: its states are float32 and its output differs from
    the float64 coupled form by float32 rounding, not by zero."""
    r32 = rz.realize(q, "float32", **limits)
    y, sat = rz.step_model(r32, rz.from_si(r32, np.ones(50)))
    assert y.dtype == np.float32 and sat == 0
    assert np.all(np.asarray(r32.E, np.float32).astype(float) == r32.E)


def test_q31_saturates_and_counts_never_wraps(q, limits):
    """Beyond the design's range (a full-scale tone at the low-pass section's resonance,
    twice the acceleration limit) the states saturate, counted; nothing wraps."""
    r = rz.realize(q, "q31", **limits)
    s = r.design
    lam = np.linalg.eigvals(np.eye(2) + s.E[-1])
    f_hz = abs(np.angle(lam[0])) * r.sample_rate_hz / (2 * np.pi)
    n = np.arange(1500)
    u = np.where(np.sin(2 * np.pi * f_hz * n / r.sample_rate_hz) >= 0, 2**31 - 1, -(2**31 - 1))
    step = rz.Q31Step(r)
    states = []
    for v in u:
        step(int(v))
        states.append(step.x1[-1])
    states = np.array(states)
    assert step.saturated > 0
    assert states.max() == 2**31 - 1 and states.min() >= -(2**31)
    # saturation holds the rail: a wrapped value would jump from one rail to the other
    assert np.max(np.abs(np.diff(states))) < 2**31
    # within the range (|a| <= limit) nothing saturates
    a, _ = rz.white_input(r, 3000)
    assert rz.step_model(r, rz.from_si(r, a))[1] == 0


def test_q31_refuses_what_it_cannot_hold(q, limits):
    """A section on the unit circle (states unbounded for a bounded input) and a force
    limit so small that a full-scale acceleration swamps the output: refused, figures."""
    th = 2 * np.pi * 10.0 / q.sample_rate_hz
    marginal = replace(q, a1=np.append(q.a1, -2 * np.cos(th)), a2=np.append(q.a2, 1.0),
                       b1=np.append(q.b1, 1e-6), b2=np.append(q.b2, -1e-6))
    with pytest.raises(DesignError, match=r"\|z\| = 1\.0+ >= 1"):
        rz.realize(marginal, "q31", **limits)
    with pytest.raises(DesignError, match=r"q31 cannot hold the input range: .*\d"):
        rz.realize(q, "q31", acceleration_limit_m_s2=1e4, force_limit_n=1e-9)
    with pytest.raises(DesignError, match="unknown precision"):
        rz.realize(q, "q15", **limits)


def test_as_built_loop_keeps_the_design(cfg, q, limits, nominal_design):
    """The loop with the controller as stored: the coupled float32 and q31 keep every
    resonance's attenuation within 1e-4 dB; today's float32 direct form loses 0.23 dB at
    mode 1 (8.49 -> 8.25 dB) and is refused."""
    for p in ("float32", "q31"):
        built = rz.realize(q, p, **limits).as_built().direct_form()
        chk = rz.loop_check(cfg, q, built, reference=nominal_design)
        assert not chk.problems and chk.worst_loss_db < 1e-4
        assert chk.built_max_pole < 1
        assert chk.built_margins.gain_margin_db == pytest.approx(
            nominal_design.margins.gain_margin_db, abs=1e-4)
    f32 = lambda a: np.asarray(a, np.float32).astype(float)  # noqa: E731
    direct32 = replace(q, b1=f32(q.b1), b2=f32(q.b2), a1=f32(q.a1), a2=f32(q.a2))
    chk = rz.loop_check(cfg, q, direct32, reference=nominal_design)
    mode1 = chk.attenuation[0]
    assert mode1[2] == pytest.approx(8.49, abs=0.01) and mode1[3] == pytest.approx(8.25, abs=0.01)
    assert any("resonance 1" in p for p in chk.problems)


def test_an_unstable_as_built_loop_is_refused(cfg, q, nominal_design):
    loud = replace(q, b1=20 * q.b1, b2=20 * q.b2, d=20 * q.d)
    chk = rz.loop_check(cfg, q, loud, reference=nominal_design)
    assert chk.built_max_pole >= 1 and "unstable" in chk.problems[0]


def test_the_float32_direct_form_error_is_its_coefficients(q):
    """Today's float32 direct form: its coefficients alone predict 13 % RMS in steady state;
    measured, the error grows toward it as the slowest sections (time constant 5e4
    samples) fill: 4.4 % over 2e4 samples (export.float32_error), 8.6 % over 1e5."""
    pred = rz.direct_form_error(q)
    short, long = ex.float32_error(q), ex.float32_error(q, n=100000)
    assert short < long <= pred <= 2 * long
    assert rz.direct_form_error(q, dtype=np.float64) < 1e-9
