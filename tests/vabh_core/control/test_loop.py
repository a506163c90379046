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


def test_margins_take_the_plant_on_their_grid_once_and_are_unchanged(nominal):
    """The plant's response on the margins' grid is computed once per plant (every set of
    a node is checked against one plant): the margins from it are those of the loop
    response computed afresh, their crossings are roots of that response, and a copy of
    the plant sent to another process (Dask, a pool) leaves the cache behind."""
    import pickle

    pd = pickle.loads(pickle.dumps(nominal.plant_d))
    q, d = nominal.controller, nominal.delay_samples
    assert "_on_margin_grid" not in pd.__dict__
    grid = lp.margin_grid(pd.sample_rate_hz)
    first = lp.margins(pd, q, d)
    P = pd.on_margin_grid(len(grid), 0.1)
    assert np.array_equal(P, pd.freqresp(grid)) and list(pd.__dict__["_on_margin_grid"]) == \
        [(20000, 0.1)]
    assert lp.margins(pd, q, d) == first  # from the cache
    assert lp.margins(pd, q, d, P_on_grid=pd.freqresp(grid), Q_on_grid=q.freqresp(grid)) == first
    L = lp.loop_response(pd, q, d, np.array([first.gain_margin_hz, first.phase_margin_hz]))
    assert abs(L[0].imag) < 1e-9 * abs(L[0]) and L[0].real < 0
    assert -20 * np.log10(abs(L[0])) == pytest.approx(first.gain_margin_db, abs=1e-9)
    assert abs(L[1]) == pytest.approx(1.0, abs=1e-9)
    again = pickle.loads(pickle.dumps(pd))
    assert "_on_margin_grid" not in again.__dict__ and lp.margins(again, q, d) == first
    assert len(pd.on_margin_grid(5000, 1.0)) == 5000 and len(pd.__dict__["_on_margin_grid"]) == 2
