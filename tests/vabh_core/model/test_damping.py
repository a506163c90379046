"""Identified damping matched to the FE modes by frequency."""

import numpy as np
import pytest

from vabh_core import params
from vabh_core.control.design import design
from vabh_core.errors import ParamsError
from vabh_core.model import structures as st
from vabh_core.model.damping import match_identified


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
