"""Closer to the paper: identified damping matched by frequency, the wedge geometry
rule for short wedges, and delay-aware designs and studies."""

from dataclasses import replace

import numpy as np
import pytest

from vabh_core import params
from vabh_core.control import loop as lp
from vabh_core.control.design import DELAY_LIMIT, delay_sweep, design
from vabh_core.errors import ParamsError
from vabh_core.model import indicators as ind
from vabh_core.model import structures as st
from vabh_core.model.damping import match_identified
from vabh_core.workflows import study


@pytest.fixture(scope="module")
def nominal(cfg):
    return design(cfg)


def test_every_identified_mode_matched_to_exactly_one_fe_mode(cfg, nominal):
    p, m = cfg.plant, nominal.plant.damping
    assert len(p.identified_frequencies_hz) == 7  # the paper's seven bending modes
    matched = m.identified[m.identified >= 0]
    assert sorted(matched.tolist()) == list(range(7))  # each exactly once
    for k, i in enumerate(m.identified):
        if i < 0:
            assert nominal.plant.xi[k] == p.modal_damping_rest
            continue
        f_fe, f_id = nominal.plant.frequency_hz[k], p.identified_frequencies_hz[i]
        # the nearest FE mode, within the tolerance, takes the identified ratio
        assert abs(f_fe - f_id) <= p.damping_match_tolerance * f_id
        assert k == int(np.argmin(np.abs(nominal.plant.frequency_hz - f_id)))
        assert nominal.plant.xi[k] == p.identified_damping[i]
    # mode 11 of the paper (7.41 %) lands on the FE mode near 440 Hz, not the default
    k7 = int(np.argmin(np.abs(nominal.plant.frequency_hz - 458.0)))
    assert nominal.plant.xi[k7] == 0.0741
    rows = nominal.plant.damping.rows(f_max_hz=500.0)
    assert [r["source"].startswith("identified") for r in rows] == [True] * 7


def test_identified_damping_nowhere_near_a_mode_is_refused(cfg, nominal):
    f = nominal.plant.frequency_hz
    gaps = np.sqrt(f[1:] * f[:-1])  # geometric midpoints between neighbouring FE modes
    lonely = float(next(g for g in gaps if g > 50 and np.min(np.abs(f - g)) > 0.15 * g))
    text = (f"/**:\n  ros__parameters:\n    plant:\n      identified_frequencies_hz: "
            f"[17.0, {lonely:.3f}]\n      identified_damping: [0.02, 0.03]\n")
    with pytest.raises(ParamsError, match=f"identified {lonely:.3f} Hz"):
        st.experimental_plant(params.parse(text))
    with pytest.raises(ParamsError, match="both match the FE mode"):
        match_identified(f, [17.0, 17.5], [0.01, 0.02], rel_tol=0.1, xi_rest=0.02)
    with pytest.raises(ParamsError, match="2 ratios for 3"):
        params.parse("/**:\n  ros__parameters:\n    plant:\n      identified_frequencies_hz: "
                     "[1.0, 2.0, 3.0]\n      identified_damping: [0.01, 0.02]\n")
    with pytest.raises(ParamsError, match="was replaced by plant.identified_frequencies_hz"):
        params.parse("/**:\n  ros__parameters:\n    plant:\n      modal_damping: [0.01]\n")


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


def test_truncation_longer_than_wedge_refused_unless_fractional(cfg):
    with pytest.raises(ParamsError, match="truncation_fraction"):
        cfg.with_controller(**{"abh.length_m": 0.01})
    c = cfg.with_controller(**{"abh.truncation_fraction": 0.5, "abh.length_m": 0.01})
    assert c.controller.abh.x0_m == pytest.approx(0.005)
    with pytest.raises(ParamsError, match="truncation_fraction"):
        cfg.with_controller(**{"abh.truncation_fraction": 1.5})


def test_largest_stable_delay_is_stable_and_one_sample_more_is_not(cfg, nominal):
    k = nominal.max_stable_delay_samples
    assert k is not None and nominal.delay_samples < k < DELAY_LIMIT
    assert lp.max_pole_magnitude(nominal.plant_d, nominal.controller, k) < 1
    assert lp.max_pole_magnitude(nominal.plant_d, nominal.controller, k + 1) >= 1
    # consistent with the delay margin (first order, at the critical crossover)
    extra = nominal.margins.delay_margin_s * cfg.sample_rate_hz
    assert abs(k - (nominal.delay_samples + extra)) <= 1


def test_study_reports_largest_stable_delay_for_refused_cases(cfg):
    r = study.run(cfg, "n_cb", [5], None, progress=False)
    e = r["values"][0]
    assert not e["stable"] and "unstable" in e["reason"]
    k = round(e["max_stable_delay_s"] * cfg.sample_rate_hz)
    assert k < cfg.block_size  # refused at the bench's delay, yet stable up to k samples
    q = design(cfg.with_controller(n_cb=5), delay_samples=1, delay_search=False).controller
    plant_d = lp.discretize_plant(st.experimental_plant(cfg), cfg.sample_rate_hz)
    assert lp.max_pole_magnitude(plant_d, q, k) < 1 <= lp.max_pole_magnitude(plant_d, q, k + 1)
    short = study.run(cfg, "n_cb", [5], None, progress=False, delay_s=1 / cfg.sample_rate_hz)
    assert short["values"][0]["stable"] and short["delay_s"] == 1 / cfg.sample_rate_hz


def test_delay_sweep_equals_designs_at_each_delay(cfg, nominal):
    sweep = delay_sweep(nominal, np.array([1e-5, 2e-4, 2e-3]))
    assert [s["stable"] for s in sweep] == [True, True, False]
    for s in sweep[:2]:
        k = round(s["delay_s"] * cfg.sample_rate_hz)
        d = design(cfg, plant=nominal.plant, plant_d=nominal.plant_d, delay_samples=k,
                   delay_search=False, controller=nominal.controller)
        # the same computation by two call paths: equal up to summation order
        assert s["attenuation_db"] == pytest.approx([a.attenuation_db for a in d.attenuation],
                                                    abs=1e-12)


def test_runtime_length_change_keeps_the_fraction(cfg):
    c = cfg.with_controller(**{"abh.truncation_fraction": 0.01})
    c2 = c.with_controller(**{"abh.length_m": 2.0})
    assert c2.controller.abh.x0_m == pytest.approx(0.02)
    assert replace(c2.controller.abh, truncation_fraction=0.0).x0_m == 0.01


def test_delay_figure_says_what_it_shows():
    from vabh_core.workflows.figures import delay_title

    stable = [{"delay_s": t, "stable": True} for t in (1e-5, 5e-4, 1e-3)]
    assert delay_title(stable) == "stable at every delay shown (up to 1000 µs)"
    assert delay_title([*stable, {"delay_s": 2e-3, "stable": False}]) == \
        "unstable delays shaded grey"
