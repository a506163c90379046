"""FRF estimators against the discrete plant they measure."""

import numpy as np

from vabh_core.control.loop import discretize_plant, simulate
from vabh_core.model.structures import experimental_plant
from vabh_core.signals.estimation import h1_h2, multisine_frf
from vabh_core.signals.excitation import Excitation, multisine_lines


def test_multisine_frf_is_exact_in_steady_state(cfg):
    ex = cfg.excitation.__class__(**{**cfg.excitation.__dict__, "period_s": 0.1,
                                     "f_min_hz": 10.0})
    fs = cfg.sample_rate_hz
    n_per = int(0.1 * fs)
    plant_d = discretize_plant(experimental_plant(cfg), fs)
    x = 160 * Excitation(ex, fs).next(n_per * 100)  # 10 s: the 0.28 % mode decays to 1e-6
    a, _ = simulate(plant_d, None, x, block_size=cfg.block_size)
    lines = multisine_lines(ex)
    H, per = multisine_frf(x[-2 * n_per:], a[-2 * n_per:], n_period=n_per, lines=lines)
    P = plant_d.freqresp(lines / 0.1)
    assert per == 2
    # noise-free and periodic: the only error is the transient left after 10 s (1e-6) and
    # the block discretization of the plant against its continuous P (ZOH at 100 kHz: the
    # lines below 500 Hz see a half-sample delay, phase 1.6e-2 rad at most, compared on the
    # discrete plant here); bound 1e-4
    assert np.max(np.abs(H / P - 1)) < 1e-4


def test_h1_h2_coherence_with_output_noise(cfg):
    fs = 20000.0  # a lower rate keeps this test fast; the estimator does not care
    plant_d = discretize_plant(experimental_plant(cfg), fs)
    rng = np.random.default_rng(3)
    x = rng.standard_normal(2**19)
    a, _ = simulate(plant_d, None, x, block_size=20)
    y = a + 0.05 * np.std(a) * rng.standard_normal(len(a))
    f, H1, H2, coh = h1_h2(x, y, fs=fs, nperseg=2**13)
    band = (f > 40) & (f < 1000)
    P = plant_d.freqresp(f[band])
    good = coh[band] > 0.95
    assert good.mean() > 0.6  # antiresonances sink into the 5 % noise
    assert np.median(np.abs(H1[band][good] / P[good] - 1)) < 0.02
    # output noise biases H2 up, never H1: |H2| >= |H1| wherever coherence < 1
    # |H2| >= |H1| (Cauchy-Schwarz); 1e-9 for Welch's rounding
    assert np.all(np.abs(H2[band]) >= np.abs(H1[band]) * (1 - 1e-9))
    assert np.all((coh[band] >= 0) & (coh[band] <= 1 + 1e-9))
