"""The loop and its delay: the largest stable delay, a delay sweep against designs at each
delay."""

import numpy as np
import pytest

from vabh_core.control import loop as lp
from vabh_core.control.design import DELAY_LIMIT, delay_sweep, design


@pytest.fixture(scope="module")
def nominal(cfg):
    return design(cfg)


def test_largest_stable_delay_is_stable_and_one_sample_more_is_not(cfg, nominal):
    k = nominal.max_stable_delay_samples
    assert k is not None and nominal.delay_samples < k < DELAY_LIMIT
    assert lp.max_pole_magnitude(nominal.plant_d, nominal.controller, k) < 1
    assert lp.max_pole_magnitude(nominal.plant_d, nominal.controller, k + 1) >= 1
    # consistent with the delay margin (first order, at the critical crossover)
    extra = nominal.margins.delay_margin_s * cfg.sample_rate_hz
    assert abs(k - (nominal.delay_samples + extra)) <= 1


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
